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


HOT_TYPES = 0x45  # bits 0, 2, 6: ADDR_Y, ADDR_X, TIME_LOW, the words the fast pass takes without a branch
SUB_WORDS = 2048  # words per sub-block: the unit that is decoded again exactly when its time goes back


@nb.njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _has_time_low(words, j0, j1):
    """True when ``words[j0:j1]`` hold a TIME_LOW (searched from the end, where it usually is)."""
    j = j1 - 1
    while j >= j0:
        if (np.int64(words[j]) >> 12) == 0x6:
            return True
        j -= 1
    return False


@nb.njit(cache=True, nogil=True, boundscheck=False)
def _fast_pass(words, i, iend, x, y, t, p, n, cy, xb, pol, high, low, wrap, tprev, tl_mask):
    """Decodes ``words[i:iend]`` on the assumption that the time never goes back in them (see
    :func:`decode_evt3`). Returns ``(ok, n, cy, xb, pol, high, low, wrap, tprev, skipped)``; when ``ok`` is
    False (a TIME_LOW or TIME_HIGH went back) the outputs from slot ``n`` on are garbage and the state returned
    is meaningless.

    The inner loop takes ADDR_Y, ADDR_X and TIME_LOW words with no branch on the word type: every word stores
    one event slot (x, y, t, p) and the cursor advances by 1 for an ADDR_X, 0 otherwise, while y and the low
    time bits are replaced by selects; it leaves for any other word (vectors, TIME_HIGH, skipped words, handled
    here) and for a TIME_LOW back-step.
    """
    hw = (wrap << 24) | (high << 12)
    neg = np.int64(0)
    skipped = 0
    j = i
    jth = i  # words[jth:j] hold no TIME_HIGH
    while j < iend:
        # the straight-line loop: ADDR_Y, ADDR_X and TIME_LOW until another word type
        while j < iend:
            w = np.int64(words[np.uint64(j)])
            typ = w >> 12
            if ((HOT_TYPES >> typ) & 1) == 0:
                break
            v = w & 0xFFF
            m = tl_mask[typ]
            lown = (v & m) | (low & ~m)
            if lown < low:
                break  # a TIME_LOW back-step
            low = lown
            a = v & 0x7FF
            un = np.uint64(n)
            x[un] = a
            y[un] = cy
            t[un] = hw | low
            p[un] = v >> 11
            n += typ == 0x2
            cy = a if typ == 0x0 else cy
            j += 1
        if j >= iend:
            break
        w = np.int64(words[j])
        typ = w >> 12
        v = w & 0xFFF
        if typ == 0x6:  # only a back-step leaves the loop at a TIME_LOW
            neg = np.int64(-1)
            break
        if typ == 0x4 or typ == 0x5:
            mask = v if typ == 0x4 else v & 0xFF
            step = 12 if typ == 0x4 else 8
            tv = hw | low
            # branch-free compaction: all ``step`` slots are written, the cursor advances by the mask bit
            for k in range(step):
                un = np.uint64(n)
                x[un] = xb + k
                y[un] = cy
                t[un] = tv
                p[un] = pol
                n += (mask >> k) & 1
            xb += step
        elif typ == 0x3:
            xb = v & 0x7FF
            pol = v >> 11
        elif typ == 0x8:
            if _has_time_low(words, jth, j):
                tprev = hw | low  # the time of the last TIME_LOW
            if high - v >= WRAP_BACK_MIN:
                wrap += 1
            elif v < high:
                neg = np.int64(-1)
                break
            high = v
            hw = (wrap << 24) | (high << 12)
            jth = j + 1
        else:
            skipped += 1
        j += 1
    if neg >= 0 and _has_time_low(words, jth, iend):
        tprev = hw | low
    return neg >= 0, n, cy, xb, pol, high, low, wrap, tprev, skipped


