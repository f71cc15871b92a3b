"""iniVation AEDAT4 reader through the optional ``aedat`` package (``pip install 'esuav[aedat]'``).

The first event stream (``EVTS``) is read packet by packet and regrouped into chunks; frames, IMU and trigger
packets are skipped. Geometry from the stream's ``width`` / ``height``.
"""

from __future__ import annotations

import os
from typing import Iterator

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.readers import register
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

AEDAT4_MAGIC = b"#!AER-DAT4.0"
INSTALL_HINT = "reading AEDAT4 needs the optional 'aedat' package: pip install 'esuav[aedat]' (or pip install aedat)"


def _import_aedat():
    try:
        import aedat  # type: ignore
    except ImportError:
        return None
    return aedat


class Aedat4Recording:
    """An AEDAT4 file as a :class:`~dataset.recording.Recording` (needs ``aedat``)."""

    def __init__(self, path: str | os.PathLike, *, width: int | None = None, height: int | None = None,
                 **_ignored) -> None:
        self.path = os.fspath(path)
        aedat = _import_aedat()
        if aedat is None:
            raise EsuavError(INSTALL_HINT, path=self.path)
        self._aedat = aedat
        try:
            dec = aedat.Decoder(self.path)
            streams = dec.id_to_stream()
        except Exception as e:  # the Rust decoder raises plain exceptions
            raise EsuavError(f"unreadable AEDAT4 file ({e})", path=self.path) from None
        ev_streams = [(sid, s) for sid, s in streams.items() if s.get("type") == "events"]
        if not ev_streams:
            raise EsuavError("AEDAT4 file has no event stream", path=self.path)
        self._sid, s = ev_streams[0]
        w = int(s.get("width") or width or 0)
        h = int(s.get("height") or height or 0)
        if w <= 0 or h <= 0:
            raise EsuavError("AEDAT4 event stream has no geometry; pass --width/--height", path=self.path)
        self.info = RecordingInfo(w, h, "aedat4", self.path, extra={"stream_id": int(self._sid)})

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        pending: list[Events] = []
        size = 0
        for packet in self._aedat.Decoder(self.path):
            if packet.get("stream_id") != self._sid or "events" not in packet:
                continue
            e = packet["events"]
            ev = Events.from_arrays(e["x"], e["y"], e["t"], e["on"].astype(bool))
            if ev.size and (int(ev.x.max()) >= self.info.width or int(ev.y.max()) >= self.info.height):
                raise EsuavError("event coordinates outside the sensor", path=self.path)
            pending.append(ev)
            size += ev.size
            if size >= chunk_size:
                allev = Events.concat(pending)
                for s in range(0, allev.size - chunk_size + 1, chunk_size):
                    yield allev.slice(s, s + chunk_size)
                rest = allev.size % chunk_size
                pending = [allev.slice(allev.size - rest, allev.size)] if rest else []
                size = rest
        if size:
            yield Events.concat(pending)


def _is_aedat4(head: bytes, path: str) -> bool:
    return head.startswith(AEDAT4_MAGIC)


register("aedat4", _is_aedat4, lambda path, **o: Aedat4Recording(path, **o))
