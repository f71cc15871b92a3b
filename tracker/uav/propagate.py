"""The chunk kernel with the UAV layer: the blob kernel of :mod:`tracker.propagate` plus a UAV tick on a fixed
clock of event time.

Per event, the step of :func:`tracker.propagate.process_chunk` (millisecond trajectory ticks, then the one
per-event function both kernels inline, :func:`tracker.propagate.event_step_a`: gather, support label,
association, EKF), and in addition an event that no blob took (UNASSOCIATED: no blob near, or none gated) is
offered to the UAV gates (:mod:`tracker.uav.gate`).

UAV ticks run at the internal times ``tau = k UAV_TICK_US`` (whole multiples, us), right after the trajectory
tick of the same millisecond, i.e. before the first event with ``t >= tau``. Per tick and UAV (tracking or
coasting, in row order): the rules for its automatic blobs (:mod:`tracker.uav.stop`), the aggregate or the
coast (:mod:`tracker.uav.motion`), the UAV stop rules, then one search: re-acquisition when none of its blobs
took an event within ``stale_us`` (:mod:`tracker.uav.reacquire`), or fragment coverage when it has fewer than
``max_blobs`` blobs and its smoothed speed is at least ``fragment_min_speed_px_s`` (:mod:`tracker.uav.fragments`),
and its gate for the next interval. So the layer's decisions are a pure function
of the seeds placed and of the events before each tick: not of how the stream is cut into chunks or blocks, and
a run resumed from a checkpoint of both states continues bit for bit. A tick that may spawn needs a free blob
slot per active UAV; when there are fewer, the kernel stops before the tick with ``u.flags[0] = 1`` (the wrapper
grows the state and calls again).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tracker.associate import blob_near_a
from tracker.params import I_SUPPORT_GATE
from tracker.propagate import event_step_a, take_samples
from tracker.state import NO_TICK, TICK_US, UNASSOCIATED, VALID
from tracker.uav.options import J_FRAGMENT_PX
from tracker.uav.fragments import fragment_step
from tracker.uav.gate import event_cell_a, offer_a, push_a, set_gate
from tracker.uav.motion import aggregate, coast, smooth
from tracker.uav.options import J_FRAGMENT_MIN_SPEED, J_MAX_BLOBS
from tracker.uav.reacquire import coast_radius, reacquire_step
from tracker.uav.spawn import count_inactive
from tracker.uav.state import UAV_TICK_US, U_COASTING, U_TRACKING, UEND_NONE
from tracker.uav.stop import auto_blob_rules, end_auto_blobs, uav_alive

import math

FRAGMENT_EVERY = 1  # fragment coverage on every tick (2 ms), like re-acquisition


@njit(cache=True, nogil=True, inline="always")
def offer_gathered_a(X, bstatus, slots, n, b_uav, status, opts, sgate, ring_x, ring_y, ring_t, ring_head, ring_n,
                     ex, ey, t):
    """Pushes an unassociated event into the ring of each tracking UAV with a gathered blob ``i`` within
    ``sqrt(support_gate) max(l_i) + fragment_px`` of it (the gathered blobs: those whose stored centre lies within
    the coarse gate; each UAV at most once)."""
    last = -1
    for a in range(n):
        i = slots[a]
        j = b_uav[i]
        if j < 0 or j == last or bstatus[i] != VALID or status[j] != U_TRACKING:
            continue
        r = sgate * max(X[i, 4], X[i, 5]) + opts[j, J_FRAGMENT_PX]
        dx = ex - X[i, 0]
        dy = ey - X[i, 1]
        if dx * dx + dy * dy < r * r:
            h = (ring_head[j] - 1) % ring_t.shape[1]
            if not (ring_n[j] > 0 and ring_t[j, h] == t and ring_x[j, h] == ex and ring_y[j, h] == ey):
                push_a(ring_x, ring_y, ring_t, ring_head, ring_n, j, ex, ey, t)
            last = j


@njit(cache=True, nogil=True)
def n_active_uavs(u):
    n = 0
    for j in range(u.status.shape[0]):
        if u.status[j] == U_TRACKING or u.status[j] == U_COASTING:
            n += 1
    return n


@njit(cache=True, nogil=True)
def uav_tick(s, prm, u, tau, direction):
    """One UAV tick at internal time ``tau`` (module docstring)."""
    sg = math.sqrt(prm[I_SUPPORT_GATE])
    for j in range(u.status.shape[0]):
        st = u.status[j]
        if st != U_TRACKING and st != U_COASTING:
            continue
        auto_blob_rules(s, prm, u, j, tau)
        n, n_recent = aggregate(s, prm, u, j, tau)
        if n_recent > 0:
            u.status[j] = U_TRACKING
            u.reason[j] = UEND_NONE
            smooth(u, j)
        else:
            if st == U_TRACKING:
                u.status[j] = U_COASTING
                u.t_lost[j] = u.t_pos[j]
                u.lost_pos[j, 0] = u.pos[j, 0]
                u.lost_pos[j, 1] = u.pos[j, 1]
            coast(u, j, tau)
        u.n_alive[j] = n
        if not uav_alive(prm, u, j, tau):
            end_auto_blobs(s, u, j)
            set_gate(u, j, s.grid, 0.0, 0.0, 0.0, tau)
            continue
        if n_recent == 0:
            i = reacquire_step(s, prm, u, j, tau, direction)
            if i >= 0:
                u.n_alive[j] = n + 1
                u.extent[j] = sg * max(s.x[i, 4], s.x[i, 5])
        elif (n < u.opts[j, J_MAX_BLOBS] and (tau // UAV_TICK_US) % FRAGMENT_EVERY == 0
              and math.hypot(u.vel_s[j, 0], u.vel_s[j, 1]) >= u.opts[j, J_FRAGMENT_MIN_SPEED]):
            fragment_step(s, prm, u, j, tau, direction)
        # a coasting UAV searches a disc; a tracking one takes the events next to its blobs (tracker.uav.gate)
        r = coast_radius(u, j, tau) if u.status[j] == U_COASTING else 0.0
        set_gate(u, j, s.grid, u.pos[j, 0], u.pos[j, 1], r, tau)
    n_coast = 0
    for j in range(u.status.shape[0]):
        if u.status[j] == U_COASTING:
            n_coast += 1
    u.flags[1] = n_coast


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def process_chunk_uav(s, prm, u, xs, ys, ts, ps, direction, start, assign, label, target, smp, work, slots, dist):
    """:func:`tracker.propagate.process_chunk` with the UAV layer ``u`` (:class:`tracker.uav.state.UavState`).

    Returns the index of the first event not processed: ``N`` when done; less when the sample buffer must grow
    or, with ``u.flags[0] = 1``, the blob state needs more slots (grow, call again with that ``start``).
    Compiled without reference counting, as :func:`tracker.propagate.process_chunk` (it allocates nothing).
    """
    X = s.x
    Pc = s.P
    status = s.status
    reason = s.reason
    tgt_of = s.target
    t_start = s.t_start
    t_pred = s.t_pred
    t_update = s.t_update
    t_end = s.t_end
    n_events = s.n_events
    n_ambiguous = s.n_ambiguous
    ring_w = s.ring_w
    ring_b = s.ring_b
    rate = s.rate
    ring_head = s.ring_head
    ring_n = s.ring_n
    cell = s.cell
    nxt = s.nxt
    prv = s.prv
    head = s.head
    grid = s.grid
    clock = s.clock
    bg = s.bg
    blob_id = s.blob_id
    ucount = u.ucount
    ustatus = u.status
    ugate = u.gate
    uvel = u.vel
    urx = u.ring_x
    ury = u.ring_y
    urt = u.ring_t
    urh = u.ring_head
    urn = u.ring_n
    uclock = u.clock
    ub_uav = u.b_uav
    uflags = u.flags
    uopts = u.opts
    sgate = math.sqrt(prm[I_SUPPORT_GATE])
    cap = status.shape[0]
    rows = smp.blob_id.shape[0]
    for k in range(start, ts.shape[0]):
        t = direction * ts[k]
        if clock[0] == NO_TICK:
            clock[0] = -((-t) // TICK_US) * TICK_US
        if uclock[0] == NO_TICK:
            uclock[0] = -((-clock[0]) // UAV_TICK_US) * UAV_TICK_US
        while clock[0] <= t:
            if smp.n[0] + cap > rows:
                return k
            due = clock[0] >= uclock[0]
            if due and count_inactive(status) < n_active_uavs(u):
                u.flags[0] = 1
                return k
            take_samples(s, clock[0], prm, smp, direction)
            if due:
                uav_tick(s, prm, u, uclock[0], direction)
                uclock[0] += UAV_TICK_US
                uclock[1] += 1
            clock[0] += TICK_US
        xi = np.int64(xs[k])
        yi = np.int64(ys[k])
        if not blob_near_a(head, grid, xi, yi):
            bg[1] += 1.0
            assign[k] = UNASSOCIATED
            label[k] = 0
            target[k] = 0
            if uflags[1] > 0 and ucount[event_cell_a(grid, xi, yi)] > 0:
                offer_a(ustatus, ugate, uvel, urx, ury, urt, urh, urn, np.float64(xs[k]), np.float64(ys[k]), t)
            continue
        sg = 1.0 if ps[k] > 0 else -1.0
        res, tgt, n_g = event_step_a(X, Pc, status, reason, tgt_of, t_start, t_pred, t_update, t_end, n_events,
                                     n_ambiguous, ring_w, ring_b, rate, ring_head, ring_n, cell, nxt, prv, head, grid,
                                    bg, prm, np.float64(xs[k]), np.float64(ys[k]), sg, t, work, slots, dist)
        if res >= 0:
            assign[k] = blob_id[res]
        else:
            assign[k] = res
            if res == UNASSOCIATED:
                ex = np.float64(xs[k])
                ey = np.float64(ys[k])
                if n_g > 0:
                    offer_gathered_a(X, status, slots, n_g, ub_uav, ustatus, uopts, sgate, urx, ury, urt, urh, urn,
                                     ex, ey, t)
                if uflags[1] > 0 and ucount[event_cell_a(grid, xi, yi)] > 0:
                    offer_a(ustatus, ugate, uvel, urx, ury, urt, urh, urn, ex, ey, t)
        if tgt > 0:
            label[k] = 1
            target[k] = tgt
        else:
            label[k] = 0
            target[k] = 0
    return ts.shape[0]
