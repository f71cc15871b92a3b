"""Prophesee RAW EVT 3.0 encoder: events -> 16-bit words (the decoder's inverse, for synthetic data and tests).

Word layout (little-endian ``uint16``, type = bits[15:12]; see docs/formats.md)::

    0x0 ADDR_Y       y = bits[10:0]
    0x2 ADDR_X       x = bits[10:0], pol = bit 11        -> one event (x, y, pol, t)
    0x3 VECT_BASE_X  x_base = bits[10:0], pol = bit 11
    0x4 VECT_12      12-bit mask: events at x_base + k for set bits k, then x_base += 12
    0x5 VECT_8       8-bit mask, then x_base += 8
    0x6 TIME_LOW     t[11:0]
    0x8 TIME_HIGH    t[23:12]; the 24-bit counter wraps, a decoder counts a wrap when TIME_HIGH goes back

Encoding rules: TIME_HIGH when t[23:12] (or the wrap) changes, TIME_LOW whenever t changes, ADDR_Y when the row
changes; consecutive events of one row, polarity and timestamp with strictly increasing x become VECT_BASE_X +
VECT_12 / VECT_8 words (VECT_8 when the window's last 4 columns are empty), a lone event becomes ADDR_X. A time
gap of one or more wraps (16.777216 s) is written as TIME_HIGH 0xFFF, TIME_HIGH 0 per wrap, so any decoder that
counts a wrap on a backward TIME_HIGH reconstructs the full 64-bit t. Events must be in non-decreasing t.
"""

from __future__ import annotations

import os
from typing import BinaryIO, Iterable

import numba as nb
import numpy as np

from dataset.atomic import atomic_open
from dataset.errors import EsuavError
from dataset.events import Events

EVT3_MAX_COORD = 2047  # 11-bit x and y

# encoder state slots (int64[5]): time known (0/1), current t (us), current wrap, current time-high, current y
_S_HAVE_T, _S_T, _S_WRAP, _S_HIGH, _S_Y = range(5)


def new_encoder_state() -> np.ndarray:
    """A fresh encoder state (nothing emitted yet)."""
    s = np.zeros(5, np.int64)
    s[_S_Y] = -1
    return s


@nb.njit(cache=True, nogil=True)
def _encode_kernel(x, y, t, p, out, state):
    """Encodes events ``[0, n)`` into ``out`` (uint16, large enough); returns the number of words written."""
    n = t.shape[0]
    w = 0
    have_t = state[0]
    cur_t = state[1]
    cur_wrap = state[2]
    cur_high = state[3]
    cur_y = state[4]
    i = 0
    while i < n:
        ti = t[i]
        if have_t == 0 or ti != cur_t:
            wrap = ti >> 24
            high = (ti >> 12) & 0xFFF
            if have_t == 0 or wrap != cur_wrap or high != cur_high:
                while cur_wrap < wrap:  # one 0xFFF -> 0 step per wrap
                    if have_t == 0 or cur_high != 0xFFF:
                        out[w] = 0x8000 | 0xFFF
                        w += 1
                    out[w] = 0x8000
                    w += 1
                    cur_wrap += 1
                    cur_high = 0
                    have_t = 1
                if have_t == 0 or high != cur_high:
                    out[w] = 0x8000 | high
                    w += 1
                cur_high = high
                have_t = 1
            out[w] = 0x6000 | (ti & 0xFFF)
            w += 1
            cur_t = ti
        yi = np.int64(y[i])
        if yi != cur_y:
            out[w] = yi & 0x7FF
            w += 1
            cur_y = yi
        pi = np.int64(p[i]) & 1
        xi = np.int64(x[i])
        # does a vector pay off? the next event shares t, y, p and sits within 12 columns to the right
        j = i + 1
        if j < n and t[j] == ti and np.int64(y[j]) == yi and (np.int64(p[j]) & 1) == pi \
                and np.int64(x[j]) > xi and np.int64(x[j]) - xi < 12:
            out[w] = 0x3000 | (pi << 11) | xi
            w += 1
            base = xi
            k = i  # next event to place
            while True:
                mask = np.int64(0)
                last = base - 1
                while k < n and t[k] == ti and np.int64(y[k]) == yi and (np.int64(p[k]) & 1) == pi:
                    xk = np.int64(x[k])
                    if xk <= last or xk >= base + 12:
                        break
                    mask |= np.int64(1) << (xk - base)
                    last = xk
                    k += 1
                if mask >> 8 == 0:
                    out[w] = 0x5000 | mask
                    base += 8
                else:
                    out[w] = 0x4000 | mask
                    base += 12
                w += 1
                # continue only if the next event belongs to the window that starts at the new base
                if not (k < n and t[k] == ti and np.int64(y[k]) == yi and (np.int64(p[k]) & 1) == pi):
                    break
                xk = np.int64(x[k])
                if xk <= last or xk < base or xk >= base + 12:
                    break
            i = k
        else:
            out[w] = 0x2000 | (pi << 11) | xi
            w += 1
            i += 1
    state[0] = have_t
    state[1] = cur_t
    state[2] = cur_wrap
    state[3] = cur_high
    state[4] = cur_y
    return w


