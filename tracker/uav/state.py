"""UAV state: one row per UAV of a run, preallocated arrays with a capacity; ``status`` is the alive mask.

A UAV is the set of blob trackers with one target. Per UAV the layer keeps its motion state (the aggregate of
its blobs, :mod:`tracker.uav.motion`), its search gate, and a ring of the recent *unassociated* events inside
that gate, from which :mod:`tracker.uav.reacquire` and :mod:`tracker.uav.fragments` spawn blobs. Per blob slot
it keeps the UAV the blob belongs to and whether the layer spawned it. Times are internal times
``t_int = direction * t_us`` like :mod:`tracker.state`; velocities are d/d(internal time), px/s.

Fields (``U`` UAVs, ``R`` ring length, ``K`` cuts, ``C`` blob slots, ``G`` grid cells of the blob grid):
    target     int32[U]        the UAV's target id (>= 1)
    status     int8[U]         U_IDLE (no seed placed yet) / U_TRACKING / U_COASTING / U_ENDED
    reason     int8[U]         why it ended (``UEND_*``)
    opts       float64[U, N_UOPT]  packed :class:`tracker.uav.options.UavOptions`
    pos, vel   float64[U, 2]   aggregate centre (px) at ``t_pos`` and velocity (px/s)
    vel_s      float64[U, 2]   the velocity smoothed over ``SPEED_TAU_US`` (:func:`tracker.uav.motion.smooth`), px/s
    t_pos      int64[U]        internal time of ``pos``
    t_lost     int64[U]        internal time it was last seen tracking (coasting since)
    lost_pos   float64[U, 2]   its centre then, px
    t_end      int64[U]        the UAV ends here (its trackers' ends), internal time; NO_END when none
    extent     float64[U]      largest distance of a blob's support edge from the centre, px
    n_alive    int32[U]        alive blobs at the last tick
    n_spawned  int64[U]        blobs spawned so far (the ordinal in automatic blob ids)
    ring_x, ring_y float32[U, R], ring_t int64[U, R]  recent unassociated events in the gate (px, internal us)
    ring_head, ring_n int32[U]
    gate       float64[U, 4]   ``(cx, cy, r, t)``: the gate is the disc of radius r around ``c + vel (t' - t)``
    cut_t      int64[U, K], n_cut int32[U]  explicit ends of the UAV's seeded trackers (sorted internal times):
                               an automatic blob spawned before a cut ends at it
    edit_t, edit_end int64[U, E], n_edit int32[U]  the project's ends of automatic blobs
                               (:mod:`tracker.uav.edits`): the blob spawned at internal time ``edit_t`` ends at
                               ``edit_end`` (``== edit_t``: deleted)
    rect       int32[U, 4]     grid cells ``(cx0, cy0, cx1, cy1)`` counted for the gate (-1: none)
    ucount     int32[G]        how many UAV gates overlap each grid cell (the per-event early test)
    b_uav      int32[C]        UAV row of each blob slot (-1: none)
    b_auto     int8[C]         1 when the layer spawned the blob
    clock      int64[2]        ``[next tick, ticks so far]`` (internal us; every ``UAV_TICK_US``)
    flags      int64[2]        ``[0]``: the kernel needs more blob slots (the wrapper grows them and calls again);
                               ``[1]``: UAVs coasting (0: no event needs the gate look-up)
    work       float64[R, 7]   scratch of the cluster search; q float64[11] its search parameters and isolation counts
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tracker.state import NO_END, NO_TICK
from tracker.uav.options import N_UOPT

U_IDLE = 0
U_TRACKING = 1
U_COASTING = 2
U_ENDED = 3

UEND_NONE = 0
UEND_END = 1       # its trackers' end
UEND_COAST = 2     # coasted longer than max_coast_us
UEND_LEFT = 3      # its predicted centre left the sensor
UEND_REASONS = {UEND_NONE: "", UEND_END: "ended", UEND_COAST: "max_coast", UEND_LEFT: "left_sensor"}

UAV_TICK_US = 2000
RING_LEN = 192

# automatic blob ids: AUTO_ID_BASE + backward bit + target << 20 + ordinal (never a project tracker id)
AUTO_ID_BASE = 1 << 40
AUTO_BACKWARD = 1 << 39
AUTO_TARGET_SHIFT = 20


def auto_id(target: int, ordinal: int, direction: int) -> int:
    """The id of the ``ordinal``-th blob the layer spawns for ``target`` in a run of ``direction``."""
    return AUTO_ID_BASE + (AUTO_BACKWARD if direction < 0 else 0) + (int(target) << AUTO_TARGET_SHIFT) + int(ordinal)


def is_auto_id(blob_id) -> np.ndarray | bool:
    """Whether a blob id (or an array of them) is an automatic blob's."""
    return np.asarray(blob_id) >= AUTO_ID_BASE if np.ndim(blob_id) else int(blob_id) >= AUTO_ID_BASE


