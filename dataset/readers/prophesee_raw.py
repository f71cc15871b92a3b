"""Prophesee RAW reader: EVT 3.0, EVT 2.0 and EVT 2.1 (standard and ``endianness=legacy``), streamed in blocks."""

from __future__ import annotations

import contextlib
import os
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Iterator

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.raw import evt2 as _evt2
from dataset.raw import evt3 as _evt3
from dataset.raw.evt3_parallel import Evt3BlockDecoder
from dataset.raw.header import Header, geometry, read_header
from dataset.raw.stream import DEFAULT_BLOCK_BYTES, stream_words
from dataset.readers import register
from dataset.readers._sniff import classify_header
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

VERSIONS = {"3.0": "evt3", "3": "evt3", "evt3": "evt3", "evt3.0": "evt3",
            "2.0": "evt2", "2": "evt2", "evt2": "evt2", "evt2.0": "evt2",
            "2.1": "evt21", "evt21": "evt21", "evt2.1": "evt21"}
LEGACY_PLUGINS = ("imx636", "gen41", "evk4", "imx646")
TIME_POLICIES = ("clamp", "raw")


def default_threads() -> int:
    """Threads for EVT 3.0 decoding: ``ESUAV_DECODE_THREADS``, else the usable cores, at most 2."""
    env = os.environ.get("ESUAV_DECODE_THREADS")
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise EsuavError(f"ESUAV_DECODE_THREADS must be a whole number >= 1 (got {env!r})")
        return n
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def _version(h: Header, path: str) -> str:
    spec = h.format_spec
    if spec:
        name = spec["name"].lower()
        if name not in VERSIONS:
            raise EsuavError(f"unsupported RAW event format '{spec['name']}' (supported: EVT3, EVT2, EVT21)",
                             path=path)
        return VERSIONS[name]
    v = h.fields.get("evt")
    if v is None:
        raise EsuavError("RAW header names no event format (no '% evt' or '% format' line); "
                         "pass --format evt3, evt2 or evt21", path=path)
    if v.strip().lower() not in VERSIONS:
        raise EsuavError(f"unsupported RAW event format 'evt {v}' (supported: 3.0, 2.0, 2.1)", path=path)
    return VERSIONS[v.strip().lower()]


