"""One streaming pass over a sequence's files: counts, hashes, time order, label consistency, target sizes.

Hashes:

* ``file_sha256``: SHA-256 of the file's bytes (detects any change of the file).
* ``events_sha256``: SHA-256 of the events as packed little-endian records ``(x u16, y u16, t i64, p u8)``, in
  file order. It does not depend on the container or the chunking, so a recording (``.raw``) and the labelled
  event file made from it have the same events hash exactly when they hold the same events.

Target sizes: the labelled events of each target are cut into windows of ``window_us`` (33 333 us, one
FRED-style event frame, by default) from the first event of the file; a window holding at least
``min_events`` of the target's events gives one size sample, the bounding box ``w = x1 - x0 + 1``,
``h = y1 - y0 + 1`` px of those events.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field

import numpy as np

from dataset.eventfile import EventFile
from dataset.events import Events
from dataset.recording import DEFAULT_CHUNK

PACKED = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])  # 13 bytes, no padding
SIZE_WINDOW_US = 33_333
SIZE_MIN_EVENTS = 3


def file_sha256(path: str | os.PathLike, block: int = 1 << 22) -> str:
    """SHA-256 hex digest of a file's bytes, streamed."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(block)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


class EventHasher:
    """Streaming ``events_sha256`` (see the module docstring); feed chunks in file order."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()
        self.n = 0

    def update(self, ev: Events) -> None:
        rec = np.empty(ev.size, PACKED)
        rec["x"], rec["y"], rec["t"], rec["p"] = ev.x, ev.y, ev.t, ev.p
        self._h.update(rec.tobytes())
        self.n += ev.size

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def events_sha256(chunks) -> tuple[int, str]:
    """(event count, events hash) of an iterable of chunks."""
    h = EventHasher()
    for c in chunks:
        h.update(c)
    return h.n, h.hexdigest()


@dataclass
class StreamScan:
    """What one pass over an event stream found (time order, geometry, hash)."""

    n_events: int = 0
    t_start_us: int | None = None
    t_end_us: int | None = None
    n_time_decreases: int = 0
    first_time_decrease: int | None = None  # index of the first event whose t is below its predecessor's
    n_outside: int = 0  # events outside the sensor
    events_sha256: str = ""


@dataclass
class LabelScan:
    """What one pass over a labelled event file found, beyond :class:`StreamScan`."""

    stream: StreamScan
    width: int
    height: int
    labels_present: tuple[str, ...]
    n_labelled: int = 0
    n_label_no_target: int = 0   # label == 1 and target == 0
    n_target_no_label: int = 0   # label == 0 and target >= 1
    n_bad_label: int = 0         # label not in {0, 1}
    n_negative_target: int = 0   # target < 0
    first_inconsistent: int | None = None
    target_events: dict[int, int] = field(default_factory=dict)  # target id -> labelled events
    sizes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.int64))  # rows: target, window, w, h
    attrs: dict = field(default_factory=dict)
    motion_derived: list[str] = field(default_factory=list)  # from /tracks/gt_drones (dataset.build.motion)


class _Stream:
    def __init__(self, width: int | None = None, height: int | None = None) -> None:
        self.s = StreamScan()
        self.h = EventHasher()
        self.width, self.height = width, height
        self._t_last: int | None = None

    def update(self, ev: Events) -> None:
        n = ev.size
        if n == 0:
            return
        s = self.s
        t = ev.t
        d = np.flatnonzero(np.diff(t) < 0) + 1
        bad = d.size
        if self._t_last is not None and int(t[0]) < self._t_last:
            bad += 1
            first = 0
        else:
            first = int(d[0]) if d.size else None
        if bad:
            if s.first_time_decrease is None:
                s.first_time_decrease = s.n_events + first
            s.n_time_decreases += bad
        lo, hi = int(t.min()), int(t.max())
        s.t_start_us = lo if s.t_start_us is None else min(s.t_start_us, lo)
        s.t_end_us = hi if s.t_end_us is None else max(s.t_end_us, hi)
        if self.width is not None:
            s.n_outside += int(np.count_nonzero((ev.x >= self.width) | (ev.y >= self.height)))
        self.h.update(ev)
        s.n_events += n
        self._t_last = int(t[-1])

    def finish(self) -> StreamScan:
        self.s.events_sha256 = self.h.hexdigest()
        return self.s


def scan_recording(path: str | os.PathLike, chunk_size: int = DEFAULT_CHUNK) -> tuple[StreamScan, object]:
    """Streams a recording of any supported format: (:class:`StreamScan`, its ``RecordingInfo``)."""
    from dataset.readers import open_recording

    rec = open_recording(path)
    st = _Stream(rec.info.width, rec.info.height)
    for c in rec.chunks(chunk_size):
        st.update(c)
    return st.finish(), rec.info


def scan_labels(path: str | os.PathLike, *, window_us: int = SIZE_WINDOW_US, min_events: int = SIZE_MIN_EVENTS,
                chunk_size: int = DEFAULT_CHUNK) -> LabelScan:
    """Streams a labelled event file once (see the module docstring for hashes and sizes).

    Raises:
        EsuavError: the file cannot be opened as an event file.
    """
    with EventFile(path) as ef:
        w, h = ef.info.width, ef.info.height
        st = _Stream(w, h)
        out = LabelScan(StreamScan(), w, h, ef.label_names, attrs=dict(ef.info.extra))
        have = "label" in ef.label_names and "target" in ef.label_names
        t0 = None
        parts: list[np.ndarray] = []
        tev: dict[int, int] = {}
        i = 0
        for ev in ef.chunks(chunk_size):
            n = ev.size
            if n == 0:
                continue
            st.update(ev)
            if t0 is None:
                t0 = int(ev.t[0])
            if have:
                lab = ef.read_labels("label", i, i + n)
                tgt = ef.read_labels("target", i, i + n)
                on = lab == 1
                out.n_labelled += int(np.count_nonzero(on))
                a = on & (tgt == 0)
                b = (lab == 0) & (tgt >= 1)
                c = lab > 1
                d = tgt < 0
                out.n_label_no_target += int(np.count_nonzero(a))
                out.n_target_no_label += int(np.count_nonzero(b))
                out.n_bad_label += int(np.count_nonzero(c))
                out.n_negative_target += int(np.count_nonzero(d))
                if out.first_inconsistent is None:
                    bad = np.flatnonzero(a | b | c | d)
                    if bad.size:
                        out.first_inconsistent = i + int(bad[0])
                sel = on & (tgt >= 1)
                if np.any(sel):
                    ids, cnt = np.unique(tgt[sel], return_counts=True)
                    for k, v in zip(ids.tolist(), cnt.tolist()):
                        tev[k] = tev.get(k, 0) + v
                    parts.append(boxes_by_key(tgt[sel], (ev.t[sel] - t0) // window_us, ev.x[sel], ev.y[sel]))
            i += n
        out.stream = st.finish()
        tables = ef.tables
        if "gt_drones" in tables:
            from dataset.build.motion import motion_from_table

            out.motion_derived = motion_from_table(tables["gt_drones"], width=w, height=h)
        out.target_events = dict(sorted(tev.items()))
        if parts:
            allb = np.concatenate(parts)
            merged = merge_boxes(allb)
            keep = merged[:, 6] >= min_events
            m = merged[keep]
            out.sizes = np.stack([m[:, 0], m[:, 1], m[:, 4] - m[:, 2] + 1, m[:, 5] - m[:, 3] + 1], axis=1)
    return out


def boxes_by_key(target, window, x, y) -> np.ndarray:
    """Rows (target, window, x0, y0, x1, y1, n) per (target, window) key of one chunk."""
    key = np.stack([target.astype(np.int64), window.astype(np.int64)], axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, x, y = key[order], x[order].astype(np.int64), y[order].astype(np.int64)
    start = np.flatnonzero(np.r_[True, np.any(key[1:] != key[:-1], axis=1)])
    return np.stack([key[start, 0], key[start, 1], np.minimum.reduceat(x, start), np.minimum.reduceat(y, start),
                     np.maximum.reduceat(x, start), np.maximum.reduceat(y, start),
                     np.diff(np.r_[start, key.shape[0]])], axis=1)


def merge_boxes(b: np.ndarray) -> np.ndarray:
    """Merges rows of :func:`boxes_by_key` that share a key (windows cut by chunk boundaries)."""
    order = np.lexsort((b[:, 1], b[:, 0]))
    b = b[order]
    start = np.flatnonzero(np.r_[True, np.any(b[1:, :2] != b[:-1, :2], axis=1)])
    return np.stack([b[start, 0], b[start, 1], np.minimum.reduceat(b[:, 2], start),
                     np.minimum.reduceat(b[:, 3], start), np.maximum.reduceat(b[:, 4], start),
                     np.maximum.reduceat(b[:, 5], start), np.add.reduceat(b[:, 6], start)], axis=1)
