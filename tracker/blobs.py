"""``BlobTracker``: the Python face of the Numba blob-tracker core (seed, step, samples, checkpoints).

Example::

    trk = BlobTracker(width=1280, height=720)
    trk.seed(blob_id=1, target=1, t_us=1_500_000, x=640.0, y=300.0)
    for chunk in rec.chunks():
        res = trk.step(chunk)        # res.assign, res.label, res.target, row-aligned with chunk
    tracks = trk.samples()           # one row per blob per millisecond
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from tracker.checkpoint import Checkpoint, make_checkpoint
from tracker.lifecycle import free_slot, initiate_slot
from tracker.params import BlobParams
from tracker.propagate import grow_samples, new_samples, new_work, process_chunk
from tracker.associate import grid_remove
from tracker.state import (AMBIGUOUS, CANDIDATE, LOST, LOST_REASONS, LOST_REMOVED, NO_END, UNASSOCIATED,
                           VALID, copy_into, grow_state, new_state)

__all__ = ["BlobTracker", "StepResult", "UNASSOCIATED", "AMBIGUOUS"]


class StepResult(NamedTuple):
    """Per-event outputs of :meth:`BlobTracker.step`, row-aligned with the chunk.

    Attributes:
        assign: int64, the blob id the event updated, or ``UNASSOCIATED`` (-1) / ``AMBIGUOUS`` (-2).
        label: uint8, 1 when the event lies in the support of a VALID blob with ``target >= 1``.
        target: int32, that blob's target (0 otherwise).
    """

    assign: np.ndarray
    label: np.ndarray
    target: np.ndarray


class BlobTracker:
    """Asynchronous per-event blob tracker over preallocated Numba state.

    Args:
        width, height: sensor, px.
        params: :class:`BlobParams`.
        capacity: initial number of blob slots (grows on demand when seeding).
        direction: +1 propagates forward in time; -1 backward (feed chunks in non-increasing time, each chunk
            itself in non-increasing time, e.g. ``events.take(slice(None, None, -1))``).
    """

    def __init__(self, *, width: int, height: int, params: BlobParams | None = None, capacity: int = 64,
                 direction: int = 1) -> None:
        if direction not in (1, -1):
            raise EsuavError(f"direction must be +1 or -1, got {direction!r}")
        if width <= 0 or height <= 0:
            raise EsuavError(f"impossible sensor geometry {width}x{height}")
        self.width, self.height = int(width), int(height)
        self.params = params or BlobParams()
        self.direction = int(direction)
        self.prm = self.params.to_array(self.width, self.height)
        self.state = new_state(max(1, int(capacity)), width=self.width, height=self.height,
                               ring_len=self.params.ring_len, cell_px=self.params.coarse_gate_px)
        self._smp = new_samples(max(4096, 64 * self.capacity))
        self._work = new_work(self.capacity)
        self._t_last: int | None = None  # last event time fed, us

    # -- blobs ------------------------------------------------------------------------------------------
    @property
    def capacity(self) -> int:
        return int(self.state.status.shape[0])

    def _grow(self, capacity: int) -> None:
        self.state = grow_state(self.state, capacity)
        self._work = new_work(capacity)

    def slot_of(self, blob_id: int) -> int | None:
        """Slot of an active (CANDIDATE / VALID) blob with this id, or None."""
        s = self.state
        hit = np.flatnonzero((s.blob_id == blob_id) & ((s.status == VALID) | (s.status == CANDIDATE)))
        return int(hit[0]) if hit.size else None

    def seed(self, *, blob_id: int, target: int, t_us: int, x: float, y: float, end_us: int | None = None,
             l1: float | None = None, l2: float | None = None, theta: float = 0.0,
             status: int = VALID, vx: float | None = None, vy: float | None = None) -> int:
        """Starts a blob at ``(x, y)`` px that exists from ``t_us`` on (in the direction of propagation).

        Args:
            blob_id: the tracker id (unique among active blobs).
            target: UAV identity; ``>= 1`` makes its support label events, 0 tracks without labelling.
            t_us: seed time, us. Events before it (after it, backward) are not seen by this blob.
            x, y: centre, px. l1, l2: initial scales, px (default ``params.lambda_init``). theta: rad.
            end_us: the blob ends exactly there: it handles events with ``t < end_us`` (backward: ``t > end_us``).
            status: VALID (annotated seed) or CANDIDATE (detector proposals).
            vx, vy: initial velocity, px/s in real time (default: at rest); e.g. from a seed given twice.
        Returns:
            The slot index.
        """
        p = self.params
        i = self._initiate(blob_id=blob_id, target=target, t_us=t_us, x=x, y=y, end_us=end_us,
                           l1=float(l1 if l1 is not None else p.lambda_init),
                           l2=float(l2 if l2 is not None else p.lambda_init), theta=theta, status=status)
        if vx is not None or vy is not None:
            self.state.x[i, 2] = self.direction * float(vx or 0.0)
            self.state.x[i, 3] = self.direction * float(vy or 0.0)
        return i

    # the slot a new seed takes, ``-1`` when none (a Numba kernel over ``status``)
    _pick_slot = staticmethod(free_slot)

    def _initiate(self, *, blob_id: int, target: int, t_us: int, x: float, y: float, end_us: int | None,
                  l1: float, l2: float, theta: float, status: int) -> int:
        """Checks a seed and initiates its blob in the slot :attr:`_pick_slot` gives (growing the state when
        none is free); returns the slot. ``l1``, ``l2``: px, already resolved."""
        if status not in (VALID, CANDIDATE):
            raise EsuavError("a blob is seeded VALID or CANDIDATE")
        if not (0.0 <= x <= self.width - 1 and 0.0 <= y <= self.height - 1):
            raise EsuavError(f"seed ({x}, {y}) lies outside the {self.width}x{self.height} sensor")
        if self.slot_of(blob_id) is not None:
            raise EsuavError(f"blob id {blob_id} is already active")
        i = self._pick_slot(self.state.status)
        if i < 0:
            self._grow(2 * self.capacity)
            i = self._pick_slot(self.state.status)
        d = self.direction
        initiate_slot(self.state, self.prm, i, int(blob_id), int(target), int(status), d * int(t_us),
                      NO_END if end_us is None else d * int(end_us), float(x), float(y), float(l1), float(l2),
                      float(theta), float(self.params.rate_init))
        return i

    def end(self, blob_id: int, t_us: int) -> None:
        """Sets the end time of an active blob (it handles events with ``t < t_us``, backward ``t > t_us``)."""
        i = self.slot_of(blob_id)
        if i is None:
            raise EsuavError(f"no active blob with id {blob_id}")
        self.state.t_end[i] = self.direction * int(t_us)

    def remove(self, blob_id: int) -> None:
        """Stops an active blob now (status LOST, reason ``removed``)."""
        i = self.slot_of(blob_id)
        if i is None:
            raise EsuavError(f"no active blob with id {blob_id}")
        s = self.state
        s.status[i] = LOST
        s.reason[i] = LOST_REMOVED
        grid_remove(s, i)

    # -- propagation ------------------------------------------------------------------------------------
    def step(self, events: Events) -> StepResult:
        """Feeds one chunk (time order of the direction) and returns the per-event outputs."""
        x, y, t, p = Events.coerce(events)
        n = t.shape[0]
        assign = np.empty(n, np.int64)
        label = np.empty(n, np.uint8)
        target = np.empty(n, np.int32)
        if n == 0:
            return StepResult(assign, label, target)
        d = self.direction
        if self._t_last is not None and d * int(t[0]) < d * self._t_last:
            raise EsuavError("events go back in time (in the direction of propagation) across chunks")
        if n > 1 and bool(np.any(d * np.diff(t) < 0)):
            raise EsuavError("events within a chunk are not ordered in the direction of propagation")
        start = 0
        while True:
            start = self._process(x, y, t, p, d, start, assign, label, target)
            if start >= n:
                break
            self._make_room()
        self._t_last = int(t[-1])
        return StepResult(assign, label, target)

    def _process(self, x, y, t, p, d, start, assign, label, target) -> int:
        """Runs the chunk kernel from event ``start``; returns where it stopped (``n`` when done, earlier when a
        buffer it writes is full: :meth:`_make_room`, then again)."""
        work, slots, dist = self._work
        return process_chunk(self.state, self.prm, x, y, t, p, d, start, assign, label, target, self._smp,
                             work, slots, dist)

    def _make_room(self) -> None:
        """Grows what made the kernel stop (here: the trajectory-sample buffer)."""
        self._smp = grow_samples(self._smp, 2 * self._smp.blob_id.shape[0] + self.capacity)

    # -- outputs ----------------------------------------------------------------------------------------
    def samples(self, *, clear: bool = False) -> dict[str, np.ndarray]:
        """Trajectory samples, one row per active blob per millisecond (copies).

        Keys: ``blob_id`` int64, ``t_us`` int64, ``x, y`` px, ``vx, vy`` px/s, ``l1, l2`` px, ``theta`` rad
        (float32), ``status`` int8. ``clear=True`` empties the buffer afterwards (streaming use).
        """
        b = self._smp
        n = int(b.n[0])
        out = {"blob_id": b.blob_id[:n].copy(), "t_us": b.t_us[:n].copy()}
        for j, name in enumerate(("x", "y", "vx", "vy", "l1", "l2", "theta")):
            out[name] = b.val[:n, j].copy()
        out["status"] = b.status[:n].copy()
        if clear:
            b.n[0] = 0
        return out

    def blobs(self, *, include_lost: bool = False) -> dict[str, np.ndarray]:
        """State of the active slots (and LOST ones with ``include_lost``), one row per slot.

        Keys: ``slot, blob_id, target, status, x, y, vx, vy, l1, l2, theta, n_events, t_last`` (us, last
        update), ``reason`` (lost reason name).
        """
        s = self.state
        keep = (s.status == VALID) | (s.status == CANDIDATE)
        if include_lost:
            keep |= s.status == LOST
        idx = np.flatnonzero(keep)
        d = self.direction
        return {
            "slot": idx, "blob_id": s.blob_id[idx].copy(), "target": s.target[idx].copy(),
            "status": s.status[idx].copy(), "x": s.x[idx, 0].copy(), "y": s.x[idx, 1].copy(),
            "vx": d * s.x[idx, 2], "vy": d * s.x[idx, 3], "l1": s.x[idx, 4].copy(), "l2": s.x[idx, 5].copy(),
            "theta": s.x[idx, 6].copy(), "n_events": s.n_events[idx].copy(), "t_last": d * s.t_update[idx],
            "reason": np.array([LOST_REASONS[int(r)] for r in s.reason[idx]], dtype=object),
        }

    # -- checkpoints ------------------------------------------------------------------------------------
    def checkpoint(self) -> Checkpoint:
        """A copy of the complete state (see :mod:`tracker.checkpoint`)."""
        return make_checkpoint(self.state, direction=self.direction, prm=self.prm, width=self.width,
                               height=self.height, n_samples=int(self._smp.n[0]), t_us=self._t_last)

    def restore(self, cp: Checkpoint) -> None:
        """Returns to ``cp``: the state is copied back, trajectory samples taken after it are dropped."""
        if cp.direction != self.direction or (cp.width, cp.height) != (self.width, self.height):
            raise EsuavError("checkpoint is for another direction or sensor geometry")
        if not np.array_equal(cp.prm, self.prm):
            raise EsuavError("checkpoint was taken with other tracker parameters")
        if cp.state.x.shape == self.state.x.shape:
            copy_into(self.state, cp.state)
        else:
            self.state = type(self.state)(*(a.copy() for a in cp.state))
            self._work = new_work(self.capacity)
        self._smp.n[0] = min(int(self._smp.n[0]), cp.n_samples)
        self._t_last = cp.t_us

    @classmethod
    def from_checkpoint(cls, cp: Checkpoint, params: BlobParams) -> "BlobTracker":
        """A new tracker in the state of ``cp`` (its sample buffer starts empty)."""
        trk = cls(width=cp.width, height=cp.height, params=params, capacity=cp.state.x.shape[0],
                  direction=cp.direction)
        trk.restore(cp)
        trk._smp.n[0] = 0
        return trk
