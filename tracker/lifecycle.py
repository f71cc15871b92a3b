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

from tracker.associate import grid_remove, grid_remove_a
from tracker.params import I_AXIS_RATIO, I_BORDER, I_HEIGHT, I_INACTIVE_US, I_LAMBDA_MAX, I_WIDTH
from tracker.predict import centre_a
from tracker.state import (CANDIDATE, LOST, LOST_DEGENERATE, LOST_ENDED, LOST_INACTIVE, LOST_NONE,
                           LOST_OUT_OF_FRAME, VALID)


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
