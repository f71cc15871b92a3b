"""Re-acquisition: a UAV that lost its drone coasts and searches a growing gate for it.

The UAV has lost its drone at the last tick ``t_lost`` at which one of its blobs had taken an event within
``stale_us`` (its centre then: ``l``). While coasting (:func:`tracker.uav.motion.coast`, predicted centre ``p``)
two radii grow with the time lost ``dt = tau - t_lost`` (s)::

    r_a(tau) = min(gate_max_px, r0 + (gate_growth_px_s + gate_speed_factor |v|) dt)    acceptance around p
    r_s(tau) = min(gate_max_px, max(r_a, r0 + search_speed_px_s dt))                   search area around p
    r0 = max(extent, gate_px)

(``|v|`` the UAV's speed, px/s; a UAV waiting at its exit from the sensor, :mod:`tracker.uav.stop`, uses
``r_a = r_s = reentry_px`` around the exit point): the prediction is worth less the longer and the faster the drone
went. The search gate (``r_s``) collects the unassociated events; every tick the search
(:func:`tracker.uav.cluster.cluster_search`, rule NEAREST, hypothesis = the UAV's velocity) looks among them for a
coherent cluster whose own track (centre ``c``, fitted velocity ``v_c``) continues the UAV: ``|c - p| < r_a`` (the
drone kept roughly its motion) or ``|c + v_c (t_lost - tau) - l| < r0`` (traced back, it started from where the
UAV lost it: a dash). The best such cluster that passes :func:`tracker.uav.spawn.coherent` and
:func:`tracker.uav.spawn.clear_to_spawn` becomes a blob of the same UAV with the cluster's velocity, and the UAV is
tracking again.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.uav.cluster import RULE_NEAREST, cluster_search, consume, track_score
from tracker.uav.options import J_GATE_GROWTH, J_GATE_MAX_PX, J_GATE_PX, J_GATE_SPEED, J_REENTRY_PX, J_SEARCH_SPEED
from tracker.uav.state import UEND_LEFT
from tracker.uav.spawn import clear_to_spawn, coherent, spawn


@njit(cache=True, nogil=True)
def accept_radius(u, j, tau):
    """``r_a`` of coasting UAV ``j`` at internal time ``tau``, px (module docstring)."""
    o = u.opts[j]
    if u.reason[j] == UEND_LEFT:
        return o[J_REENTRY_PX]
    lost_s = (tau - u.t_lost[j]) * 1e-6
    speed = math.hypot(u.vel[j, 0], u.vel[j, 1])
    r = max(u.extent[j], o[J_GATE_PX]) + (o[J_GATE_GROWTH] + o[J_GATE_SPEED] * speed) * lost_s
    return min(r, o[J_GATE_MAX_PX])


@njit(cache=True, nogil=True)
def coast_radius(u, j, tau):
    """``r_s``, the search gate radius of coasting UAV ``j`` at internal time ``tau``, px (module docstring)."""
    o = u.opts[j]
    if u.reason[j] == UEND_LEFT:
        return o[J_REENTRY_PX]
    lost_s = (tau - u.t_lost[j]) * 1e-6
    r = max(u.extent[j], o[J_GATE_PX]) + o[J_SEARCH_SPEED] * lost_s
    return min(max(r, accept_radius(u, j, tau)), o[J_GATE_MAX_PX])


@njit(cache=True, nogil=True)
def reacquire_step(s, prm, u, j, tau, direction):
    """One re-acquisition attempt of coasting UAV ``j`` at internal time ``tau``; returns the new slot or -1."""
    q = u.q
    q[0] = u.pos[j, 0]
    q[1] = u.pos[j, 1]
    q[2] = accept_radius(u, j, tau)
    q[3] = u.lost_pos[j, 0]
    q[4] = u.lost_pos[j, 1]
    q[5] = (u.t_lost[j] - tau) * 1e-6
    q[6] = max(u.extent[j], u.opts[j, J_GATE_PX])
    n, n_pix, cx, cy, vx, vy, l, sv, m = cluster_search(u, j, tau, u.vel[j, 0], u.vel[j, 1], RULE_NEAREST, q)
    if n == 0 or track_score(cx, cy, vx, vy, q) >= 1.0 or not coherent(s, prm, u, j, n, n_pix):
        return -1
    if not clear_to_spawn(s, prm, u, j, tau, cx, cy, l):
        return -1
    i = spawn(s, prm, u, j, tau, cx, cy, vx, vy, l, direction)
    if i >= 0:
        consume(u, j, m)
        u.pos[j, 0] = cx
        u.pos[j, 1] = cy
        u.vel[j, 0] = vx
        u.vel[j, 1] = vy
        u.t_pos[j] = tau
    return i
