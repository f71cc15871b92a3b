"""Prophesee RAW EVT 2.0 (32-bit words) and EVT 2.1 (64-bit vectorised words) decoder kernels.

EVT 2.0, type = bits[31:28]: CD_OFF 0x0 / CD_ON 0x1 with ts_low bits[27:22], x bits[21:11], y bits[10:0];
TIME_HIGH 0x8 with bits[27:0] = t[33:6]; EXT_TRIGGER 0xA and OTHERS 0xE / CONTINUED 0xF skipped.
``t = (n_wrap << 34) | (time_high << 6) | ts_low`` us; a wrap is a TIME_HIGH that goes back by half its range.

EVT 2.1 standard layout, type = bits[63:60]: EVT_NEG 0x0 / EVT_POS 0x1 with ts_low bits[59:54], x bits[53:43]
(32-aligned), y bits[42:32] and a 32-pixel valid mask bits[31:0] (events at x + k for set bits k);
TIME_HIGH 0x8 with bits[59:32] = t[33:6]. The ``endianness=legacy`` layout (IMX636 / EVK4) swaps the two 32-bit
halves, which the kernel undoes first.

Events before the first TIME_HIGH have no time base and are dropped (counted). With clamping on, an event's t is
``max(t_decoded, t_max of the events so far)`` (events raised are counted), as for EVT 3.0.
"""

from __future__ import annotations

import numba as nb
import numpy as np

S_HIGH, S_WRAP, S_HAVE_HIGH, S_TMAX, S_CLAMP, S_N_CLAMPED, S_MAX_BACK, S_N_OTHER, S_N_NO_TIME, S_LEGACY = range(10)
S_N_BACKSTEP = 10
S_SIZE = 11
HIGH_WRAP_BACK_MIN = 1 << 27  # TIME_HIGH (28 bits) steps back at least this much -> wrap


def new_state(*, clamp: bool = True, legacy: bool = False) -> np.ndarray:
    s = np.zeros(S_SIZE, np.int64)
    s[S_CLAMP] = 1 if clamp else 0
    s[S_LEGACY] = 1 if legacy else 0
    s[S_TMAX] = -1
    return s


@nb.njit(cache=True, nogil=True, boundscheck=False)
def decode_evt2(words, i0, x, y, t, p, n0, state):
    """EVT 2.0: decodes ``words[i0:]`` (uint32) into the outputs from ``n0``; returns ``(next word, n)``."""
    cap = t.shape[0]
    nw = words.shape[0]
    high = state[S_HIGH]
    wrap = state[S_WRAP]
    have = state[S_HAVE_HIGH]
    tmax = state[S_TMAX]
    clamp = state[S_CLAMP]
    n_clamped = state[S_N_CLAMPED]
    max_back = state[S_MAX_BACK]
    n_back = state[S_N_BACKSTEP]
    n_other = state[S_N_OTHER]
    n_notime = state[S_N_NO_TIME]
    base = (wrap << 34) | (high << 6)
    i = i0
    n = n0
    while i < nw and n < cap:
        w = np.int64(words[i])
        i += 1
        typ = w >> 28
        if typ <= 1:
            if have != 0:
                te = base | ((w >> 22) & 0x3F)
                if te < tmax:
                    n_back += 1
                    if tmax - te > max_back:
                        max_back = tmax - te
                    if clamp != 0:
                        te = tmax
                        n_clamped += 1
                else:
                    tmax = te
                x[n] = (w >> 11) & 0x7FF
                y[n] = w & 0x7FF
                t[n] = te
                p[n] = typ
                n += 1
            else:
                n_notime += 1
        elif typ == 0x8:
            newhigh = w & 0x0FFFFFFF
            if have != 0 and high - newhigh >= HIGH_WRAP_BACK_MIN:
                wrap += 1
            high = newhigh
            have = 1
            base = (wrap << 34) | (high << 6)
        else:
            n_other += 1
    state[S_HIGH] = high
    state[S_WRAP] = wrap
    state[S_HAVE_HIGH] = have
    state[S_TMAX] = tmax
    state[S_N_CLAMPED] = n_clamped
    state[S_MAX_BACK] = max_back
    state[S_N_BACKSTEP] = n_back
    state[S_N_OTHER] = n_other
    state[S_N_NO_TIME] = n_notime
    return i, n


@nb.njit(cache=True, nogil=True, boundscheck=False)
def decode_evt21(words, i0, x, y, t, p, n0, state):
    """EVT 2.1: decodes ``words[i0:]`` (uint64) into the outputs from ``n0`` while 32 slots are free."""
    cap = t.shape[0]
    nw = words.shape[0]
    high = state[S_HIGH]
    wrap = state[S_WRAP]
    have = state[S_HAVE_HIGH]
    tmax = state[S_TMAX]
    clamp = state[S_CLAMP]
    n_clamped = state[S_N_CLAMPED]
    max_back = state[S_MAX_BACK]
    n_back = state[S_N_BACKSTEP]
    n_other = state[S_N_OTHER]
    n_notime = state[S_N_NO_TIME]
    legacy = state[S_LEGACY]
    base = (wrap << 34) | (high << 6)
    i = i0
    n = n0
    while i < nw and n + 32 <= cap:
        w = np.uint64(words[i])
        i += 1
        if legacy != 0:
            w = (w << np.uint64(32)) | (w >> np.uint64(32))
        hi = np.int64(w >> np.uint64(32))
        typ = hi >> 28
        if typ <= 1:
            valid = np.int64(w & np.uint64(0xFFFFFFFF))
            if have != 0:
                te = base | ((hi >> 22) & 0x3F)
                cnt = np.int64(0)
                xv = (hi >> 11) & 0x7FF
                yv = hi & 0x7FF
                if te < tmax:
                    n_back += 1
                    if tmax - te > max_back:
                        max_back = tmax - te
                    if clamp != 0:
                        te = tmax
                        cnt = 1
                else:
                    tmax = te
                n_before = n
                k = np.int64(0)
                m = valid
                while m != 0:
                    if m & 1:
                        x[n] = xv + k
                        y[n] = yv
                        t[n] = te
                        p[n] = typ
                        n += 1
                    m >>= 1
                    k += 1
                n_clamped += cnt * (n - n_before)
            else:
                while valid != 0:
                    n_notime += valid & 1
                    valid >>= 1
        elif typ == 0x8:
            newhigh = hi & 0x0FFFFFFF
            if have != 0 and high - newhigh >= HIGH_WRAP_BACK_MIN:
                wrap += 1
            high = newhigh
            have = 1
            base = (wrap << 34) | (high << 6)
        else:
            n_other += 1
    state[S_HIGH] = high
    state[S_WRAP] = wrap
    state[S_HAVE_HIGH] = have
    state[S_TMAX] = tmax
    state[S_N_CLAMPED] = n_clamped
    state[S_MAX_BACK] = max_back
    state[S_N_BACKSTEP] = n_back
    state[S_N_OTHER] = n_other
    state[S_N_NO_TIME] = n_notime
    return i, n
