"""The UAV's search gates and the per-event offer of unassociated events to them.

A coasting UAV has a gate, a disc of radius ``r`` (px) around its predicted centre moving with its velocity:
``c(t) = c_k + v (t - t_k)`` between ticks ``t_k``. An unassociated event ``e`` at internal time ``t`` with
``|e - c(t)| < r`` is pushed into the UAV's ring of recent candidate events (:mod:`tracker.uav.state`); the
cluster search of the next tick reads that ring. The early test per event is one look-up in ``ucount``: the
number of gates whose bounding rectangle (grown by the distance the centre moves in one tick) covers the
event's cell of the blob grid, so an event far from every coasting UAV costs a few integer operations.

A tracking UAV looks for fragments next to its blobs: an unassociated event within
``sqrt(support_gate) max(l_i) + fragment_px`` of the stored centre of one of its blobs ``i`` (among the blobs the
event's own association gathered: those within the coarse gate) goes into its ring
(``tracker.uav.propagate.offer_gathered_a``). So the cost of fragment coverage follows the unassociated events next to blobs, not the UAV's extent.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.uav.state import UAV_TICK_US, U_COASTING


@njit(cache=True, nogil=True, inline="always")
def event_cell_a(grid, xi, yi):
    """Cell of pixel (xi, yi) (ints >= 0) in the blob grid."""
    csz = grid[0]
    ncol = grid[1]
    nrow = grid[2]
    cx = xi // csz
    cy = yi // csz
    if cx >= ncol:
        cx = ncol - 1
    if cy >= nrow:
        cy = nrow - 1
    return cy * ncol + cx


@njit(cache=True, nogil=True)
def set_gate(u, j, grid, cx, cy, r, t):
    """Sets UAV ``j``'s gate to radius ``r`` px around ``(cx, cy)`` at internal time ``t`` (``r <= 0``: none) and
    updates the cell counts."""
    ncol = grid[1]
    nrow = grid[2]
    csz = grid[0]
    rc = u.rect[j]
    if rc[0] >= 0:
        for yy in range(rc[1], rc[3] + 1):
            for xx in range(rc[0], rc[2] + 1):
                u.ucount[yy * ncol + xx] -= 1
        rc[0] = -1
        rc[1] = -1
        rc[2] = -1
        rc[3] = -1
    u.gate[j, 0] = cx
    u.gate[j, 1] = cy
    u.gate[j, 2] = r
    u.gate[j, 3] = t
    if r <= 0.0:
        return
    ext = r + math.hypot(u.vel[j, 0], u.vel[j, 1]) * UAV_TICK_US * 1e-6 + 1.0
    x0 = int(math.floor((cx - ext) / csz))
    x1 = int(math.floor((cx + ext) / csz))
    y0 = int(math.floor((cy - ext) / csz))
    y1 = int(math.floor((cy + ext) / csz))
    x0 = min(max(x0, 0), ncol - 1)
    x1 = min(max(x1, 0), ncol - 1)
    y0 = min(max(y0, 0), nrow - 1)
    y1 = min(max(y1, 0), nrow - 1)
    for yy in range(y0, y1 + 1):
        for xx in range(x0, x1 + 1):
            u.ucount[yy * ncol + xx] += 1
    rc[0] = x0
    rc[1] = y0
    rc[2] = x1
    rc[3] = y1


@njit(cache=True, nogil=True, inline="always")
def push_a(ring_x, ring_y, ring_t, ring_head, ring_n, j, ex, ey, t):
    L = ring_t.shape[1]
    h = ring_head[j]
    ring_x[j, h] = ex
    ring_y[j, h] = ey
    ring_t[j, h] = t
    ring_head[j] = (h + 1) % L
    if ring_n[j] < L:
        ring_n[j] += 1


@njit(cache=True, nogil=True, inline="always")
def offer_a(status, gate, vel, ring_x, ring_y, ring_t, ring_head, ring_n, ex, ey, t):
    """Pushes an unassociated event ``(ex, ey)`` px at internal time ``t`` into the ring of every coasting UAV
    whose gate holds it."""
    for j in range(status.shape[0]):
        if status[j] != U_COASTING:
            continue
        r = gate[j, 2]
        if r <= 0.0:
            continue
        dt = (t - gate[j, 3]) * 1e-6
        dx = ex - (gate[j, 0] + vel[j, 0] * dt)
        dy = ey - (gate[j, 1] + vel[j, 1] * dt)
        if dx * dx + dy * dy < r * r:
            push_a(ring_x, ring_y, ring_t, ring_head, ring_n, j, ex, ey, t)
