"""Prophesee RAW EVT 2.0 / EVT 2.1 and DAT encoders (the decoders' inverses, for tests and benchmarks).

EVT 2.0: a TIME_HIGH word whenever t[33:6] changes, then one CD word per event. EVT 2.1: consecutive events of
one timestamp, polarity, row and 32-column group become one vector word with a valid mask (standard layout, or
``legacy=True`` for the swapped-halves layout). DAT: ``% Data file containing Event2D events.`` header, type 0x00,
size 8, then 8-byte records. Events must be in non-decreasing t (us), t < 2**34 (RAW) or 2**32 (DAT).
"""

from __future__ import annotations

import os

import numba as nb
import numpy as np

from dataset.atomic import atomic_open
from dataset.errors import EsuavError
from dataset.events import Events


def _sorted(ev: Events, t_limit: int) -> Events:
    ev = Events.coerce(ev)
    if ev.size and (int(ev.t[0]) < 0 or int(ev.t[-1]) >= t_limit or bool(np.any(np.diff(ev.t) < 0))):
        raise EsuavError(f"encoder needs non-decreasing t in [0, {t_limit})")
    return ev


def encode_evt2(events: Events) -> np.ndarray:
    """EVT 2.0 words (``uint32``) of time-sorted events."""
    ev = _sorted(events, 1 << 34)
    high = ev.t >> 6
    new = np.ones(ev.size, bool)
    new[1:] = high[1:] != high[:-1]
    pos = np.arange(ev.size) + np.cumsum(new)
    out = np.empty(ev.size + int(new.sum()), np.uint32)
    out[pos[new] - 1] = (np.uint32(0x8) << 28) | high[new].astype(np.uint32)
    out[pos] = ((ev.p.astype(np.uint32) & 1) << 28) | ((ev.t & 0x3F).astype(np.uint32) << 22) \
        | (ev.x.astype(np.uint32) << 11) | ev.y.astype(np.uint32)
    return out


@nb.njit(cache=True)
def _evt21_kernel(x, y, t, p, out):
    n = t.shape[0]
    w = 0
    cur_high = np.int64(-1)
    i = 0
    while i < n:
        high = t[i] >> 6
        if high != cur_high:
            out[w] = np.uint64((np.int64(0x8) << 60) | (high << 32))
            w += 1
            cur_high = high
        gx = np.int64(x[i]) & ~np.int64(31)
        mask = np.int64(0)
        last = np.int64(-1)
        j = i
        while j < n and t[j] == t[i] and y[j] == y[i] and p[j] == p[i] and (np.int64(x[j]) & ~np.int64(31)) == gx \
                and np.int64(x[j]) > last:
            last = np.int64(x[j])
            mask |= np.int64(1) << (last - gx)
            j += 1
        hi = (np.int64(p[i]) << 28) | ((t[i] & 0x3F) << 22) | (gx << 11) | np.int64(y[i])
        out[w] = np.uint64((hi << 32) | mask)
        w += 1
        i = j
    return w


def encode_evt21(events: Events, *, legacy: bool = False) -> np.ndarray:
    """EVT 2.1 words (``uint64``) of time-sorted events; ``legacy`` swaps the 32-bit halves."""
    ev = _sorted(events, 1 << 34)
    out = np.empty(2 * ev.size + 1, np.uint64)
    w = _evt21_kernel(ev.x, ev.y, ev.t, ev.p, out)
    out = out[:w]
    if legacy:
        out = (out << np.uint64(32)) | (out >> np.uint64(32))
    return out


def encode_dat(events: Events) -> np.ndarray:
    """DAT records (``uint64``: t in the low half, data in the high half) of time-sorted events."""
    ev = _sorted(events, 1 << 32)
    data = (ev.p.astype(np.uint64) << np.uint64(28)) | (ev.y.astype(np.uint64) << np.uint64(14)) \
        | ev.x.astype(np.uint64)
    return (data << np.uint64(32)) | ev.t.astype(np.uint64)


def raw_header(version: str, width: int, height: int, extra: str = "") -> bytes:
    """A RAW header for ``version`` in ``{"2.0", "2.1", "3.0"}`` with geometry lines (extra ``;k=v`` in format)."""
    name = {"2.0": "EVT2", "2.1": "EVT21", "3.0": "EVT3"}[version]
    return (f"% evt {version}\n% format {name};height={height};width={width}{extra}\n"
            f"% geometry {width}x{height}\n% end\n").encode("ascii")


def dat_header(width: int | None = None, height: int | None = None) -> bytes:
    geo = f"% Height {height}\n% Width {width}\n" if width and height else ""
    return (f"% Data file containing Event2D events.\n% Version 2\n{geo}").encode("ascii") + bytes([0x00, 0x08])


def write_words(path: str | os.PathLike, header: bytes, words: np.ndarray) -> None:
    """Writes ``header`` then little-endian ``words`` atomically (small files, tests and benchmarks)."""
    data = words.astype(words.dtype.newbyteorder("<"), copy=False).tobytes()
    with atomic_open(path, "wb") as f:
        f.write(header)
        f.write(data)
