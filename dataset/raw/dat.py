"""Prophesee DAT (Event2D / CD, 8-byte records) decoder kernel.

After the ``%`` header come one byte event type (0x00 Event2D, 0x0C CD) and one byte event size (8); then
records ``uint32 t_us, uint32 data`` with x = data[13:0], y = data[27:14], p = data[31:28] (non-zero = ON).
Read as little-endian ``uint64`` words: t = word[31:0], data = word[63:32]. The 32-bit t wraps after 71.6 min;
a step back by more than half its range counts a wrap. Events out of time order are clamped to the running
maximum when asked (counted), as for the RAW formats.
"""

from __future__ import annotations

import numba as nb
import numpy as np

S_WRAP, S_TPREV, S_TMAX, S_CLAMP, S_N_CLAMPED, S_MAX_BACK, S_N_BACKSTEP = range(7)
S_SIZE = 7


def new_state(*, clamp: bool = True) -> np.ndarray:
    s = np.zeros(S_SIZE, np.int64)
    s[S_CLAMP] = 1 if clamp else 0
    s[S_TPREV] = -1
    s[S_TMAX] = -1
    return s


@nb.njit(cache=True, nogil=True, boundscheck=False)
def decode_dat(words, i0, x, y, t, p, n0, state):
    """Decodes ``words[i0:]`` (uint64 records) into the outputs from ``n0``; returns ``(next word, n)``."""
    cap = t.shape[0]
    nw = words.shape[0]
    wrap = state[S_WRAP]
    tprev = state[S_TPREV]
    tmax = state[S_TMAX]
    clamp = state[S_CLAMP]
    n_clamped = state[S_N_CLAMPED]
    max_back = state[S_MAX_BACK]
    n_back = state[S_N_BACKSTEP]
    i = i0
    n = n0
    m = min(nw - i0, cap - n0)
    for j in range(m):
        w = np.uint64(words[i + j])
        ts = np.int64(w & np.uint64(0xFFFFFFFF))
        d = np.int64(w >> np.uint64(32))
        if tprev >= 0 and tprev - ts > 0x7FFFFFFF:
            wrap += 1
        tprev = ts
        te = (wrap << 32) | ts
        if te < tmax:
            n_back += 1
            if tmax - te > max_back:
                max_back = tmax - te
            if clamp != 0:
                te = tmax
                n_clamped += 1
        else:
            tmax = te
        x[n + j] = d & 0x3FFF
        y[n + j] = (d >> 14) & 0x3FFF
        t[n + j] = te
        p[n + j] = 1 if (d >> 28) != 0 else 0
    state[S_WRAP] = wrap
    state[S_TPREV] = tprev
    state[S_TMAX] = tmax
    state[S_N_CLAMPED] = n_clamped
    state[S_MAX_BACK] = max_back
    state[S_N_BACKSTEP] = n_back
    return i + m, n + m