def auto_target(blob_id: int) -> int:
    """The target of an automatic blob id."""
    return (int(blob_id) - AUTO_ID_BASE) % AUTO_BACKWARD >> AUTO_TARGET_SHIFT


class UavState(NamedTuple):
    target: np.ndarray
    status: np.ndarray
    reason: np.ndarray
    opts: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    t_pos: np.ndarray
    t_lost: np.ndarray
    lost_pos: np.ndarray
    t_end: np.ndarray
    extent: np.ndarray
    n_alive: np.ndarray
    n_spawned: np.ndarray
    ring_x: np.ndarray
    ring_y: np.ndarray
    ring_t: np.ndarray
    ring_head: np.ndarray
    ring_n: np.ndarray
    gate: np.ndarray
    cut_t: np.ndarray
    n_cut: np.ndarray
    rect: np.ndarray
    ucount: np.ndarray
    b_uav: np.ndarray
    b_auto: np.ndarray
    clock: np.ndarray
    flags: np.ndarray
    work: np.ndarray
    q: np.ndarray
    edit_t: np.ndarray
    edit_end: np.ndarray
    n_edit: np.ndarray
    vel_s: np.ndarray


def new_uav_state(targets, opts: np.ndarray, *, blob_capacity: int, n_cells: int, n_cuts: int = 4,
                  ring_len: int = RING_LEN, n_edits: int = 1) -> UavState:
    """A state for the UAVs ``targets`` (sorted ids) with packed options ``opts[U, N_UOPT]``, all idle."""
    u = len(targets)
    assert opts.shape == (u, N_UOPT)
    r = int(ring_len)
    return UavState(
        target=np.asarray(targets, np.int32).copy(), status=np.zeros(u, np.int8), reason=np.zeros(u, np.int8),
        opts=np.ascontiguousarray(opts, np.float64).copy(), pos=np.zeros((u, 2)), vel=np.zeros((u, 2)),
        t_pos=np.zeros(u, np.int64), t_lost=np.full(u, NO_TICK, np.int64), lost_pos=np.zeros((u, 2)), t_end=np.full(u, NO_END, np.int64),
        extent=np.zeros(u), n_alive=np.zeros(u, np.int32), n_spawned=np.zeros(u, np.int64),
        ring_x=np.zeros((u, r), np.float32), ring_y=np.zeros((u, r), np.float32),
        ring_t=np.full((u, r), NO_TICK, np.int64), ring_head=np.zeros(u, np.int32), ring_n=np.zeros(u, np.int32),
        gate=np.zeros((u, 4)), cut_t=np.full((u, max(1, int(n_cuts))), NO_END, np.int64),
        n_cut=np.zeros(u, np.int32), rect=np.full((u, 4), -1, np.int32), ucount=np.zeros(int(n_cells), np.int32),
        b_uav=np.full(int(blob_capacity), -1, np.int32), b_auto=np.zeros(int(blob_capacity), np.int8),
        clock=np.array([NO_TICK, 0], np.int64), flags=np.zeros(2, np.int64), work=np.zeros((r, 7)),
        q=np.zeros(11), edit_t=np.full((u, max(1, int(n_edits))), NO_END, np.int64),
        edit_end=np.full((u, max(1, int(n_edits))), NO_END, np.int64), n_edit=np.zeros(u, np.int32),
        vel_s=np.zeros((u, 2)),
    )


def copy_uav_state(u: UavState) -> UavState:
    return UavState(*(a.copy() for a in u))


def grow_blob_slots(u: UavState, capacity: int) -> UavState:
    """A copy of ``u`` whose per-blob arrays have ``capacity`` slots (new ones: no UAV)."""
    extra = int(capacity) - u.b_uav.shape[0]
    if extra <= 0:
        return u
    return u._replace(b_uav=np.concatenate([u.b_uav, np.full(extra, -1, np.int32)]),
                      b_auto=np.concatenate([u.b_auto, np.zeros(extra, np.int8)]))


def with_cuts(u: UavState, n_cuts: int) -> UavState:
    """A copy of ``u`` with room for ``n_cuts`` cuts per UAV."""
    k = u.cut_t.shape[1]
    if n_cuts <= k:
        return u
    pad = np.full((u.cut_t.shape[0], n_cuts - k), NO_END, np.int64)
    return u._replace(cut_t=np.concatenate([u.cut_t, pad], axis=1))


def with_edits(u: UavState, n_edits: int) -> UavState:
    """A copy of ``u`` with room for ``n_edits`` automatic-blob edits per UAV."""
    k = u.edit_t.shape[1]
    if n_edits <= k:
        return u
    pad = np.full((u.edit_t.shape[0], n_edits - k), NO_END, np.int64)
    return u._replace(edit_t=np.concatenate([u.edit_t, pad], axis=1),
                      edit_end=np.concatenate([u.edit_end, pad], axis=1))