@nb.njit(cache=True, nogil=True, boundscheck=False)
def decode_evt3(words, i0, x, y, t, p, n0, state):
    """Decodes ``words[i0:]`` into ``x, y, t, p[n0:]`` until the words end or fewer than 12 slots are left.

    The words go in sub-blocks of :data:`SUB_WORDS`. Each is first decoded by :func:`_fast_pass`, on the
    assumption that the time never goes back in it (no TIME_LOW below the one before, no TIME_HIGH jitter
    backwards, the time at its start not below the last TIME_LOW's nor, when clamping, the running maximum):
    then no back-step and no clamp can happen, every event's t is the decoded time, and the loop keeps no time
    bookkeeping. Where the assumption fails, the sub-block is decoded again from its start state, word by word,
    with the clamp and back-step accounting. Both give the same events and state, so how a stream is cut into
    blocks or chunks changes nothing (tests/test_raw_evt3.py compares both with an independent decoder).

    Returns ``(i, n)``: the next word to decode and the number of events now in the output arrays.
    """
    cap = t.shape[0]
    nw = words.shape[0]
    i = i0
    n = n0
    if i >= nw:
        return i, n
    cy = state[S_Y]
    xb = state[S_XBASE]
    pol = state[S_POL]
    high = state[S_HIGH]
    low = state[S_LOW]
    wrap = state[S_WRAP]
    have = state[S_HAVE_HIGH]
    tmax = state[S_TMAX]
    tprev = state[S_TPREV]
    n_back = state[S_N_BACKSTEP]
    n_clamped = state[S_N_CLAMPED]
    max_back = state[S_MAX_BACK]
    n_notime = state[S_N_NO_TIME]
    n_other = state[S_N_OTHER]
    clamp = state[S_CLAMP]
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
            have = 1
        else:
            n_other += 1
    # -1 for TIME_LOW, else 0, read from memory in the loop: a select on ``typ == 6`` whose result feeds the
    # back-step test would be compiled to a branch on the word type, the mispredicted branch this loop avoids
    tl_mask = np.zeros(16, np.int64)
    tl_mask[0x6] = -1
    while i < nw and n + MAX_EVENTS_PER_WORD <= cap:
        iend = min(nw, i + min(SUB_WORDS, (cap - n) // MAX_EVENTS_PER_WORD))
        floor = max(tprev, tmax) if clamp != 0 else tprev
        if ((wrap << 24) | (high << 12) | low) >= floor:
            ok, n2, cy2, xb2, pol2, high2, low2, wrap2, tprev2, skipped = _fast_pass(
                words, i, iend, x, y, t, p, n, cy, xb, pol, high, low, wrap, tprev, tl_mask)
            if ok:
                if n2 > n:
                    tmax = t[n2 - 1]
                n, cy, xb, pol, high, low, wrap, tprev = n2, cy2, xb2, pol2, high2, low2, wrap2, tprev2
                n_other += skipped
                i = iend
                continue
        # exact pass: te is the time an event emitted now gets (max(tcur, tmax) with clamping), cl 1 when that
        # is a clamp; both change only at TIME_LOW / TIME_HIGH words
        tcur = (wrap << 24) | (high << 12) | low
        te, cl = emission_time(tcur, tmax, clamp)
        for j in range(i, iend):
            w = np.int64(words[j])
            typ = w >> 12
            if typ == 0x2 or typ == 0x0:
                isx = typ >> 1
                v = w & 0x7FF
                x[n] = v
                y[n] = cy
                t[n] = te
                p[n] = (w >> 11) & 1
                n += isx
                if isx:
                    tmax = te
                    n_clamped += cl
                else:
                    cy = v
            elif typ == 0x4 or typ == 0x5:
                if typ == 0x4:
                    mask = w & 0xFFF
                    step = 12
                else:
                    mask = w & 0xFF
                    step = 8
                m0 = n
                for k in range(step):
                    x[n] = xb + k
                    y[n] = cy
                    t[n] = te
                    p[n] = pol
                    n += (mask >> k) & 1
                if n > m0:
                    tmax = te
                    n_clamped += cl * (n - m0)
                xb += step
            elif typ == 0x6 or typ == 0x8:
                if typ == 0x6:
                    low = w & 0xFFF
                    traw = (wrap << 24) | (high << 12) | low
                    if traw < tprev:
                        n_back += 1
                        if tprev - traw > max_back:
                            max_back = tprev - traw
                    tprev = traw
                else:
                    newhigh = w & 0xFFF
                    if high - newhigh >= WRAP_BACK_MIN:
                        wrap += 1
                    high = newhigh
                tcur = (wrap << 24) | (high << 12) | low
                te, cl = emission_time(tcur, tmax, clamp)
            elif typ == 0x3:
                xb = w & 0x7FF
                pol = (w >> 11) & 1
            else:
                n_other += 1
        i = iend
    state[S_Y] = cy
    state[S_XBASE] = xb
    state[S_POL] = pol
    state[S_HIGH] = high
    state[S_LOW] = low
    state[S_WRAP] = wrap
    state[S_HAVE_HIGH] = have
    state[S_T] = (wrap << 24) | (high << 12) | low
    state[S_TMAX] = tmax
    state[S_N_BACKSTEP] = n_back
    state[S_N_CLAMPED] = n_clamped
    state[S_MAX_BACK] = max_back
    state[S_LAST_TYPE] = np.int64(words[i - 1]) >> 12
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
