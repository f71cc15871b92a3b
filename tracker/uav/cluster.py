"""Coherent-blob search among a UAV's recent unassociated events (the role the MCE trigger plays in ASUMOT).

The ring of a UAV (:mod:`tracker.uav.gate`) holds the unassociated events that fell into its gate. At a tick
``tau`` the events of the last ``window_us`` are taken into motion-compensated coordinates for a velocity
hypothesis ``v`` (px/s, ``dt_k = (t_k - tau) 1e-6`` s <= 0)::

    c_k = e_k - v dt_k

so that the events of an object that moves with ``v`` pile up at its position at ``tau``, while uniform noise
and objects moving otherwise stay spread (the motion consistency of the seed paper's MCE, measured on the
events themselves rather than on ORB orientations). Two passes:

Modes are looked for at the events of the newest ``HALF`` of the window (1.0 by default: all of them; a
smaller share is faster and measured worse on the tuning scenes), their neighbours among all of the window's
events.

1. hypothesis ``v0`` (the UAV's velocity), neighbourhood ``2 cluster_px``: the mode is the event with the most
   neighbours (``rule = MAX``), or, among those with at least ``min_events`` neighbours whose own fitted track
   continues the lost UAV, the one that continues it best (``rule = NEAREST``, :func:`track_score`); its
   members give a least-squares velocity correction
   ``dv = S_ct / (S_tt + n s0)`` (``S_ct = sum (dt_k - mean dt)(c_k - mean c)``, ``S_tt = sum (dt_k - mean dt)^2``,
   ``s0 = 1e-7 s^2`` a small ridge so that a burst with no time spread gives no velocity);
2. hypothesis ``v0 + dv``, neighbourhood ``cluster_px``, mode restricted to ``3 cluster_px`` around the first
   one, a second correction.

The result: the members (within ``cluster_px`` of the centre in the final frame), their count, the number of
distinct pixels among them (so that one hot pixel is not a blob), the centre at ``tau`` and the velocity
``v``, and the rms radius of the members. Whether that is enough for a blob is the caller's rule
(:func:`tracker.uav.spawn.coherent`).
"""

from __future__ import annotations

import math

from numba import njit

from tracker.state import NO_TICK
from tracker.uav.options import J_CLUSTER_PX, J_ISO_PX, J_MIN_EVENTS, J_WINDOW_US

RULE_MAX = 0
RULE_NEAREST = 1
RIDGE_S2 = 1e-7
HALF = 1.0  # modes are looked for at the events of the newest HALF of the window (1.0: all of it)


@njit(cache=True, nogil=True)
def _compensate(work, m, vx, vy):
    for a in range(m):
        work[a, 4] = work[a, 0] - vx * work[a, 2]
        work[a, 5] = work[a, 1] - vy * work[a, 2]


@njit(cache=True, nogil=True, inline="always")
def track_score(cx, cy, vx, vy, q):
    """How well a cluster (centre px at ``tau``, velocity px/s) continues a lost UAV (< 1: it does).

    ``q = [px, py, r_a, lx, ly, dt_lost, r_b]``: (A) it lies within ``r_a`` of the predicted centre ``(px, py)``,
    or (B) traced back on its own velocity to the time of loss (``dt_lost`` s before ``tau``, <= 0) it lies within
    ``r_b`` of where the UAV was last seen ``(lx, ly)``, i.e. the drone changed speed there (a dash). Returns
    ``min(|c - p| / r_a, |c + v dt_lost - l| / r_b)``."""
    da = math.hypot(cx - q[0], cy - q[1]) / q[2]
    db = math.hypot(cx + vx * q[5] - q[3], cy + vy * q[5] - q[4]) / q[6]
    return min(da, db)


@njit(cache=True, nogil=True)
def _mode(work, m, r, min_ev, rule, q, restrict, qx, qy, qr, half):
    r2 = r * r
    q2 = qr * qr
    best = -1
    best_score = -1e300
    for a in range(m):
        # modes only at the newest HALF of the window's events (module docstring)
        if work[a, 2] < half:
            continue
        xa = work[a, 4]
        ya = work[a, 5]
        if restrict and (xa - qx) ** 2 + (ya - qy) ** 2 > q2:
            continue
        cnt = 0
        st = 0.0
        sx = 0.0
        sy = 0.0
        stt = 0.0
        sxt = 0.0
        syt = 0.0
        for b in range(m):
            dx = work[b, 4] - xa
            dy = work[b, 5] - ya
            if dx * dx + dy * dy < r2:
                cnt += 1
                d = work[b, 2]
                st += d
                sx += work[b, 4]
                sy += work[b, 5]
                stt += d * d
                sxt += d * work[b, 4]
                syt += d * work[b, 5]
        if cnt < min_ev:
            continue
        if rule == RULE_NEAREST and not restrict:
            mt = st / cnt
            den = stt - cnt * mt * mt + cnt * RIDGE_S2
            gx = (sxt - sx * mt) / den
            gy = (syt - sy * mt) / den
            cx = sx / cnt - gx * mt
            cy = sy / cnt - gy * mt
            sc = track_score(cx, cy, q[7] + gx, q[8] + gy, q)
            if sc >= 1.0:
                continue
            score = -sc
        else:
            score = float(cnt)
        if score > best_score:
            best_score = score
            best = a
    return best


