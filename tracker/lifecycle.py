"""Lifecycle of seeded (annotated) blobs: when a blob stops being tracked.

A CANDIDATE or VALID blob becomes LOST, at internal time ``t`` (us), when

* its explicit end is reached: ``t >= t_end`` (exact: association and projection also test ``t < t_end``);
* it is inactive: ``t - t_update > inactive_us`` (association skips it from that moment on as well);
* its centre predicted to ``t`` leaves ``[b, W-1-b] x [b, H-1-b]`` (``b = border_px``);
* its shape is degenerate: ``max(l1, l2) > lambda_max`` or ``max/min > max_axis_ratio`` (AEMOT's 10).

The checks run after every update of the blob and at every millisecond tick of the propagation kernel, so the
trajectory table never holds a sample of a lost blob. Candidate promotion/deletion rules of the detector (the
AEMOT classifier buffer) belong to the detector, which calls :func:`mark_lost` itself.
"""

from __future__ import annotations

from numba import njit

from tracker.associate import cell_index, grid_insert, grid_remove, grid_remove_a
from tracker.params import (I_AXIS_RATIO, I_BORDER, I_HEIGHT, I_INACTIVE_US, I_LAMBDA_MAX, I_WIDTH, N_STATE, S_L1,
                            S_L2, S_PX, S_PY, S_TH)
from tracker.predict import centre_a
from tracker.state import (CANDIDATE, FREE, LOST, LOST_DEGENERATE, LOST_ENDED, LOST_INACTIVE, LOST_NONE,
                           LOST_OUT_OF_FRAME, VALID)


@njit(cache=True, nogil=True)
def free_slot(status):
    """The slot a new blob takes: the first FREE one, else the first LOST one; -1 when there is none."""
    for k in range(status.shape[0]):
        if status[k] == FREE:
            return k
    for k in range(status.shape[0]):
        if status[k] == LOST:
            return k
    return -1


@njit(cache=True, nogil=True)
def initiate_slot(s, prm, i, blob_id, target, status, t_start, t_end, x, y, l1, l2, theta, rate):
    """Starts blob ``blob_id`` in slot ``i``: centre (x, y) px, scales l1, l2 px, angle theta rad, zero velocity
    and offsets, covariance ``diag(prm[:N_STATE])``, ``status`` (VALID or CANDIDATE) from internal time
    ``t_start`` to ``t_end`` (us, ``NO_END`` for none), event rate ``rate`` ev/s, empty ring, placed in the grid."""
    for a in range(s.x.shape[1]):
        s.x[i, a] = 0.0
    s.x[i, S_PX] = x
    s.x[i, S_PY] = y
    s.x[i, S_L1] = l1
    s.x[i, S_L2] = l2
    s.x[i, S_TH] = theta
    for a in range(N_STATE):
        for b in range(N_STATE):
            s.P[i, a, b] = prm[a] if a == b else 0.0
    s.status[i] = status
    s.reason[i] = 0
    s.blob_id[i] = blob_id
    s.target[i] = target
    s.t_start[i] = t_start
    s.t_pred[i] = t_start
    s.t_update[i] = t_start
    s.t_end[i] = t_end
    s.n_events[i] = 0
    s.n_ambiguous[i] = 0
    s.ring_w[i] = 0.0
    s.ring_b[i] = 0.0
    s.rate[i] = rate
    s.ring_head[i] = 0
    s.ring_n[i] = 0
    grid_remove(s, i)
    grid_insert(s, i, cell_index(s, x, y))


@njit(cache=True, nogil=True, inline="always")
def lost_reason_a(X, t_pred, t_end, t_update, i, t, prm):
    """:func:`lost_reason` on the arrays of the state it uses."""
    if t >= t_end[i]:
        return LOST_ENDED
    if t - t_update[i] > prm[I_INACTIVE_US]:
        return LOST_INACTIVE
    px, py = centre_a(X, t_pred, i, t)
    b = prm[I_BORDER]
    if px < b or py < b or px > prm[I_WIDTH] - 1.0 - b or py > prm[I_HEIGHT] - 1.0 - b:
        return LOST_OUT_OF_FRAME
    l1 = X[i, 4]
    l2 = X[i, 5]
    lo = min(l1, l2)
    hi = max(l1, l2)
    if hi > prm[I_LAMBDA_MAX] or hi > prm[I_AXIS_RATIO] * lo:
        return LOST_DEGENERATE
    return LOST_NONE


@njit(cache=True, nogil=True, inline="always")
def check_blob_a(X, t_pred, t_start, t_end, t_update, status, reason, cell, nxt, prv, head, i, t, prm):
    """:func:`check_blob` on the arrays of the state it uses."""
    st = status[i]
    if st != VALID and st != CANDIDATE:
        return False
    if t < t_start[i]:
        return True
    r = lost_reason_a(X, t_pred, t_end, t_update, i, t, prm)
    if r != LOST_NONE:
        status[i] = LOST
        reason[i] = r
        grid_remove_a(cell, nxt, prv, head, i)
        return False
    return True


@njit(cache=True, nogil=True)
def lost_reason(s, i, t, prm):
    """Why slot ``i`` should be lost at internal time ``t`` (``LOST_NONE`` when it lives on)."""
    return lost_reason_a(s.x, s.t_pred, s.t_end, s.t_update, i, t, prm)


@njit(cache=True, nogil=True)
def mark_lost(s, i, reason):
    """Marks slot ``i`` LOST with ``reason`` and takes it out of the grid."""
    s.status[i] = LOST
    s.reason[i] = reason
    grid_remove(s, i)


@njit(cache=True, nogil=True)
def check_blob(s, i, t, prm):
    """Applies :func:`lost_reason` to an active slot whose life has begun; returns True when it is still active."""
    return check_blob_a(s.x, s.t_pred, s.t_start, s.t_end, s.t_update, s.status, s.reason, s.cell, s.nxt, s.prv,
                        s.head, i, t, prm)