class RawRecording:
    """A Prophesee RAW file (EVT 3.0 / 2.0 / 2.1) as a :class:`~dataset.recording.Recording`.

    Args:
        path: the ``.raw`` file.
        version: force ``"evt3"``, ``"evt2"`` or ``"evt21"``; None reads it from the header.
        width, height: sensor geometry, px, when the header has no ``% format`` / ``% geometry`` line.
        time_policy: ``"clamp"`` (default): an event whose decoded t is below the largest t so far gets that
            largest t, so t is non-decreasing (counted in ``stats``); ``"raw"``: t as decoded.
        legacy: EVT 2.1 only, force the swapped-halves layout (None: from the header).
        block_bytes: bytes read per block.
        threads: EVT 3.0 only, threads decoding each block (exact, see :mod:`dataset.raw.evt3_parallel`);
            None: :func:`default_threads`.

    After a complete pass of :meth:`chunks`, ``stats`` holds the decoder's counters.
    """

    def __init__(self, path: str | os.PathLike, *, version: str | None = None, width: int | None = None,
                 height: int | None = None, time_policy: str = "clamp", legacy: bool | None = None,
                 block_bytes: int = DEFAULT_BLOCK_BYTES, threads: int | None = None, **_ignored) -> None:
        self.path = os.fspath(path)
        if time_policy not in TIME_POLICIES:
            raise EsuavError(f"unknown time policy {time_policy!r} (use clamp or raw)")
        with open(self.path, "rb") as f:
            self.header = read_header(f, self.path)
        if not self.header.lines:
            raise EsuavError("not a Prophesee RAW file (no '%' header)", path=self.path)
        self.version = version or _version(self.header, self.path)
        w, h, origin = geometry(self.header, self.path, width, height)
        if not (0 < w <= 2048 and 0 < h <= 2048):
            raise EsuavError(f"impossible sensor geometry {w}x{h} for a RAW file", path=self.path)
        if legacy is None:
            end = self.header.format_spec.get("endianness")
            if end is not None:
                legacy = end.lower() == "legacy"
            else:
                plugin = self.header.fields.get("plugin_name", "").lower()
                legacy = any(k in plugin for k in LEGACY_PLUGINS)
        self.legacy = bool(legacy) and self.version == "evt21"
        self.time_policy = time_policy
        self.block_bytes = int(block_bytes)
        self.threads = default_threads() if threads is None else int(threads)
        if self.threads < 1:
            raise EsuavError(f"threads must be at least 1 (got {threads})")
        self.data_bytes = os.path.getsize(self.path) - self.header.size
        extra = dict(self.header.fields)
        extra.update(geometry_from=origin, data_bytes=self.data_bytes, time_policy=time_policy)
        if self.version == "evt21":
            extra["evt21_layout"] = "legacy" if self.legacy else "standard"
        self.info = RecordingInfo(w, h, self.version, self.path, extra=extra)
        self.stats: dict = {}
        if self.data_bytes <= 0:
            raise EsuavError("RAW file holds a header but no event data", path=self.path)

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        clamp = self.time_policy == "clamp"
        if self.version == "evt3":
            mod, kernel, dtype, per, wname = _evt3, _evt3.decode_evt3, "<u2", _evt3.MAX_EVENTS_PER_WORD, "EVT 3.0 word"
            state = _evt3.new_state(clamp=clamp)
        elif self.version == "evt2":
            mod, kernel, dtype, per, wname = _evt2, _evt2.decode_evt2, "<u4", 1, "EVT 2.0 word"
            state = _evt2.new_state(clamp=clamp)
        else:
            mod, kernel, dtype, per, wname = _evt2, _evt2.decode_evt21, "<u8", 32, "EVT 2.1 word"
            state = _evt2.new_state(clamp=clamp, legacy=self.legacy)
        width, height = self.info.width, self.info.height
        path = self.path

        def check(ev: Events) -> None:
            if ev.size and (int(ev.x.max()) >= width or int(ev.y.max()) >= height):
                bad = int(np.argmax((ev.x >= width) | (ev.y >= height)))
                raise EsuavError(f"event at x={int(ev.x[bad])}, y={int(ev.y[bad])} lies outside the "
                                 f"{width}x{height} sensor (corrupt data or wrong geometry)", path=path)

        with contextlib.ExitStack() as stack:
            blocks = None
            if self.version == "evt3" and self.threads > 1:
                pool = stack.enter_context(ThreadPoolExecutor(self.threads - 1, thread_name_prefix="evt3"))
                blocks = partial(Evt3BlockDecoder, pool=pool, pieces=self.threads)
            yield from stream_words(path, self.header.size, np.dtype(dtype), kernel, state, chunk_size, per,
                                    block_bytes=self.block_bytes, word_name=wname, on_chunk=check,
                                    block_decoder=blocks)
        if self.version == "evt3" and state[_evt3.S_LAST_TYPE] == 0x3:
            raise EsuavError("file ends inside a vector (VECT_BASE_X without its VECT_12 / VECT_8 words): "
                             "truncated file?", path=path)
        self.stats = {
            "time_backsteps": int(state[mod.S_N_BACKSTEP]),
            "max_backstep_us": int(state[mod.S_MAX_BACK]),
            "events_clamped": int(state[mod.S_N_CLAMPED]),
            "words_skipped": int(state[mod.S_N_OTHER]),
            "events_before_first_time_high": int(state[mod.S_N_NO_TIME]),
        }


def _is_raw(head: bytes, path: str) -> bool:
    return classify_header(head) == "raw"


register("raw", _is_raw, lambda path, **o: RawRecording(path, **o))
for _name in ("evt3", "evt2", "evt21"):
    register(_name, lambda head, path: False, lambda path, _v=_name, **o: RawRecording(path, version=_v, **o))
