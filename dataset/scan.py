"""Scan a recording: its event count, time span and ON count, by streaming every chunk once."""

from __future__ import annotations

import numpy as np

from dataset.errors import EsuavError
from dataset.progress import progress
from dataset.recording import DEFAULT_CHUNK


def scan(rec, chunk_size: int = DEFAULT_CHUNK, *, show_progress: bool | None = False,
         max_gap_us: int | None = None) -> dict:
    """Counts events and the time span by streaming the whole recording.

    Args:
        rec: an open recording (:func:`dataset.readers.open_recording`).
        chunk_size: events per streamed chunk.
        show_progress: a progress bar on stderr (None: only on a terminal).
        max_gap_us: a time gap between consecutive events longer than this raises (None: no limit).

    Returns:
        ``{"n_events", "t_start_us", "t_end_us", "n_on", "largest_gap"}``: the count, the first and last
        timestamps (us; None when the recording holds no events), the number of ON events, and the largest gap
        ``(gap us, index of the event after it, t before it)`` or None.

    Raises:
        EsuavError: a gap longer than ``max_gap_us``.
    """
    n, t0, t1, n_on = 0, None, None, 0
    gap = None
    t_last = None
    for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="scan"):
        if c.size == 0:
            continue
        cand = [] if t_last is None else [(int(c.t[0]) - t_last, n, t_last)]
        if c.size > 1:
            d = c.t[1:] - c.t[:-1]
            i = int(np.argmax(d))
            cand.append((int(d[i]), n + i + 1, int(c.t[i])))
        for g in cand:
            if gap is None or g[0] > gap[0]:
                gap = g
        n += c.size
        n_on += int(np.count_nonzero(c.p))
        lo, hi = int(c.t.min()), int(c.t.max())
        t0 = lo if t0 is None else min(t0, lo)
        t1 = hi if t1 is None else max(t1, hi)
        t_last = int(c.t[-1])
        if max_gap_us is not None and gap is not None and gap[0] > max_gap_us:
            refuse_gap(gap, t0, max_gap_us, getattr(rec.info, "source", None))
    return {"n_events": n, "t_start_us": t0, "t_end_us": t1, "n_on": n_on, "largest_gap": gap}


def refuse_gap(gap, t_start, max_gap_us, path) -> None:
    """Raises the one-line error for a time gap over the limit (``gap`` as :func:`scan` gives it)."""
    from dataset.eventfile import describe_gap

    raise EsuavError(describe_gap(gap[0], gap[1], gap[2], t_start) + f", longer than the "
                     f"{max_gap_us / 1e6:g} s limit (a corrupt clock?); pass --allow-gaps to accept it, or "
                     f"raise --max-gap-s", path=path)