@njit(cache=True, nogil=True)
def _fit(work, m, cx0, cy0, r):
    """Members within r of (cx0, cy0) in the compensated frame: (n, velocity correction x/y, centre x/y)."""
    r2 = r * r
    n = 0
    sx = 0.0
    sy = 0.0
    st = 0.0
    for a in range(m):
        dx = work[a, 4] - cx0
        dy = work[a, 5] - cy0
        if dx * dx + dy * dy < r2:
            n += 1
            sx += work[a, 4]
            sy += work[a, 5]
            st += work[a, 2]
    if n == 0:
        return 0, 0.0, 0.0, cx0, cy0
    mx = sx / n
    my = sy / n
    mt = st / n
    stt = 0.0
    sxt = 0.0
    syt = 0.0
    for a in range(m):
        dx = work[a, 4] - cx0
        dy = work[a, 5] - cy0
        if dx * dx + dy * dy < r2:
            d = work[a, 2] - mt
            stt += d * d
            sxt += d * (work[a, 4] - mx)
            syt += d * (work[a, 5] - my)
    den = stt + n * RIDGE_S2
    gx = sxt / den
    gy = syt / den
    return n, gx, gy, mx - gx * mt, my - gy * mt


@njit(cache=True, nogil=True)
def cluster_search(u, j, tau, vx0, vy0, rule, q):
    """The coherent-blob search of UAV ``j`` at internal time ``tau`` (module docstring); with rule NEAREST the
    first pass keeps only modes whose own fitted track continues the lost UAV (:func:`track_score` < 1 with the
    search parameters ``q``, ``q[7:9]`` = the hypothesis velocity) and takes the best of them.

    Returns ``(n, n_pixels, cx, cy, vx, vy, radius, sigma_v, m)``: members, distinct pixels among them, centre
    at ``tau`` (px), velocity (px/s), rms radius (px), standard error of the velocity (px/s) and the number of
    window events scanned; ``n = 0`` when no mode qualifies. ``q[9]``, ``q[10]``: window events within
    ``isolation_px`` of the centre and in the ring out to twice that (final frame). Members are flagged in ``u.work[:m, 6]`` (ring
    index in column 3).
    """
    work = u.work
    opts = u.opts[j]
    win = opts[J_WINDOW_US]
    cpx = opts[J_CLUSTER_PX]
    min_ev = int(opts[J_MIN_EVENTS])
    m = 0
    for k in range(u.ring_n[j]):
        t = u.ring_t[j, k]
        if t == NO_TICK or t > tau or tau - t > win:
            continue
        work[m, 0] = u.ring_x[j, k]
        work[m, 1] = u.ring_y[j, k]
        work[m, 2] = (t - tau) * 1e-6
        work[m, 3] = k
        work[m, 6] = 0.0
        m += 1
    if m < min_ev:
        return 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m
    vx = vx0
    vy = vy0
    q[7] = vx0
    q[8] = vy0
    _compensate(work, m, vx, vy)
    half = -HALF * win * 1e-6
    a = _mode(work, m, 2.0 * cpx, min_ev, rule, q, False, 0.0, 0.0, 0.0, half)
    if a < 0:
        return 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m
    n, gx, gy, cx, cy = _fit(work, m, work[a, 4], work[a, 5], 2.0 * cpx)
    vx += gx
    vy += gy
    _compensate(work, m, vx, vy)
    a = _mode(work, m, cpx, min_ev, rule, q, True, cx, cy, 3.0 * cpx, half)
    if a < 0:
        return 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m
    n, gx, gy, cx, cy = _fit(work, m, work[a, 4], work[a, 5], cpx)
    vx += gx
    vy += gy
    _compensate(work, m, vx, vy)
    # members in the final frame, distinct pixels, rms radius
    r2 = cpx * cpx
    n = 0
    n_pix = 0
    ss = 0.0
    sx = 0.0
    sy = 0.0
    for a in range(m):
        dx = work[a, 4] - cx
        dy = work[a, 5] - cy
        if dx * dx + dy * dy < r2:
            sx += work[a, 4]
            sy += work[a, 5]
            work[a, 6] = 1.0
            n += 1
            new_px = True
            for b in range(a):
                if work[b, 6] == 1.0 and work[b, 0] == work[a, 0] and work[b, 1] == work[a, 1]:
                    new_px = False
                    break
            if new_px:
                n_pix += 1
    if n == 0:
        return 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, m
    cx = sx / n
    cy = sy / n
    mt = 0.0
    for a in range(m):
        if work[a, 6] == 1.0:
            ss += (work[a, 4] - cx) ** 2 + (work[a, 5] - cy) ** 2
            mt += work[a, 2]
    mt /= n
    stt = 0.0
    for a in range(m):
        if work[a, 6] == 1.0:
            stt += (work[a, 2] - mt) ** 2
    ri = opts[J_ISO_PX]
    n_in = 0
    n_ann = 0
    for a in range(m):
        d2 = (work[a, 4] - cx) ** 2 + (work[a, 5] - cy) ** 2
        if d2 < ri * ri:
            n_in += 1
        elif d2 < 4.0 * ri * ri:
            n_ann += 1
    q[9] = n_in
    q[10] = n_ann
    rad = math.sqrt(ss / (2.0 * n))
    return n, n_pix, cx, cy, vx, vy, rad, rad / math.sqrt(stt + n * RIDGE_S2), m


@njit(cache=True, nogil=True)
def consume(u, j, m):
    """Drops the members flagged by the last :func:`cluster_search` from UAV ``j``'s ring."""
    for a in range(m):
        if u.work[a, 6] == 1.0:
            u.ring_t[j, int(u.work[a, 3])] = NO_TICK
