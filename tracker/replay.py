"""The definition of a replay: which seeds one direction runs, and exactly where they enter the event stream.

Both ``esuav label`` (:mod:`tracker.label`, one pass per direction) and the annotator
(``annotator.propagation``, checkpointed blocks) feed events through a :class:`SeededRun`, so that they give
identical labels by construction. Everything is in *processing time* ``tau = direction * t_us`` (us):

A :class:`RunSeed` is derived from a project tracker (:class:`tracker.project.TrackerSeed`, seeded at ``t_us``)
by :func:`run_seed`:

* Forward seeds (:func:`direction_seeds`, ``direction=+1``): every tracker whose end is after its seed,
  at ``tau = t_us``, ending at ``tau_end = end_us`` (exclusive; ``NO_END``: no end).
* Backward seeds (``direction=-1``): every tracker with ``start_us < t_us``, propagated over
  ``[start_us, t_us)``: ``tau = -(t_us - 1)``, ``tau_end = -(start_us - 1)``.
* Seeds are placed in the order ``(tau, id)``; a seed at ``tau_s`` is placed after every event with
  ``tau < tau_s`` and before the others (how the stream is cut into chunks or blocks does not matter).
* The tracker starts with the first seed: events before it are not given to the tracker at all, so its state
  (the background-density estimate and the trajectory clock included) does not depend on where the stream
  was opened. Events not given to the tracker get ``assign = UNASSOCIATED``, ``label = target = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset.events import Events
from tracker.blobs import StepResult
from tracker.project import TrackerSeed
from tracker.state import NO_END, UNASSOCIATED


@dataclass(frozen=True)
class RunSeed:
    """A tracker as one direction sees it, in processing time (``tau_end`` = NO_END: no end); scales px."""

    id: int
    target: int
    tau: int
    x: float
    y: float
    tau_end: int = NO_END
    l1: float | None = None
    l2: float | None = None
    vx: float | None = None  # seed velocity, px/s (real time)
    vy: float | None = None


def run_seed(seed: TrackerSeed, direction: int) -> RunSeed | None:
    """The processing-time view of ``seed`` for one direction (+1 / -1), or None when that direction has
    nothing to do for it (the rules at the top of this module)."""
    t_us, end_us, start_us = int(seed.t_us), seed.end_us, seed.start_us
    if direction == 1:
        if end_us is not None and end_us <= t_us:
            return None
        return RunSeed(seed.id, seed.target, t_us, seed.x, seed.y, NO_END if end_us is None else int(end_us),
                       seed.l1, seed.l2, seed.vx, seed.vy)
    if start_us is None or start_us >= t_us:
        return None
    return RunSeed(seed.id, seed.target, -(t_us - 1), seed.x, seed.y, -(int(start_us) - 1), seed.l1, seed.l2,
                   seed.vx, seed.vy)


def direction_seeds(trackers, direction: int) -> list[RunSeed]:
    """The seeds of ``direction`` (+1 / -1) for project trackers (:class:`tracker.project.TrackerSeed`),
    in placing order ``(tau, id)``."""
    seeds = (run_seed(t, direction) for t in trackers)
    return sorted((s for s in seeds if s is not None), key=lambda s: (s.tau, s.id))


class SeededRun:
    """A tracker (``tracker.blobs.BlobTracker`` or alike) plus the seeds it still has to place.

    Args:
        tracker: a fresh tracker of the run's direction, or one restored from a checkpoint taken by a run
            with the same seeds at processing time ``tau_now``.
        seeds: the run's seeds (any order; objects with ``id, target, tau, x, y, tau_end`` and optional
            ``l1, l2``).
        tau_now: seeds with ``tau < tau_now`` are taken as already placed (None: none is).
    """

    def __init__(self, tracker, seeds, *, tau_now: int | None = None) -> None:
        self.tracker = tracker
        self.direction = int(tracker.direction)
        self.seeds = sorted(seeds, key=lambda s: (s.tau, s.id))
        self.next = 0 if tau_now is None else sum(1 for s in self.seeds if s.tau < tau_now)
        schedule = getattr(tracker, "schedule", None)
        if schedule is not None:  # the UAV layer (tracker.uav.tracker.UavTracker): UAV ends and cuts
            schedule(self.seeds, self.next)

    @property
    def started(self) -> bool:
        """Whether the first seed has been placed (events before it are not fed)."""
        return self.next > 0

    def _place(self, s) -> None:
        d = self.direction
        vel = {}
        if getattr(s, "vx", None) is not None or getattr(s, "vy", None) is not None:
            vel = {"vx": s.vx, "vy": s.vy}
        self.tracker.seed(blob_id=s.id, target=s.target, t_us=d * s.tau, x=s.x, y=s.y,
                          end_us=None if s.tau_end >= NO_END else d * s.tau_end,
                          l1=getattr(s, "l1", None), l2=getattr(s, "l2", None), **vel)

    def place_until(self, tau: int) -> None:
        """Places the seeds with ``tau_s < tau`` (call once no event before ``tau`` remains to be fed)."""
        while self.next < len(self.seeds) and self.seeds[self.next].tau < tau:
            self._place(self.seeds[self.next])
            self.next += 1

    def feed(self, events: Events) -> StepResult:
        """Feeds a chunk in processing order; returns the per-event outputs (row-aligned with the chunk)."""
        n = events.size
        assign = np.full(n, UNASSOCIATED, np.int64)
        label = np.zeros(n, np.uint8)
        target = np.zeros(n, np.int32)
        if n == 0:
            return StepResult(assign, label, target)
        tau = events.t if self.direction == 1 else -events.t
        pos = 0
        if not self.started:
            if not self.seeds:
                return StepResult(assign, label, target)
            pos = int(np.searchsorted(tau, self.seeds[0].tau, side="left"))
            if pos == n:
                return StepResult(assign, label, target)
        while self.next < len(self.seeds) and self.seeds[self.next].tau <= int(tau[-1]):
            cut = max(pos, int(np.searchsorted(tau, self.seeds[self.next].tau, side="left")))
            self._step(events, pos, cut, assign, label, target)
            pos = cut
            self._place(self.seeds[self.next])
            self.next += 1
        self._step(events, pos, n, assign, label, target)
        return StepResult(assign, label, target)

    def _step(self, events: Events, a: int, b: int, assign, label, target) -> None:
        if b <= a:
            return
        res = self.tracker.step(events.slice(a, b))
        assign[a:b] = res.assign
        label[a:b] = res.label
        target[a:b] = res.target
