"""Scan a recording: its event count, time span and ON count, by streaming every chunk once."""

from __future__ import annotations

import numpy as np

from dataset.progress import progress
from dataset.recording import DEFAULT_CHUNK


def scan(rec, chunk_size: int = DEFAULT_CHUNK, *, show_progress: bool = False) -> dict:
    """Counts events and the time span by streaming the whole recording.

    Args:
        rec: an open recording (:func:`dataset.readers.open_recording`).
        chunk_size: events per streamed chunk.
        show_progress: a progress bar on stderr.

    Returns:
        ``{"n_events", "t_start_us", "t_end_us", "n_on"}``: the count, the first and last timestamps (us; None
        when the recording holds no events) and the number of ON events.
    """
    n, t0, t1, n_on = 0, None, None, 0
    for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="scan"):
        if c.size == 0:
            continue
        n += c.size
        n_on += int(np.count_nonzero(c.p))
        lo, hi = int(c.t.min()), int(c.t.max())
        t0 = lo if t0 is None else min(t0, lo)
        t1 = hi if t1 is None else max(t1, hi)
    return {"n_events": n, "t_start_us": t0, "t_end_us": t1, "n_on": n_on}
