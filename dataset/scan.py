"""Scan a recording: its event count, time span, ON count and largest time gap, streaming every chunk once
(one Numba pass per chunk: dataset/summary.py)."""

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
    from dataset.summary import A_GAP, A_HAS_GAP, A_TMIN, accumulate, new_accumulator, summary_of

    acc = new_accumulator()
    for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="scan"):
        if c.size == 0:
            continue
        accumulate(np.ascontiguousarray(c.t), np.ascontiguousarray(c.p), acc)
        if max_gap_us is not None and acc[A_HAS_GAP] and acc[A_GAP] > max_gap_us:
            s = summary_of(acc)
            refuse_gap(s["largest_gap"], int(acc[A_TMIN]), max_gap_us, getattr(rec.info, "source", None))
    return summary_of(acc)


def refuse_gap(gap, t_start, max_gap_us, path) -> None:
    """Raises the one-line error for a time gap over the limit (``gap`` as :func:`scan` gives it)."""
    from dataset.eventfile import describe_gap

    raise EsuavError(describe_gap(gap[0], gap[1], gap[2], t_start) + f", longer than the "
                     f"{max_gap_us / 1e6:g} s limit (a corrupt clock?); pass --allow-gaps to accept it, or "
                     f"raise --max-gap-s", path=path)
