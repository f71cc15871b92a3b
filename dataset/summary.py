"""One-pass summary of a recording: event count, time span and ON count, one Numba pass over each chunk.

``esuav info`` needs these for formats whose header does not carry them (RAW, DAT, text): the chunks are
streamed once and each is read once (t and p together), whatever the file length.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dataset.progress import progress
from dataset.recording import DEFAULT_CHUNK

SCAN_CHUNK = 1 << 18  # events per chunk for a summary: a chunk's arrays (3.4 MB) stay in cache between the
# decoder writing them and this pass reading them (1 Mi-event chunks measured ~20 % slower on the sky stream)

# accumulator slots (int64[8]): count, smallest / largest t, ON count, last t, and the largest gap between
# consecutive events (its length, the index of the event after it, the t before it; A_HAS_GAP = 0 until two
# events were seen)
A_N, A_TMIN, A_TMAX, A_ON, A_LAST, A_GAP, A_GAP_AT, A_GAP_T, A_HAS_GAP = range(9)


def new_accumulator() -> np.ndarray:
    """An empty accumulator: no events, the time span undefined."""
    acc = np.zeros(9, np.int64)
    acc[A_TMIN] = np.iinfo(np.int64).max
    acc[A_TMAX] = np.iinfo(np.int64).min
    return acc


@nb.njit(cache=True, nogil=True, boundscheck=False)
def accumulate(t, p, acc):
    """Adds a chunk (``t`` in us, ``p`` polarity, same length) to ``acc``: count, smallest and largest t, the
    number of events with ``p != 0``, and the largest gap t[i] - t[i-1] over the whole stream (the first of
    equal ones)."""
    n = t.shape[0]
    lo = acc[A_TMIN]
    hi = acc[A_TMAX]
    last = acc[A_LAST]
    gap = acc[A_GAP]
    gap_at = acc[A_GAP_AT]
    gap_t = acc[A_GAP_T]
    has = acc[A_HAS_GAP]
    base = acc[A_N]
    on = 0
    for i in range(n):
        v = t[i]
        lo = min(lo, v)
        hi = max(hi, v)
        on += p[i] != 0
        if base + i > 0:
            d = v - last
            if has == 0 or d > gap:
                gap = d
                gap_at = base + i
                gap_t = last
                has = 1
        last = v
    acc[A_N] += n
    acc[A_TMIN] = lo
    acc[A_TMAX] = hi
    acc[A_ON] += on
    acc[A_LAST] = last
    acc[A_GAP] = gap
    acc[A_GAP_AT] = gap_at
    acc[A_GAP_T] = gap_t
    acc[A_HAS_GAP] = has


def summary_of(acc: np.ndarray) -> dict:
    """The dict of :func:`summarize` from an accumulator."""
    n = int(acc[A_N])
    gap = (int(acc[A_GAP]), int(acc[A_GAP_AT]), int(acc[A_GAP_T])) if acc[A_HAS_GAP] else None
    return {"n_events": n, "t_start_us": int(acc[A_TMIN]) if n else None,
            "t_end_us": int(acc[A_TMAX]) if n else None, "n_on": int(acc[A_ON]), "largest_gap": gap}


def summarize(rec, chunk_size: int = DEFAULT_CHUNK, *, show_progress: bool | None = False) -> dict:
    """Streams the whole recording once (:func:`dataset.scan.scan` with no gap limit).

    Returns:
        ``{"n_events", "t_start_us", "t_end_us", "n_on", "largest_gap"}``: the count, the smallest and largest t
        (us; None when there is no event), the number of ON events and the largest gap between consecutive
        events ``(gap us, index of the event after it, t before it)`` or None.
    """
    acc = new_accumulator()
    for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="scan"):
        if c.size:
            accumulate(np.ascontiguousarray(c.t), np.ascontiguousarray(c.p), acc)
    return summary_of(acc)
