"""Prophesee RAW EVT 3.0 decoder kernel (16-bit words), stateful across blocks and chunks.

Time reconstruction: ``t = (n_wrap << 24) | (time_high << 12) | time_low`` us, where ``n_wrap`` counts the
TIME_HIGH words that go back by at least half the 12-bit range (``old - new >= 2048``, i.e. the 24-bit counter
wrapped; a smaller step back is sensor jitter, not a wrap). A TIME_LOW that goes back is *not* a wrap. Events
before the first TIME_HIGH have no time base and are dropped (counted).

Real Gen4.1 streams contain small TIME_LOW back-steps (a keep-alive TIME_HIGH followed by a TIME_LOW a few us
ahead, then the stream resumes a few us earlier). With ``clamp`` set, an event's t is
``max(t_decoded, t_max)`` where ``t_max`` is the largest t of the events emitted so far, so chunks are
non-decreasing; TIME_LOW words whose time is below the previous TIME_LOW's (``S_N_BACKSTEP``, largest in ``S_MAX_BACK`` us) and events whose
t was raised (``S_N_CLAMPED``) are counted.

State (``int64[S_SIZE]``, see the ``S_*`` slots) carries everything between calls, so a block or chunk boundary
may fall anywhere, including between a VECT_BASE_X and its VECT_12 / VECT_8 words.
"""

from __future__ import annotations

import numba as nb
import numpy as np

# state slots
S_Y, S_XBASE, S_POL, S_HIGH, S_LOW, S_WRAP, S_HAVE_HIGH, S_T, S_TMAX = range(9)
S_N_BACKSTEP, S_N_CLAMPED, S_MAX_BACK, S_MAX_X, S_MAX_Y, S_LAST_TYPE, S_N_OTHER, S_N_NO_TIME, S_CLAMP = range(9, 18)
S_TPREV = 18  # decoded t at the previous TIME_LOW word
S_SIZE = 19
MAX_EVENTS_PER_WORD = 12
WRAP_BACK_MIN = 2048  # TIME_HIGH steps back at least this much -> 24-bit wrap


def new_state(*, clamp: bool = True) -> np.ndarray:
    s = np.zeros(S_SIZE, np.int64)
    s[S_MAX_X] = -1
    s[S_MAX_Y] = -1
    s[S_LAST_TYPE] = -1
    s[S_CLAMP] = 1 if clamp else 0
    return s


@nb.njit(cache=True, nogil=True, inline="always")
def emission_time(tcur, tmax, clamp):
    """(te, cl): the time an event emitted now gets, ``max(tcur, tmax)`` when clamping, and 1 when that is a
    clamp (else 0)."""
    if clamp != 0 and tcur < tmax:
        return tmax, 1
    return tcur, 0


