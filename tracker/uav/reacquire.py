"""Re-acquisition: a UAV whose last blob was lost coasts and searches a growing gate for its drone.

While coasting (:func:`tracker.uav.motion.coast`), from the tick ``t_lost`` at which it had no VALID blob left,
the gate around the predicted centre has the radius (px)::

    r(tau) = min(gate_max_px, max(extent, gate_px) + (gate_growth_px_s + gate_speed_factor |v|) (tau - t_lost))

(``tau - t_lost`` in s, ``|v|`` the UAV's speed, px/s): it grows with the time lost and, for a fast UAV, with
its speed, since the predicted position is worth less the faster the drone went. Every tick the search
(:func:`tracker.uav.cluster.cluster_search`, rule NEAREST: the coherent blob closest to the prediction,
hypothesis = the UAV's velocity) runs on the unassociated events that fell into the gate; a coherent cluster
that passes :func:`tracker.uav.spawn.coherent` and :func:`tracker.uav.spawn.clear_to_spawn` becomes a blob of the
same UAV, with the cluster's velocity, and the UAV is tracking again.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.uav.cluster import RULE_NEAREST, cluster_search, consume
from tracker.uav.options import J_GATE_GROWTH, J_GATE_MAX_PX, J_GATE_PX, J_GATE_SPEED
from tracker.uav.spawn import clear_to_spawn, coherent, spawn


@njit(cache=True, nogil=True)
def coast_radius(u, j, tau):
    """The re-acquisition gate radius of coasting UAV ``j`` at internal time ``tau``, px."""
    o = u.opts[j]
    lost_s = (tau - u.t_lost[j]) * 1e-6
    speed = math.hypot(u.vel[j, 0], u.vel[j, 1])
    r = max(u.extent[j], o[J_GATE_PX]) + (o[J_GATE_GROWTH] + o[J_GATE_SPEED] * speed) * lost_s
    return min(r, o[J_GATE_MAX_PX])


@njit(cache=True, nogil=True)
def reacquire_step(s, prm, u, j, tau, direction):
    """One re-acquisition attempt of coasting UAV ``j`` at internal time ``tau``; returns the new slot or -1."""
    n, n_pix, cx, cy, vx, vy, l, m = cluster_search(u, j, tau, u.vel[j, 0], u.vel[j, 1], RULE_NEAREST,
                                                    u.pos[j, 0], u.pos[j, 1])
    if n == 0 or not coherent(s, prm, u, j, n, n_pix) or not clear_to_spawn(s, prm, u, j, tau, cx, cy, l):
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
