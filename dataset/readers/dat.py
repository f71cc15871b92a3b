"""Prophesee DAT reader (Event2D / CD "td" files, 8-byte records), streamed in blocks."""

from __future__ import annotations

import os
from typing import Iterator

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.raw import dat as _dat
from dataset.raw.header import geometry, read_header
from dataset.raw.stream import DEFAULT_BLOCK_BYTES, stream_words
from dataset.readers import register
from dataset.readers._sniff import classify_header
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

DAT_TYPES = {0x00: "Event2D", 0x0C: "CD"}


class DatRecording:
    """A Prophesee DAT file as a :class:`~dataset.recording.Recording`.

    Args:
        path: the ``.dat`` file.
        width, height: sensor geometry, px; None uses ``% Width`` / ``% Height`` (or ``% geometry``) from the
            header, else the largest coordinates in the data plus one (one extra pass).
        time_policy: ``"clamp"`` (default) or ``"raw"``, as for RAW files.
    """

    def __init__(self, path: str | os.PathLike, *, width: int | None = None, height: int | None = None,
                 time_policy: str = "clamp", block_bytes: int = DEFAULT_BLOCK_BYTES, **_ignored) -> None:
        self.path = os.fspath(path)
        if time_policy not in ("clamp", "raw"):
            raise EsuavError(f"unknown time policy {time_policy!r} (use clamp or raw)")
        with open(self.path, "rb") as f:
            self.header = read_header(f, self.path)
            tb = f.read(2)
        if len(tb) < 2:
            raise EsuavError("DAT file ends before its event type / size bytes", path=self.path)
        ev_type, ev_size = tb[0], tb[1]
        if ev_type not in DAT_TYPES:
            raise EsuavError(f"DAT event type 0x{ev_type:02x} is not Event2D (0x00) or CD (0x0c)", path=self.path)
        if ev_size != 8:
            raise EsuavError(f"DAT event size {ev_size} bytes is not supported (only 8)", path=self.path)
        self.offset = self.header.size + 2
        self.data_bytes = os.path.getsize(self.path) - self.offset
        self.time_policy = time_policy
        self.block_bytes = int(block_bytes)
        self.stats: dict = {}
        extra = dict(self.header.fields)
        extra.update(dat_type=DAT_TYPES[ev_type], data_bytes=self.data_bytes, time_policy=time_policy)
        g = geometry(self.header, self.path, width, height, required=False)
        if g is None:
            mx = my = -1
            for c in self._chunks(DEFAULT_CHUNK, None, None):
                if c.size:
                    mx, my = max(mx, int(c.x.max())), max(my, int(c.y.max()))
            if mx < 0:
                raise EsuavError("DAT file holds no events, so its geometry is unknown; pass --width/--height",
                                 path=self.path)
            g = (mx + 1, my + 1, "data")
        extra["geometry_from"] = g[2]
        n = self.data_bytes // 8
        self.info = RecordingInfo(int(g[0]), int(g[1]), "dat", self.path, n_events=n, extra=extra)

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        return self._chunks(chunk_size, self.info.width, self.info.height)

    def _chunks(self, chunk_size, width, height) -> Iterator[Events]:
        state = _dat.new_state(clamp=self.time_policy == "clamp")
        path = self.path

        def check(ev: Events) -> None:
            if width is not None and ev.size and (int(ev.x.max()) >= width or int(ev.y.max()) >= height):
                bad = int(np.argmax((ev.x >= width) | (ev.y >= height)))
                raise EsuavError(f"event at x={int(ev.x[bad])}, y={int(ev.y[bad])} lies outside the "
                                 f"{width}x{height} sensor (corrupt data or wrong geometry)", path=path)

        yield from stream_words(path, self.offset, np.dtype("<u8"), _dat.decode_dat, state, chunk_size, 1,
                                block_bytes=self.block_bytes, word_name="DAT record", on_chunk=check)
        self.stats = {"time_backsteps": int(state[_dat.S_N_BACKSTEP]),
                      "max_backstep_us": int(state[_dat.S_MAX_BACK]),
                      "events_clamped": int(state[_dat.S_N_CLAMPED])}


def _is_dat(head: bytes, path: str) -> bool:
    return classify_header(head) == "dat"


register("dat", _is_dat, lambda path, **o: DatRecording(path, **o))
