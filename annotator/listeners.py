"""The change listeners of the annotator's models: views subscribe, the model notifies.

A model (:class:`annotator.model.AnnotationModel`, :class:`annotator.proposals.ProposalSet`) owns one
:class:`Listeners` and calls it with what changed ("edit", "progress", "job", ...). A listener that raises is
reported on stderr and the others still run: a broken view must not break the model it shows.
"""

from __future__ import annotations

import traceback
from typing import Callable


class Listeners:
    """Callables ``fn(what: str)``, called in subscription order."""

    def __init__(self) -> None:
        self._fns: list[Callable[[str], None]] = []

    def subscribe(self, fn: Callable[[str], None]) -> None:
        """Adds ``fn``; it is called after every later change."""
        self._fns.append(fn)

    def __call__(self, what: str) -> None:
        """Calls every listener with ``what`` (a copy of the list: a listener may subscribe another)."""
        for fn in list(self._fns):
            try:
                fn(what)
            except Exception:
                traceback.print_exc()

    def __len__(self) -> int:
        return len(self._fns)
