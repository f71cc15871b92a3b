"""``UavTracker``: the blob tracker with the UAV layer, and :func:`make_tracker`, the one factory that
``esuav label`` and the annotator both build their trackers with.

Example::

    trk = make_tracker(width=1280, height=720, params=BlobParams(), direction=1, uavs={1: UavOptions()})
    trk.schedule(seeds)                     # tracker.replay.SeededRun does this: the UAVs' ends and cuts
    trk.seed(blob_id=1, target=1, t_us=1_500_000, x=640.0, y=300.0)
    res = trk.step(chunk)                   # as BlobTracker.step; automatic blobs label events of their UAV

UAV rows are added in the order in which their first seed is placed (a pure function of the seeds), with the
options of ``uavs`` (defaults for a target it does not name). With every UAV switched off, :func:`make_tracker`
returns a plain :class:`tracker.blobs.BlobTracker`, so that such a project replays exactly as without the layer.
"""

from __future__ import annotations

import math

import numpy as np

from dataset.errors import EsuavError
from tracker.blobs import BlobTracker
from tracker.checkpoint import Checkpoint, make_checkpoint
from tracker.params import BlobParams
from tracker.propagate import new_samples
from tracker.state import CANDIDATE, LOST_REASONS, NO_END, NO_TICK, VALID
from tracker.uav.gate import set_gate
from tracker.uav.options import J_ENABLED, N_UOPT, UavOptions
from tracker.uav.propagate import process_chunk_uav
from tracker.uav.spawn import auto_end, lowest_inactive
from tracker.uav.state import (U_COASTING, U_ENDED, U_IDLE, U_TRACKING, UEND_NONE, UEND_REASONS, UavState,
                               grow_blob_slots, new_uav_state, with_cuts, with_edits)
from tracker.uav.edits import edits_in_processing_time

U_STATUS = {U_IDLE: "idle", U_TRACKING: "tracking", U_COASTING: "coasting", U_ENDED: "ended"}


def make_tracker(*, width: int, height: int, params: BlobParams | None = None, direction: int = 1,
                 uavs: dict[int, UavOptions] | None = None, capacity: int = 16):
    """The tracker a replay runs: :class:`UavTracker` when at least one UAV has the layer on (targets not in
    ``uavs`` count as on: the default), else a plain :class:`BlobTracker`. ``uavs=None``: every UAV on."""
    if uavs is not None and uavs and not any(o.enabled for o in uavs.values()):
        return BlobTracker(width=width, height=height, params=params, capacity=capacity, direction=direction)
    return UavTracker(width=width, height=height, params=params, capacity=capacity, direction=direction,
                      uavs=uavs or {})


def _end_after(end: int, tau_end: int) -> int:
    """A UAV's end once a seed ending at ``tau_end`` (``NO_END``: never) joins seeds ending at ``end``
    (``NO_TICK``: none yet)."""
    if tau_end >= NO_END or end == NO_END:
        return NO_END
    return max(int(end), int(tau_end))


def _add_row(u: UavState, target: int, opts: np.ndarray) -> UavState:
    """A copy of ``u`` with one more (idle) UAV row."""
    one = new_uav_state([target], opts.reshape(1, N_UOPT), blob_capacity=0, n_cells=0, n_cuts=u.cut_t.shape[1],
                        ring_len=u.ring_x.shape[1], n_edits=u.edit_t.shape[1])
    per_uav = set(UavState._fields) - {"ucount", "b_uav", "b_auto", "clock", "flags", "work", "q"}
    return UavState(*(np.concatenate([a, b]) if name in per_uav else a
                      for name, a, b in zip(UavState._fields, u, one)))


