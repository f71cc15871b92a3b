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

# accumulator slots (int64[4])
A_N, A_TMIN, A_TMAX, A_ON = range(4)


def new_accumulator() -> np.ndarray:
    """An empty accumulator: no events, the time span undefined."""
    acc = np.zeros(4, np.int64)
    acc[A_TMIN] = np.iinfo(np.int64).max
    acc[A_TMAX] = np.iinfo(np.int64).min
    return acc


@nb.njit(cache=True, nogil=True, boundscheck=False)
def accumulate(t, p, acc):
    """Adds a chunk (``t`` in us, ``p`` polarity, same length) to ``acc``: count, smallest and largest t, the
    number of events with ``p != 0``."""
    n = t.shape[0]
    lo = acc[A_TMIN]
    hi = acc[A_TMAX]
    on = 0
    for i in range(n):
        v = t[i]
        lo = min(lo, v)
        hi = max(hi, v)
        on += p[i] != 0
    acc[A_N] += n
    acc[A_TMIN] = lo
    acc[A_TMAX] = hi
    acc[A_ON] += on


def summarize(rec, chunk_size: int = DEFAULT_CHUNK, *, show_progress: bool = False) -> dict:
    """Streams the whole recording once.

    Returns:
        ``{"n_events", "t_start_us", "t_end_us", "n_on"}``: the count, the smallest and largest t (us; None
        when there is no event) and the number of ON events.
    """
    acc = new_accumulator()
    for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="scan"):
        if c.size:
            accumulate(np.ascontiguousarray(c.t), np.ascontiguousarray(c.p), acc)
    n = int(acc[A_N])
    return {"n_events": n, "t_start_us": int(acc[A_TMIN]) if n else None,
            "t_end_us": int(acc[A_TMAX]) if n else None, "n_on": int(acc[A_ON])}
