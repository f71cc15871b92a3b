"""Fragment coverage: unassociated events that move with a tracking UAV, next to its blobs, become sibling blobs.

A drone breaks into body and rotor blobs, or a blob covers only part of it. The unassociated events next to the
blobs of a tracking UAV ``j`` go into its ring (:mod:`tracker.uav.gate`). While ``j`` has VALID blobs, fewer than
``max_blobs`` of them and a smoothed speed ``|v_s|`` (:mod:`tracker.uav.motion`) of at least
``fragment_min_speed_px_s`` (next to a hovering drone its velocity does not tell its parts from static clutter),
every tick the search (:func:`tracker.uav.cluster.cluster_search`, rule MAX: the densest cluster, hypothesis = the
UAV's velocity) runs on the ring's events. As MCC's affinity groups blobs by position and velocity, the densest
coherent cluster becomes a sibling blob, with the cluster's velocity, when its centre is within ``fragment_px``
of the support edge of one of the UAV's blobs (``|c - p_i| - sqrt(support_gate) max(l_i) < fragment_px``), it
moves with the UAV (``|v_c - v| < fragment_vel_px_s + 2 s_v``, ``v_c`` the cluster's fitted velocity, ``s_v`` its
standard error), and it lies outside the gates of the UAV's blobs and clear of other UAVs
(:func:`tracker.uav.spawn.clear_to_spawn`). At most one sibling per UAV per tick.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.params import I_SUPPORT_GATE
from tracker.predict import centre_a
from tracker.state import VALID
from tracker.uav.cluster import RULE_MAX, cluster_search, consume
from tracker.uav.options import J_FRAGMENT_PX, J_FRAGMENT_VEL
from tracker.uav.spawn import clear_to_spawn, coherent, spawn


@njit(cache=True, nogil=True)
def near_own_blob(s, prm, u, j, tau, cx, cy):
    sg = math.sqrt(prm[I_SUPPORT_GATE])
    f = u.opts[j, J_FRAGMENT_PX]
    for i in range(s.status.shape[0]):
        if u.b_uav[i] != j or s.status[i] != VALID or s.t_start[i] > tau:
            continue
        px, py = centre_a(s.x, s.t_pred, i, tau)
        if math.hypot(cx - px, cy - py) - sg * max(s.x[i, 4], s.x[i, 5]) < f:
            return True
    return False


@njit(cache=True, nogil=True)
def fragment_step(s, prm, u, j, tau, direction):
    """One fragment-coverage attempt of tracking UAV ``j`` at internal time ``tau``; returns the new slot or -1."""
    n, n_pix, cx, cy, vx, vy, l, sv, m = cluster_search(u, j, tau, u.vel[j, 0], u.vel[j, 1], RULE_MAX, u.q)
    if n == 0 or not coherent(s, prm, u, j, n, n_pix) or not near_own_blob(s, prm, u, j, tau, cx, cy):
        return -1
    if math.hypot(vx - u.vel[j, 0], vy - u.vel[j, 1]) >= u.opts[j, J_FRAGMENT_VEL] + 2.0 * sv:
        return -1
    if not clear_to_spawn(s, prm, u, j, tau, cx, cy, l):
        return -1
    i = spawn(s, prm, u, j, tau, cx, cy, vx, vy, l, direction)
    if i >= 0:
        consume(u, j, m)
    return i
