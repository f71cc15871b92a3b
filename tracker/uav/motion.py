"""UAV motion state: the aggregate of its blobs, and coasting when it has none.

As motion-consistency clustering aggregates the blobs of a UAV into one measurement (seed paper §MCC,
``z_m = sum_i eta_i z_i / sum_i eta_i``, ``tracker/detector/mcc.py``), the UAV's centre and velocity at a tick
``tau`` are the weighted means of its VALID blobs' states predicted to ``tau``::

    p_i(tau) = p_i + v_i (tau - t_pred_i),   eta_i = r_i exp(-(tau - t_update_i) / rate_tau)
    p = sum_i eta_i p_i / sum_i eta_i,       v = sum_i eta_i v_i / sum_i eta_i

with ``r_i`` the blob's event rate (ev/s) decayed since its last update (``rate_tau_us``), so that a blob which
stopped receiving events fades out of the aggregate. The extent is the largest distance from ``p`` to the edge
of a blob's support, ``|p_i - p| + sqrt(support_gate) max(l1_i, l2_i)`` (px). The aggregate is taken only while
at least one blob took an event within ``stale_us``; otherwise the UAV coasts: ``p <- p + v (tau - t_pos)``,
velocity kept.

While tracking, the velocity is also smoothed, ``v_s <- v_s + (UAV_TICK_US / SPEED_TAU_US) (v - v_s)`` per tick
(an exponential average over ``SPEED_TAU_US``): the speed that tells a moving drone from a hovering one
(fragment coverage, :mod:`tracker.uav.fragments`), without the jitter of the blobs' velocity estimates.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.params import I_RATE_TAU_US, I_SUPPORT_GATE
from tracker.state import VALID
from tracker.uav.options import J_STALE_US
from tracker.uav.state import UAV_TICK_US


@njit(cache=True, nogil=True)
def aggregate(s, prm, u, j, tau):
    """Updates UAV ``j``'s centre, velocity and extent from its VALID blobs at internal time ``tau`` when one of
    them took an event within ``stale_us``. Returns ``(n_valid, n_recent)``: its VALID blobs, and those of them
    that took an event within ``stale_us`` (0: nothing changed)."""
    X = s.x
    stale = u.opts[j, J_STALE_US]
    n_recent = 0
    tau_r = prm[I_RATE_TAU_US]
    w_sum = 0.0
    sx = 0.0
    sy = 0.0
    svx = 0.0
    svy = 0.0
    n = 0
    for i in range(s.status.shape[0]):
        if u.b_uav[i] != j or s.status[i] != VALID or s.t_start[i] > tau:
            continue
        dt = (tau - s.t_pred[i]) * 1e-6
        w = s.rate[i] * math.exp(-(tau - s.t_update[i]) / tau_r) + 1e-9
        sx += w * (X[i, 0] + dt * X[i, 2])
        sy += w * (X[i, 1] + dt * X[i, 3])
        svx += w * X[i, 2]
        svy += w * X[i, 3]
        w_sum += w
        n += 1
        if tau - s.t_update[i] <= stale:
            n_recent += 1
    if n_recent == 0:
        return n, 0
    px = sx / w_sum
    py = sy / w_sum
    u.pos[j, 0] = px
    u.pos[j, 1] = py
    u.vel[j, 0] = svx / w_sum
    u.vel[j, 1] = svy / w_sum
    u.t_pos[j] = tau
    sg = math.sqrt(prm[I_SUPPORT_GATE])
    ext = 0.0
    for i in range(s.status.shape[0]):
        if u.b_uav[i] != j or s.status[i] != VALID or s.t_start[i] > tau:
            continue
        dt = (tau - s.t_pred[i]) * 1e-6
        d = math.hypot(X[i, 0] + dt * X[i, 2] - px, X[i, 1] + dt * X[i, 3] - py) + sg * max(X[i, 4], X[i, 5])
        if d > ext:
            ext = d
    u.extent[j] = ext
    return n, n_recent


SPEED_TAU_US = 50_000


@njit(cache=True, nogil=True)
def smooth(u, j):
    """One tick of the smoothed velocity ``v_s`` of UAV ``j`` (module docstring)."""
    a = UAV_TICK_US / SPEED_TAU_US
    u.vel_s[j, 0] += a * (u.vel[j, 0] - u.vel_s[j, 0])
    u.vel_s[j, 1] += a * (u.vel[j, 1] - u.vel_s[j, 1])


@njit(cache=True, nogil=True)
def coast(u, j, tau):
    """Moves UAV ``j``'s centre on its velocity to internal time ``tau``."""
    dt = (tau - u.t_pos[j]) * 1e-6
    u.pos[j, 0] += dt * u.vel[j, 0]
    u.pos[j, 1] += dt * u.vel[j, 1]
    u.t_pos[j] = tau
