"""Stop rules of the UAV layer, so that it never wanders.

At every tick ``tau`` (internal time), for a tracking or coasting UAV ``j``:

* it ends at its trackers' end: ``tau >= t_end``, once every seed of it placed so far has an end (the latest
  of those ends); its automatic blobs end with it (lost, ``ended``). In the forward direction every explicit
  end of one of its seeded trackers is also a cut: automatic blobs spawned before it carry it as their own
  ``t_end`` and stop exactly there;
* a coasting UAV ends after ``max_coast_us`` without a blob;
* a coasting UAV whose predicted centre leaves the sensor ``[0, W-1] x [0, H-1]`` *waits at its exit*: its centre
  is clamped onto the sensor's edge, its velocity set to zero and its reason set to ``left_sensor`` while it keeps
  coasting there; re-acquisition then searches and accepts within ``reentry_px`` of that point
  (:mod:`tracker.uav.reacquire`) for ``reentry_us`` after the loss, after which the UAV ends (``left_sensor``);
  with ``reentry_us = 0`` it ends as it leaves. A waiting UAV is exempt from ``max_coast_us``.

For its automatic blobs (the seeded ones keep the plain lifecycle of :mod:`tracker.lifecycle`):

* one with no update for ``auto_inactive_us`` ends (lost, ``inactive``);
* one whose larger scale exceeds ``auto_max_l_px`` ends (lost, ``degenerate``): it is spreading over clutter;
* one that comes within ``sqrt(gate) (max(l_i) + max(l_k)) + clearance_px`` of a blob k of another target ends
  (lost, ``removed``): it yields, so that it never takes that UAV's events;
* one farther than ``cohesion_px`` from every other blob of its UAV, while some other blob of the UAV took an
  event within ``stale_us``, ends (lost, ``removed``): it left the drone (e.g. onto a bird flying past).

An ended UAV does nothing until one of its seeds is placed again.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.lifecycle import mark_lost
from tracker.params import I_GATE, I_HEIGHT, I_WIDTH
from tracker.predict import centre_a
from tracker.state import CANDIDATE, LOST_DEGENERATE, LOST_ENDED, LOST_INACTIVE, LOST_REMOVED, VALID
from tracker.uav.options import (J_AUTO_INACTIVE_US, J_AUTO_MAX_L, J_CLEARANCE_PX, J_COHESION_PX, J_MAX_COAST_US,
                                 J_REENTRY_US, J_STALE_US)
from tracker.uav.state import U_COASTING, U_ENDED, UEND_COAST, UEND_END, UEND_LEFT


@njit(cache=True, nogil=True)
def uav_alive(prm, u, j, tau):
    """Applies the UAV stop rules at internal time ``tau``; returns False when UAV ``j`` ended now."""
    r = 0
    if tau >= u.t_end[j]:
        r = UEND_END
    elif u.status[j] == U_COASTING:
        if u.reason[j] == UEND_LEFT:  # waiting at its exit
            if tau - u.t_lost[j] > u.opts[j, J_REENTRY_US]:
                r = UEND_LEFT
        elif tau - u.t_lost[j] > u.opts[j, J_MAX_COAST_US]:
            r = UEND_COAST
        else:
            px = u.pos[j, 0]
            py = u.pos[j, 1]
            w1 = prm[I_WIDTH] - 1.0
            h1 = prm[I_HEIGHT] - 1.0
            if px < 0.0 or py < 0.0 or px > w1 or py > h1:
                if u.opts[j, J_REENTRY_US] > 0.0:
                    u.pos[j, 0] = min(max(px, 0.0), w1)
                    u.pos[j, 1] = min(max(py, 0.0), h1)
                    u.vel[j, 0] = 0.0
                    u.vel[j, 1] = 0.0
                    u.reason[j] = UEND_LEFT
                else:
                    r = UEND_LEFT
    if r == 0:
        return True
    u.status[j] = U_ENDED
    u.reason[j] = r
    return False


@njit(cache=True, nogil=True)
def end_auto_blobs(s, u, j):
    """Ends (lost, ``ended``) every active automatic blob of UAV ``j``."""
    for i in range(s.status.shape[0]):
        if u.b_uav[i] == j and u.b_auto[i] == 1 and (s.status[i] == VALID or s.status[i] == CANDIDATE):
            mark_lost(s, i, LOST_ENDED)


@njit(cache=True, nogil=True)
def auto_blob_rules(s, prm, u, j, tau):
    """Ends UAV ``j``'s automatic blobs that are inactive or too close to another UAV's blob."""
    sg = math.sqrt(prm[I_GATE])
    inactive = u.opts[j, J_AUTO_INACTIVE_US]
    clear = u.opts[j, J_CLEARANCE_PX]
    stale = u.opts[j, J_STALE_US]
    coh = u.opts[j, J_COHESION_PX]
    tgt = u.target[j]
    for i in range(s.status.shape[0]):
        if u.b_uav[i] != j or u.b_auto[i] == 0 or s.status[i] != VALID or s.t_start[i] > tau:
            continue
        if tau - s.t_update[i] > inactive:
            mark_lost(s, i, LOST_INACTIVE)
            continue
        if max(s.x[i, 4], s.x[i, 5]) > u.opts[j, J_AUTO_MAX_L]:
            mark_lost(s, i, LOST_DEGENERATE)
            continue
        px, py = centre_a(s.x, s.t_pred, i, tau)
        li = max(s.x[i, 4], s.x[i, 5])
        near = False
        recent = False
        for k in range(s.status.shape[0]):
            if k == i or u.b_uav[k] != j or s.status[k] != VALID or s.t_start[k] > tau:
                continue
            if tau - s.t_update[k] <= stale:
                recent = True
            qx, qy = centre_a(s.x, s.t_pred, k, tau)
            if math.hypot(px - qx, py - qy) <= coh:
                near = True
                break
        if recent and not near:
            mark_lost(s, i, LOST_REMOVED)
            continue
        for k in range(s.status.shape[0]):
            st = s.status[k]
            if (st != VALID and st != CANDIDATE) or s.target[k] == tgt or s.t_start[k] > tau:
                continue
            qx, qy = centre_a(s.x, s.t_pred, k, tau)
            if math.hypot(px - qx, py - qy) <= sg * (li + max(s.x[k, 4], s.x[k, 5])) + clear:
                mark_lost(s, i, LOST_REMOVED)
                break
