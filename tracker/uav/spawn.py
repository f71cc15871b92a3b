"""Spawning a blob of a UAV: the coherence test, the clearance from other UAVs' blobs, the blob itself.

A cluster found by :func:`tracker.uav.cluster.cluster_search` becomes a blob when

* it is coherent: ``n >= min_events``, ``n_pixels >= min_pixels`` and
  ``n >= density_factor * rho * pi cluster_px^2 * window`` (``rho`` the background density, ev/px/s, of the
  blob tracker's estimate ``bg[0]`` or its fixed ``bg_density``), so that neither a single pixel nor the
  background is taken for a blob; and it is isolated: ``n_in / 1 >= isolation_factor * n_ring / 3`` with
  ``n_in`` the window events within ``isolation_px`` of its centre and ``n_ring`` those from there to twice that
  distance (the ring has 3 times the area), so that a piece of a larger moving texture is not taken for one;
* its centre lies on the sensor and outside the gate of every active blob of the UAV
  (``e~^T Sigma^-1 e~ >= gate``: those events are that blob's to take);
* its support cannot reach another UAV's blob: for every active blob k of another target,
  ``|c - p_k| > sqrt(gate) (max(l_k) + l) + clearance_px``, so the spawned blob's gate and k's never overlap and
  it never takes (nor makes ambiguous) an event that k would take; nor a coasting UAV's drone: for every other
  UAV that is coasting, ``|c - p_m| > max(extent_m, gate_px_m) + sqrt(gate) l + clearance_px`` (``p_m`` its
  predicted centre), so that a UAV that has just lost its blob gets its drone back, not its neighbour.

The blob starts VALID at the tick with the cluster's centre, scale ``l`` (its rms radius clipped to
``[lambda_min, lambda_init]``), velocity = the cluster's (px/s, the UAV's velocity corrected by the fit), and
id :func:`tracker.uav.state.auto_id`; it ends at the first cut of the UAV after the tick (or with the UAV), or
earlier where the project ends it (``auto_edits``, :mod:`tracker.uav.edits`; an end at the tick deletes it: it
takes no event and leaves no sample).
Slots: the lowest slot not in use (FREE or LOST), which depends on nothing but the sequence of spawns and
seeds, not on the capacity.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.lifecycle import initiate_slot
from tracker.params import (I_BG_DENSITY, I_GATE, I_HEIGHT, I_LAMBDA_INIT, I_LAMBDA_MIN, I_RATE_INIT, I_WIDTH)
from tracker.predict import centre_a, residual_a
from tracker.state import CANDIDATE, NO_END, VALID
from tracker.uav.options import (J_CLEARANCE_PX, J_CLUSTER_PX, J_DENSITY_FACTOR, J_GATE_PX, J_ISO_FACTOR, J_MIN_EVENTS,
                                 J_MIN_PIXELS, J_WINDOW_US)
from tracker.uav.state import AUTO_BACKWARD, AUTO_ID_BASE, AUTO_TARGET_SHIFT, U_COASTING, U_TRACKING


@njit(cache=True, nogil=True)
def lowest_inactive(status):
    """The lowest slot that is neither CANDIDATE nor VALID; -1 when every slot is in use."""
    for k in range(status.shape[0]):
        if status[k] != VALID and status[k] != CANDIDATE:
            return k
    return -1


@njit(cache=True, nogil=True)
def count_inactive(status):
    n = 0
    for k in range(status.shape[0]):
        if status[k] != VALID and status[k] != CANDIDATE:
            n += 1
    return n


@njit(cache=True, nogil=True)
def coherent(s, prm, u, j, n, n_pix):
    """Whether a cluster of ``n`` events on ``n_pix`` pixels is a blob for UAV ``j`` (module docstring)."""
    o = u.opts[j]
    if n < o[J_MIN_EVENTS] or n_pix < o[J_MIN_PIXELS]:
        return False
    rho = prm[I_BG_DENSITY]
    if rho < 0.0:
        rho = s.bg[0]
    expect = rho * math.pi * o[J_CLUSTER_PX] ** 2 * o[J_WINDOW_US] * 1e-6
    if n < o[J_DENSITY_FACTOR] * expect:
        return False
    return u.q[9] >= o[J_ISO_FACTOR] * u.q[10] / 3.0


@njit(cache=True, nogil=True)
def clear_to_spawn(s, prm, u, j, tau, cx, cy, l):
    """Whether a blob of UAV ``j`` may start at ``(cx, cy)`` px with scale ``l`` px at internal time ``tau``."""
    if cx < 0.0 or cy < 0.0 or cx > prm[I_WIDTH] - 1.0 or cy > prm[I_HEIGHT] - 1.0:
        return False
    gate = prm[I_GATE]
    sg = math.sqrt(gate)
    clear = u.opts[j, J_CLEARANCE_PX]
    tgt = u.target[j]
    for i in range(s.status.shape[0]):
        st = s.status[i]
        if (st != VALID and st != CANDIDATE) or s.t_start[i] > tau or tau >= s.t_end[i]:
            continue
        if s.target[i] == tgt:
            _, _, m = residual_a(s.x, s.t_pred, i, cx, cy, 0.0, tau)
            if m < gate:
                return False
        else:
            px, py = centre_a(s.x, s.t_pred, i, tau)
            if math.hypot(cx - px, cy - py) <= sg * (max(s.x[i, 4], s.x[i, 5]) + l) + clear:
                return False
    for k in range(u.status.shape[0]):
        if k == j or u.status[k] != U_COASTING:
            continue
        dt = (tau - u.t_pos[k]) * 1e-6
        px = u.pos[k, 0] + dt * u.vel[k, 0]
        py = u.pos[k, 1] + dt * u.vel[k, 1]
        if math.hypot(cx - px, cy - py) <= max(u.extent[k], u.opts[k, J_GATE_PX]) + sg * l + clear:
            return False
    return True


@njit(cache=True, nogil=True)
def auto_end(u, j, tau):
    """End (internal time, exclusive) of a blob UAV ``j`` spawns at ``tau``: the UAV's next cut (NO_END: none),
    or the project's end for that blob (:mod:`tracker.uav.edits`) when earlier. (When the UAV itself ends,
    :func:`tracker.uav.stop.uav_alive` ends its automatic blobs at that tick.)"""
    e = NO_END
    for k in range(u.n_cut[j]):
        c = u.cut_t[j, k]
        if c > tau:
            e = c
            break
    for k in range(u.n_edit[j]):
        if u.edit_t[j, k] == tau and u.edit_end[j, k] < e:
            e = u.edit_end[j, k]
    return e


@njit(cache=True, nogil=True)
def spawn(s, prm, u, j, tau, cx, cy, vx, vy, l, direction):
    """Starts an automatic blob of UAV ``j`` (module docstring); returns its slot (-1: no slot free)."""
    i = lowest_inactive(s.status)
    if i < 0:
        return -1
    lmin = prm[I_LAMBDA_MIN]
    lmax = prm[I_LAMBDA_INIT]
    if l < lmin:
        l = lmin
    if l > lmax:
        l = lmax
    tgt = u.target[j]
    bid = AUTO_ID_BASE + (AUTO_BACKWARD if direction < 0 else 0) + (int(tgt) << AUTO_TARGET_SHIFT) + u.n_spawned[j]
    u.n_spawned[j] += 1
    initiate_slot(s, prm, i, bid, tgt, VALID, tau, auto_end(u, j, tau), cx, cy, l, l, 0.0, prm[I_RATE_INIT])
    s.x[i, 2] = vx
    s.x[i, 3] = vy
    u.b_uav[i] = j
    u.b_auto[i] = 1
    u.status[j] = U_TRACKING
    return i
