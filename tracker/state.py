"""Blob state: a tuple of preallocated arrays with a capacity, the status array acting as the alive mask.

Every kernel takes a :class:`BlobState` (a NamedTuple, so Numba sees a tuple of plain contiguous arrays). A slot
is in use when ``status != FREE``; it takes part in association while ``status`` is CANDIDATE or VALID and the
event time lies in ``[t_start, t_end)``. All times inside the state are *internal* times
``t_int = direction * t_us`` so that backward propagation is forward propagation of negated time.

Fields (``C`` = capacity, ``L`` = ring length, ``G`` = grid cells):
    x            float64[C, 10]  state ``[px, py, vx, vy, l1, l2, theta, omega, dx, dy]`` (px, px/s, rad, rad/s);
                 velocities and omega are d/d(internal time)
    P            float64[C, 10, 10] covariance
    status       int8[C]     FREE / CANDIDATE / VALID / LOST
    reason       int8[C]     why a blob was lost (``LOST_*``)
    blob_id      int64[C]    user id of the blob (tracker id of the project)
    target       int32[C]    UAV identity (>= 1 labels events; 0 = not annotated)
    t_start      int64[C]    internal time from which the blob exists (its seed time)
    t_pred       int64[C]    internal time the state was last predicted to
    t_update     int64[C]    internal time of the last measurement update
    t_end        int64[C]    internal end time (exclusive); ``NO_END`` when none
    n_events     int64[C]    measurement updates
    n_ambiguous  int64[C]    predict-only steps from ambiguous events
    ring_w       float64[C, L, 2]  ring buffer: residual of each recent event in the principal axes, px
    ring_b       float64[C, L]     ring buffer: background weight beta of each entry
    rate         float64[C]  event-rate estimate of the blob, ev/s (decaying count)
    ring_head    int32[C]    next ring slot; ``ring_n`` int32[C] entries used
    cell, nxt, prv int32[C]  spatial grid membership (cell index, doubly linked list; -1 = none)
    head         int32[G]    first slot in each grid cell (-1 = empty)
    grid         int64[3]    ``[cell_px, n_cols, n_rows]``
    clock        int64[2]    ``[next_tick, n_ticks]``: next internal millisecond at which trajectory samples are
                 taken, ticks so far
    bg           float64[2]  ``[density ev/px/s, unassociated events since the last tick]``
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tracker.params import N_STATE

FREE = 0
CANDIDATE = 1
VALID = 2
LOST = 3

LOST_NONE = 0
LOST_OUT_OF_FRAME = 1
LOST_INACTIVE = 2
LOST_DEGENERATE = 3
LOST_ENDED = 4
LOST_REMOVED = 5
LOST_REASONS = {LOST_NONE: "", LOST_OUT_OF_FRAME: "out_of_frame", LOST_INACTIVE: "inactive",
                LOST_DEGENERATE: "degenerate", LOST_ENDED: "ended", LOST_REMOVED: "removed"}

# per-event association codes (``assign`` is the tracker id otherwise)
UNASSOCIATED = -1
AMBIGUOUS = -2

# the time sentinels of the core, the replay (``tracker.replay``) and the annotator (``annotator.spec``):
NO_END = np.iinfo(np.int64).max  # after every event, us or processing time: no end / no time affected
NO_TICK = np.iinfo(np.int64).min  # before every event: no time yet
TICK_US = 1000


class BlobState(NamedTuple):
    x: np.ndarray
    P: np.ndarray
    status: np.ndarray
    reason: np.ndarray
    blob_id: np.ndarray
    target: np.ndarray
    t_start: np.ndarray
    t_pred: np.ndarray
    t_update: np.ndarray
    t_end: np.ndarray
    n_events: np.ndarray
    n_ambiguous: np.ndarray
    ring_w: np.ndarray
    ring_b: np.ndarray
    rate: np.ndarray
    ring_head: np.ndarray
    ring_n: np.ndarray
    cell: np.ndarray
    nxt: np.ndarray
    prv: np.ndarray
    head: np.ndarray
    grid: np.ndarray
    clock: np.ndarray
    bg: np.ndarray


def new_state(capacity: int, *, width: int, height: int, ring_len: int, cell_px: float) -> BlobState:
    """An empty state for ``capacity`` blobs on a ``width`` x ``height`` px sensor (grid cell ``cell_px`` px)."""
    c = int(capacity)
    cell = max(1, int(np.ceil(cell_px)))
    n_cols = (int(width) + cell - 1) // cell
    n_rows = (int(height) + cell - 1) // cell
    return BlobState(
        x=np.zeros((c, N_STATE), np.float64),
        P=np.zeros((c, N_STATE, N_STATE), np.float64),
        status=np.zeros(c, np.int8),
        reason=np.zeros(c, np.int8),
        blob_id=np.zeros(c, np.int64),
        target=np.zeros(c, np.int32),
        t_start=np.zeros(c, np.int64),
        t_pred=np.zeros(c, np.int64),
        t_update=np.zeros(c, np.int64),
        t_end=np.full(c, NO_END, np.int64),
        n_events=np.zeros(c, np.int64),
        n_ambiguous=np.zeros(c, np.int64),
        ring_w=np.zeros((c, int(ring_len), 2), np.float64),
        ring_b=np.zeros((c, int(ring_len)), np.float64),
        rate=np.zeros(c, np.float64),
        ring_head=np.zeros(c, np.int32),
        ring_n=np.zeros(c, np.int32),
        cell=np.full(c, -1, np.int32),
        nxt=np.full(c, -1, np.int32),
        prv=np.full(c, -1, np.int32),
        head=np.full(n_cols * n_rows, -1, np.int32),
        grid=np.array([cell, n_cols, n_rows], np.int64),
        clock=np.array([NO_TICK, 0], np.int64),
        bg=np.zeros(2, np.float64),
    )


def copy_state(s: BlobState) -> BlobState:
    """A deep copy (every array copied)."""
    return BlobState(*(a.copy() for a in s))


def copy_into(dst: BlobState, src: BlobState) -> None:
    """Copies ``src`` into ``dst`` in place (same shapes)."""
    for d, a in zip(dst, src):
        d[...] = a


def grow_state(s: BlobState, capacity: int) -> BlobState:
    """A copy of ``s`` with a larger capacity (new slots FREE); the grid is shared in layout."""
    old = s.x.shape[0]
    if capacity <= old:
        return s
    extra = capacity - old
    out = []
    for name, a in zip(BlobState._fields, s):
        if name in ("head", "grid", "clock", "bg"):
            out.append(a.copy())
            continue
        fill = {"t_end": NO_END, "cell": -1, "nxt": -1, "prv": -1}.get(name, 0)
        pad = np.full((extra,) + a.shape[1:], fill, a.dtype)
        out.append(np.concatenate([a, pad]))
    return BlobState(*out)