class UavTracker(BlobTracker):
    """A :class:`BlobTracker` whose seeds of one target form a UAV (:mod:`tracker.uav`).

    Args:
        uavs: options per target (a target not named gets :class:`UavOptions` defaults).
        Other arguments: as :class:`BlobTracker`.
    """

    def __init__(self, *, width: int, height: int, params: BlobParams | None = None, capacity: int = 16,
                 direction: int = 1, uavs: dict[int, UavOptions] | None = None) -> None:
        super().__init__(width=width, height=height, params=params, capacity=capacity, direction=direction)
        self.options = dict(uavs or {})
        self.uav = new_uav_state([], np.zeros((0, N_UOPT)), blob_capacity=self.capacity,
                                 n_cells=int(self.state.head.shape[0]))
        self._cuts: dict[int, list[int]] = {}

    # -- UAV rows ---------------------------------------------------------------------------------------
    def _opts(self, target: int) -> np.ndarray:
        return self.options.get(int(target), UavOptions()).to_array()

    def row_of(self, target: int) -> int | None:
        hit = np.flatnonzero(self.uav.target == int(target))
        return int(hit[0]) if hit.size else None

    def _ensure_row(self, target: int) -> int:
        j = self.row_of(target)
        if j is None:
            self.uav = _add_row(self.uav, int(target), self._opts(target))
            j = self.uav.target.shape[0] - 1
            self._apply_schedule_row(j)
            self.uav.t_end[j] = NO_TICK  # no seed placed yet
        return j

    def schedule(self, seeds, n_placed: int = 0) -> None:
        """Takes the run's seeds (``tracker.replay.RunSeed``, processing times ``tau``, ``tau_end``; the first
        ``n_placed`` of them, in placement order, already placed). In the forward direction each explicit end is
        a cut: automatic blobs of that target spawned before it end there. A UAV ends once every seed of it placed
        so far has ended (its end is kept up to date as seeds are placed). Also refreshes the options of existing
        rows and the ends of alive automatic blobs (needed after a checkpoint restore under edited seeds)."""
        cuts: dict[int, list[int]] = {}
        if self.direction == 1:
            for s in seeds:
                if s.tau_end < NO_END:
                    cuts.setdefault(int(s.target), []).append(int(s.tau_end))
        self._cuts = {k: sorted(v) for k, v in cuts.items()}
        self.uav = with_cuts(self.uav, max([len(c) for c in self._cuts.values()] + [1]))
        self.uav = with_edits(self.uav, max([len(o.auto_edits) for o in self.options.values()] + [1]))
        ends: dict[int, int] = {}
        for s in list(seeds)[:n_placed]:
            ends[int(s.target)] = _end_after(ends.get(int(s.target), NO_TICK), s.tau_end)
        self._placed_ends = ends
        for j in range(self.uav.target.shape[0]):
            self.uav.opts[j] = self._opts(int(self.uav.target[j]))
            self._apply_schedule_row(j)
            self.uav.t_end[j] = ends.get(int(self.uav.target[j]), NO_TICK)
        s, u = self.state, self.uav
        for i in np.flatnonzero(((s.status == VALID) | (s.status == CANDIDATE)) & (u.b_auto == 1)):
            s.t_end[i] = auto_end(u, int(u.b_uav[i]), int(s.t_start[i]))

    def _apply_schedule_row(self, j: int) -> None:
        tg = int(self.uav.target[j])
        c = self._cuts.get(tg, [])
        self.uav.cut_t[j] = NO_END
        self.uav.cut_t[j, :len(c)] = c
        self.uav.n_cut[j] = len(c)
        # the project's ends of automatic blobs (tracker.uav.edits), read by tracker.uav.spawn.auto_end
        e = edits_in_processing_time(self.options.get(tg, UavOptions()).auto_edits, self.direction)
        self.uav = with_edits(self.uav, len(e))
        self.uav.edit_t[j] = NO_END
        self.uav.edit_end[j] = NO_END
        for k, (ts, te) in enumerate(e):
            self.uav.edit_t[j, k], self.uav.edit_end[j, k] = ts, te
        self.uav.n_edit[j] = len(e)

    # -- blobs ------------------------------------------------------------------------------------------
    # seeds take the lowest slot not in use (a LOST slot before a later FREE one), as the kernel's spawns do
    _pick_slot = staticmethod(lowest_inactive)

    def _grow(self, capacity: int) -> None:
        super()._grow(capacity)
        self.uav = grow_blob_slots(self.uav, capacity)

    def seed(self, *, blob_id: int, target: int, t_us: int, x: float, y: float, end_us: int | None = None,
             l1: float | None = None, l2: float | None = None, theta: float = 0.0, status: int = VALID,
             vx: float | None = None, vy: float | None = None) -> int:
        """As :meth:`BlobTracker.seed`; the blob joins UAV ``target``. A seed within ``extent + fragment_px`` of
        the centre of a tracking UAV adds a part of it and starts with the UAV's velocity; any other seed restarts
        the UAV's motion state from itself (at rest). ``(vx, vy)`` (px/s), when given, is the initial velocity
        either way."""
        p = self.params
        d = self.direction
        tau = d * int(t_us)
        l1 = float(l1 if l1 is not None else p.lambda_init)
        l2 = float(l2 if l2 is not None else p.lambda_init)
        i = self._initiate(blob_id=blob_id, target=target, t_us=t_us, x=x, y=y, end_us=end_us, l1=l1, l2=l2,
                           theta=theta, status=status)
        j = self._ensure_row(int(target))
        u = self.uav
        u.t_end[j] = _end_after(int(u.t_end[j]), NO_END if end_us is None else d * int(end_us))
        u.b_uav[i] = -1
        u.b_auto[i] = 0
        if vx is not None or vy is not None:
            v = (d * float(vx or 0.0), d * float(vy or 0.0))
        else:
            v = None
        if u.opts[j, J_ENABLED] == 0.0:
            if v is not None:
                self.state.x[i, 2], self.state.x[i, 3] = v
            return i
        u.b_uav[i] = j
        o = self.options.get(int(target), UavOptions())
        # a seed next to what the UAV tracks adds a part of it: it moves with the UAV; a seed elsewhere says
        # where the drone really is: the UAV starts again from it
        joins = False
        if u.status[j] in (U_TRACKING, U_COASTING):
            dt = (tau - int(u.t_pos[j])) * 1e-6
            px, py = u.pos[j, 0] + dt * u.vel[j, 0], u.pos[j, 1] + dt * u.vel[j, 1]
            joins = u.status[j] == U_TRACKING and math.hypot(x - px, y - py) <= u.extent[j] + o.fragment_px
        if v is None and joins:
            v = (float(u.vel[j, 0]), float(u.vel[j, 1]))
        if v is not None:
            self.state.x[i, 2], self.state.x[i, 3] = v
        if not joins and status == VALID:
            u.status[j] = U_TRACKING
            u.reason[j] = UEND_NONE
            u.pos[j] = (float(x), float(y))
            u.vel[j] = v if v is not None else (0.0, 0.0)
            u.vel_s[j] = u.vel[j]
            u.t_pos[j] = tau
            u.t_lost[j] = NO_TICK
            u.extent[j] = math.sqrt(p.support_gate) * max(l1, l2)
            u.ring_n[j] = 0
            u.ring_head[j] = 0
            set_gate(u, j, self.state.grid, float(x), float(y), 0.0, tau)
        return i

    # -- propagation ------------------------------------------------------------------------------------
    # :meth:`BlobTracker.step` drives these: the UAV chunk kernel, and room for more blobs when it spawned them all
    def _process(self, x, y, t, p, d, start, assign, label, target) -> int:
        work, slots, dist = self._work
        return process_chunk_uav(self.state, self.prm, self.uav, x, y, t, p, d, start, assign, label, target,
                                 self._smp, work, slots, dist)

    def _make_room(self) -> None:
        if self.uav.flags[0]:  # out of blob slots for automatic blobs
            self.uav.flags[0] = 0
            self._grow(2 * self.capacity)
        else:
            super()._make_room()

    # -- outputs ----------------------------------------------------------------------------------------
    def blobs(self, *, include_lost: bool = False) -> dict[str, np.ndarray]:
        """As :meth:`BlobTracker.blobs`, plus ``auto`` (bool: spawned by the UAV layer)."""
        out = super().blobs(include_lost=include_lost)
        out["auto"] = self.uav.b_auto[out["slot"]].astype(bool)
        return out

    def uavs(self) -> dict[str, np.ndarray]:
        """One row per UAV: ``target, status`` (idle / tracking / coasting / ended), ``reason``, ``x, y`` px,
        ``vx, vy`` px/s (real time), ``n_alive``, ``n_spawned``."""
        u, d = self.uav, self.direction
        return {"target": u.target.copy(), "status": np.array([U_STATUS[int(s)] for s in u.status], dtype=object),
                "reason": np.array([UEND_REASONS[int(r)] for r in u.reason], dtype=object),
                "x": u.pos[:, 0].copy(), "y": u.pos[:, 1].copy(), "vx": d * u.vel[:, 0], "vy": d * u.vel[:, 1],
                "n_alive": u.n_alive.copy(), "n_spawned": u.n_spawned.copy()}

    # -- checkpoints ------------------------------------------------------------------------------------
    def checkpoint(self) -> Checkpoint:
        return make_checkpoint(self.state, direction=self.direction, prm=self.prm, width=self.width,
                               height=self.height, n_samples=int(self._smp.n[0]), t_us=self._t_last, uav=self.uav)

    def restore(self, cp: Checkpoint) -> None:
        if cp.uav is None:
            raise EsuavError("checkpoint was taken by a tracker without the UAV layer")
        super().restore(cp)
        self.uav = UavState(*(a.copy() for a in cp.uav))
        self.uav = grow_blob_slots(self.uav, self.capacity)

    @classmethod
    def from_checkpoint(cls, cp: Checkpoint, params: BlobParams, uavs: dict[int, UavOptions] | None = None):
        trk = cls(width=cp.width, height=cp.height, params=params, capacity=cp.state.x.shape[0],
                  direction=cp.direction, uavs=uavs)
        trk.restore(cp)
        trk._smp.n[0] = 0
        return trk


__all__ = ["UavTracker", "make_tracker", "LOST_REASONS"]
