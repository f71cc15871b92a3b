"""The recording an annotation is made on: an indexed event file with O(1) time windows.

Any supported recording opens; one that is not already an event file (RAW, DAT, npz, ...) is converted once,
with a progress bar, to an event file beside it (``<recording>.events.h5``), and that copy is reused on later
openings as long as it is newer than the recording. Label index ``i`` is event ``i`` of the recording's own order.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dataset.errors import EsuavError
from dataset.eventfile import EventFile, EventFileWriter
from dataset.events import Events


def indexed_path(recording: str | os.PathLike) -> Path:
    """Where the converted, indexed copy of a non-HDF5 recording lives."""
    p = Path(recording)
    return p.with_name(p.name + ".events.h5")


def _is_event_file(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def ensure_indexed(recording: str | os.PathLike, *, show_progress: bool | None = None) -> Path:
    """Returns an event file for ``recording``, converting it once (progress bar on stderr) when needed."""
    from dataset.progress import progress
    from dataset.readers import open_recording

    src = Path(recording)
    if not src.exists():
        raise EsuavError("no such file", path=src)
    if _is_event_file(src):
        return src
    out = indexed_path(src)
    if out.exists() and out.stat().st_mtime >= src.stat().st_mtime:
        return out
    rec = open_recording(src)
    info = rec.info
    with EventFileWriter(out, width=info.width, height=info.height,
                         attrs={"source": str(src), "source_format": info.format}) as w:
        for chunk in progress(rec.chunks(), rec, enabled=show_progress, desc=f"indexing {src.name}"):
            w.append(chunk)
    return out


@dataclass
class EventSource:
    """An opened, indexed recording.

    Attributes:
        path: the event file read.
        recording: the path the user opened (the RAW file when converted).
        width, height: sensor size, px.
        n_events: number of events.
        t_start_us, t_end_us: first and last timestamp, us.
    """

    path: Path
    recording: Path
    file: EventFile
    width: int
    height: int
    n_events: int
    t_start_us: int
    t_end_us: int

    @classmethod
    def open(cls, recording: str | os.PathLike, *, show_progress: bool | None = None) -> "EventSource":
        recording = Path(recording).resolve()
        path = ensure_indexed(recording, show_progress=show_progress)
        ef = EventFile(path)
        if ef.n_events == 0:
            ef.close()
            raise EsuavError("recording holds no events", path=recording)
        return cls(path=path, recording=recording, file=ef, width=ef.info.width, height=ef.info.height,
                   n_events=ef.n_events, t_start_us=int(ef.info.t_start_us), t_end_us=int(ef.info.t_end_us))

    def close(self) -> None:
        self.file.close()

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Index range of the events with ``t0_us <= t < t1_us``."""
        return self.file.index_range(int(t0_us), int(t1_us))

    def read(self, i0: int, i1: int) -> Events:
        return self.file.read(int(i0), int(i1))

    def event_rate(self, *, bins: int = 2000) -> tuple[np.ndarray, np.ndarray]:
        """Events per second over the whole recording, from the millisecond index (no event is read).

        Returns:
            (t_s, rate): bin centres in s since the recording start, and the rate in events/s per bin.
        """
        occ = self.file.ms_counts() if hasattr(self.file, "ms_counts") else None
        if occ is None:  # unindexed HDF5: sample the timestamps
            edges_t = np.linspace(self.t_start_us, self.t_end_us + 1, bins + 1)
            idx = np.array([self.file.index_range(int(a), int(a))[0] for a in edges_t], np.int64)
            counts = np.diff(idx).astype(np.float64)
            dt = np.diff(edges_t) * 1e-6
            centres = 0.5 * (edges_t[:-1] + edges_t[1:])
        else:  # whole milliseconds per bin, from the index's occupied milliseconds
            start_us, per_ms = occ
            ms0 = (int(start_us[0]) // 1000) if start_us.size else self.t_start_us // 1000
            n_ms = (int(start_us[-1]) // 1000 - ms0 + 1) if start_us.size else 1
            group = max(1, int(np.ceil(n_ms / bins)))
            nb = -(-n_ms // group)
            counts = np.bincount((start_us // 1000 - ms0) // group, weights=per_ms.astype(np.float64),
                                 minlength=nb)[:nb]
            dt = np.full(nb, group * 1e-3)
            if n_ms % group:  # the last bin covers fewer milliseconds
                dt[-1] = (n_ms % group) * 1e-3
            centres = 1000.0 * (ms0 + group * np.arange(nb)) + 0.5 * dt * 1e6
        t_s = (centres - self.t_start_us) * 1e-6
        return t_s.astype(np.float64), (counts / dt).astype(np.float64)