def _check(ev: Events, state: np.ndarray) -> None:
    if ev.size == 0:
        return
    t = ev.t
    if int(t[0]) < 0:
        raise EsuavError("EVT 3.0 encoder: negative timestamps")
    if ev.size > 1 and bool(np.any(np.diff(t) < 0)):
        raise EsuavError("EVT 3.0 encoder: events must be in non-decreasing t")
    if state[_S_HAVE_T] and int(t[0]) < int(state[_S_T]):
        raise EsuavError("EVT 3.0 encoder: chunk starts before the previous chunk ended")
    if int(ev.x.max()) > EVT3_MAX_COORD or int(ev.y.max()) > EVT3_MAX_COORD:
        raise EsuavError("EVT 3.0 encoder: coordinates above 2047 do not fit 11 bits")


def encode_chunk(events: Events, state: np.ndarray) -> np.ndarray:
    """Encodes one chunk, continuing from ``state`` (see :func:`new_encoder_state`); returns ``uint16`` words."""
    ev = Events.coerce(events)
    _check(ev, state)
    n = ev.size
    if n == 0:
        return np.empty(0, np.uint16)
    wraps = int(ev.t[-1] >> 24) - (int(state[_S_WRAP]) if state[_S_HAVE_T] else 0)
    out = np.empty(4 * n + 2 * max(wraps, 0) + 8, np.uint16)
    w = _encode_kernel(ev.x, ev.y, ev.t, ev.p, out, state)
    return out[:w]


def encode_evt3(events: Events) -> bytes:
    """The EVT 3.0 words (no header) of time-sorted events, as little-endian bytes."""
    return encode_chunk(events, new_encoder_state()).astype("<u2", copy=False).tobytes()


def evt3_header(width: int, height: int) -> bytes:
    """The ASCII header: ``% evt 3.0``, ``% format``, ``% geometry`` and ``% end`` lines."""
    return (f"% evt 3.0\n% format EVT3;height={int(height)};width={int(width)}\n"
            f"% geometry {int(width)}x{int(height)}\n% end\n").encode("ascii")


def _check_geometry(width: int, height: int, path: str | os.PathLike | None) -> tuple[int, int]:
    width, height = int(width), int(height)
    if not (0 < width <= EVT3_MAX_COORD + 1 and 0 < height <= EVT3_MAX_COORD + 1):
        raise EsuavError(f"EVT 3.0 cannot hold a {width}x{height} sensor (max 2048x2048)", path=path)
    return width, height


def write_evt3(path: str | os.PathLike, chunks_or_events: Events | Iterable[Events], *,
               width: int, height: int) -> int:
    """Streams time-sorted events (one chunk or an iterable of chunks) to a RAW EVT 3.0 file, atomically.

    Args:
        path: output ``.raw`` path; written to a temporary name beside it and renamed when complete.
        chunks_or_events: an :class:`Events` or an iterable of them, in non-decreasing t (us).
        width, height: sensor geometry, px (at most 2048); coordinates must lie inside it.

    Returns:
        the number of events written.
    """
    path = os.fspath(path)
    _check_geometry(width, height, path)
    chunks = [chunks_or_events] if isinstance(chunks_or_events, Events) else chunks_or_events
    with atomic_open(path, "wb") as f:
        return encode_evt3_to(f, chunks, width=width, height=height, path=path)


def encode_evt3_to(f: BinaryIO, chunks: Iterable[Events], *, width: int, height: int,
                   path: str | os.PathLike | None = None) -> int:
    """Writes the EVT 3.0 header and the encoded chunks to the open binary file ``f``; returns the event count.

    For writers that manage the output file themselves (:func:`write_evt3` makes it atomic); ``path`` only
    names the file in error messages. Geometry and order rules as :func:`write_evt3`.
    """
    width, height = _check_geometry(width, height, path)
    state = new_encoder_state()
    n = 0
    f.write(evt3_header(width, height))
    for c in chunks:
        if c.size and (int(np.max(c.x)) >= width or int(np.max(c.y)) >= height):
            raise EsuavError(f"event coordinates outside the {width}x{height} sensor", path=path)
        f.write(encode_chunk(c, state).astype("<u2", copy=False).tobytes())
        n += c.size
    return n