@nb.njit(cache=True, nogil=True, boundscheck=False)
def decode_evt3(words, i0, x, y, t, p, n0, state):
    """Decodes ``words[i0:]`` into ``x, y, t, p[n0:]`` until the words end or fewer than 12 slots are left.

    Returns ``(i, n)``: the next word to decode and the number of events now in the output arrays.
    """
    cap = t.shape[0]
    nw = words.shape[0]
    cy = state[S_Y]
    xb = state[S_XBASE]
    pol = state[S_POL]
    high = state[S_HIGH]
    low = state[S_LOW]
    wrap = state[S_WRAP]
    have = state[S_HAVE_HIGH]
    tcur = state[S_T]  # decoded time of the current words, us
    tmax = state[S_TMAX]
    n_back = state[S_N_BACKSTEP]
    n_clamped = state[S_N_CLAMPED]
    max_back = state[S_MAX_BACK]
    last_type = state[S_LAST_TYPE]
    n_other = state[S_N_OTHER]
    n_notime = state[S_N_NO_TIME]
    clamp = state[S_CLAMP]
    tprev = state[S_TPREV]
    # te: the time an event emitted now gets (max(tcur, tmax) with clamping), cl: 1 when that is a clamp. Both
    # change only at TIME_LOW / TIME_HIGH words, and so does what the events between two such words do to tmax
    # (it becomes te if any was emitted) and to the clamp count (cl per event): that is settled at those words
    # (and at the end) from ``n - n_mark``, so the event paths below are straight-line stores.
    te, cl = emission_time(tcur, tmax, clamp)
    i = i0
    n = n0
    # before the first TIME_HIGH no event has a time: such words only update the state (and are counted)
    while have == 0 and i < nw:
        w = np.int64(words[i])
        i += 1
        typ = w >> 12
        if typ == 0x2:
            n_notime += 1
        elif typ == 0x0:
            cy = w & 0x7FF
        elif typ == 0x4 or typ == 0x5:
            mask = w & 0xFFF if typ == 0x4 else w & 0xFF
            while mask != 0:
                n_notime += mask & 1
                mask >>= 1
            xb += 12 if typ == 0x4 else 8
        elif typ == 0x6:
            low = w & 0xFFF
        elif typ == 0x3:
            xb = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 0x8:
            high = w & 0xFFF
            tcur = (wrap << 24) | (high << 12) | low
            have = 1
            te, cl = emission_time(tcur, tmax, clamp)
        else:
            n_other += 1
        last_type = typ
    n_mark = n
    while i < nw and n + 12 <= cap:
        w = np.int64(words[i])
        i += 1
        typ = w >> 12
        if typ == 0x2 or typ == 0x0:
            # ADDR_X (one event) and ADDR_Y, 90 % of the words of a real stream, without a data-dependent
            # branch: the event slot is always written and the cursor advances only for an ADDR_X; an ADDR_Y
            # replaces cy by a select (a mispredicted X/Y branch costs more than the stores)
            isx = typ >> 1
            v = w & 0x7FF
            x[n] = v
            y[n] = cy
            t[n] = te
            p[n] = (w >> 11) & 1
            n += isx
            cy += (1 - isx) * (v - cy)
        elif typ == 0x4 or typ == 0x5:  # VECT_12 / VECT_8
            if typ == 0x4:
                mask = w & 0xFFF
                step = 12
            else:
                mask = w & 0xFF
                step = 8
            # branch-free compaction: all ``step`` slots are written and the cursor advances by the mask bit
            # (there are always >= 12 free slots), so no mispredicted branch per bit
            for k in range(step):
                x[n] = xb + k
                y[n] = cy
                t[n] = te
                p[n] = pol
                n += (mask >> k) & 1
            xb += step
        elif typ == 0x6:  # TIME_LOW
            if n > n_mark:
                tmax = te
                n_clamped += cl * (n - n_mark)
                n_mark = n
            low = w & 0xFFF
            traw = (wrap << 24) | (high << 12) | low
            if traw < tprev:
                n_back += 1
                if tprev - traw > max_back:
                    max_back = tprev - traw
            tcur = traw
            tprev = traw
            te, cl = emission_time(tcur, tmax, clamp)
        elif typ == 0x3:  # VECT_BASE_X
            xb = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 0x8:  # TIME_HIGH
            if n > n_mark:
                tmax = te
                n_clamped += cl * (n - n_mark)
                n_mark = n
            newhigh = w & 0xFFF
            if high - newhigh >= WRAP_BACK_MIN:
                wrap += 1
            high = newhigh
            tcur = (wrap << 24) | (high << 12) | low
            te, cl = emission_time(tcur, tmax, clamp)
        else:  # EXT_TRIGGER, IMU, OTHERS, CONTINUED_4 / _12, unknown: skipped
            n_other += 1
        last_type = typ
    if n > n_mark:
        tmax = te
        n_clamped += cl * (n - n_mark)
    state[S_Y] = cy
    state[S_XBASE] = xb
    state[S_POL] = pol
    state[S_HIGH] = high
    state[S_LOW] = low
    state[S_WRAP] = wrap
    state[S_HAVE_HIGH] = have
    state[S_T] = tcur
    state[S_TMAX] = tmax
    state[S_N_BACKSTEP] = n_back
    state[S_N_CLAMPED] = n_clamped
    state[S_MAX_BACK] = max_back
    state[S_LAST_TYPE] = last_type
    state[S_N_OTHER] = n_other
    state[S_N_NO_TIME] = n_notime
    state[S_TPREV] = tprev
    return i, n


