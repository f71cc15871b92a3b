"""A progress bar over event chunks (tqdm on stderr, only when it is a terminal or asked for)."""

from __future__ import annotations

import sys
from typing import Iterable, Iterator

from dataset.errors import raise_if_terminated
from dataset.events import Events


def progress(chunks: Iterable[Events], rec=None, *, enabled: bool | None = None, desc: str = "") -> Iterator[Events]:
    """Yields ``chunks`` unchanged, showing events processed (and the total when the recording knows it).

    Each chunk is also a safe point for a SIGTERM whose raise was lost (:func:`raise_if_terminated`).
    """
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        for c in chunks:
            raise_if_terminated()
            yield c
        return
    from tqdm import tqdm

    total = getattr(getattr(rec, "info", None), "n_events", None)
    with tqdm(total=total, unit="ev", unit_scale=True, desc=desc, file=sys.stderr, leave=False) as bar:
        for c in chunks:
            raise_if_terminated()
            bar.update(c.size)
            yield c