@nb.njit(cache=True, nogil=True, boundscheck=False)
def speculative_state(words, i_split, state, spec):
    """Fills ``spec`` with a decoder state for word ``i_split`` of ``words`` (whose decoding starts from
    ``state``), read off the words just before it, without decoding ``words[:i_split]``; returns False when
    those words do not determine it (then decode sequentially).

    Scanning back from ``i_split``: y is the last ADDR_Y; the vector base the last VECT_BASE_X plus 12 / 8 per
    VECT_12 / VECT_8 after it; ``low`` the last TIME_LOW and ``high_tl`` the TIME_HIGH in effect at it (both must
    lie in ``words[:i_split]``); the TIME_HIGH words after that TIME_LOW give the current ``high`` and the number
    ``w`` of 24-bit wraps since it. The wrap count at ``i_split`` is guessed as ``state``'s plus ``w`` (no other
    wrap in ``words[:i_split]``); :func:`merge_piece_state` corrects the guess by whole wraps once the words
    before are decoded. ``spec`` clamps only against its own events (``t_max = -1``), and its counters start at
    zero, so its outputs and counts are the piece's own.
    """
    y = state[S_Y]
    pol = state[S_POL]
    xb = state[S_XBASE]
    xb_inc = 0
    found_y = False
    found_xb = False
    j_low = -1
    j_high = -1
    j = i_split - 1
    while j >= 0:
        w = np.int64(words[j])
        typ = w >> 12
        if typ == 0x0:
            if not found_y:
                y = w & 0x7FF
                found_y = True
        elif typ == 0x4:
            if not found_xb:
                xb_inc += 12
        elif typ == 0x5:
            if not found_xb:
                xb_inc += 8
        elif typ == 0x3:
            if not found_xb:
                xb = w & 0x7FF
                pol = (w >> 11) & 1
                found_xb = True
        elif typ == 0x6:
            if j_low < 0:
                j_low = j
        elif typ == 0x8:
            if j_low >= 0 and j_high < 0:
                j_high = j
        if found_y and found_xb and j_high >= 0:
            break
        j -= 1
    if j_high < 0:
        return False
    low = np.int64(words[j_low]) & 0xFFF
    high = np.int64(words[j_high]) & 0xFFF
    high_tl = high
    n_wrap = 0
    for k in range(j_low + 1, i_split):
        w = np.int64(words[k])
        if (w >> 12) == 0x8:
            newhigh = w & 0xFFF
            if high - newhigh >= WRAP_BACK_MIN:
                n_wrap += 1
            high = newhigh
    wrap = state[S_WRAP] + n_wrap
    spec[:] = 0
    spec[S_Y] = y
    spec[S_XBASE] = xb + xb_inc
    spec[S_POL] = pol
    spec[S_HIGH] = high
    spec[S_LOW] = low
    spec[S_WRAP] = wrap
    spec[S_HAVE_HIGH] = 1
    spec[S_T] = (wrap << 24) | (high << 12) | low
    spec[S_TMAX] = -1
    spec[S_TPREV] = ((wrap - n_wrap) << 24) | (high_tl << 12) | low
    spec[S_MAX_X] = state[S_MAX_X]
    spec[S_MAX_Y] = state[S_MAX_Y]
    spec[S_LAST_TYPE] = np.int64(words[i_split - 1]) >> 12
    spec[S_CLAMP] = state[S_CLAMP]
    return True


def merge_piece_state(state: np.ndarray, spec: np.ndarray, *, shift_wrap: int, emitted: bool) -> None:
    """``state`` (the true state where a speculative piece began) becomes the true state where it ended: words
    and positions from ``spec``, its times moved by ``shift_wrap`` wraps (the guess's error), counters added.
    Valid when the piece's first event is not below ``state``'s ``t_max`` (then no event of the piece is clamped
    by an earlier one, and its own clamps are the true ones)."""
    shift = int(shift_wrap) << 24
    for s in (S_Y, S_XBASE, S_POL, S_HIGH, S_LOW, S_HAVE_HIGH, S_LAST_TYPE):
        state[s] = spec[s]
    state[S_WRAP] = spec[S_WRAP] + shift_wrap
    state[S_T] = spec[S_T] + shift
    state[S_TPREV] = spec[S_TPREV] + shift
    if emitted:
        state[S_TMAX] = spec[S_TMAX] + shift
    state[S_N_BACKSTEP] += spec[S_N_BACKSTEP]
    state[S_MAX_BACK] = max(state[S_MAX_BACK], spec[S_MAX_BACK])
    state[S_N_OTHER] += spec[S_N_OTHER]
    state[S_N_NO_TIME] += spec[S_N_NO_TIME]
    state[S_N_CLAMPED] += spec[S_N_CLAMPED]
