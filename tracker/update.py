"""EKF measurement update of one blob with one event (AEB tracker ``kalman.cpp``, AEMOT ``Kalman.cpp``).

With the state already predicted to the event time (:func:`tracker.predict.predict_blob`), an event
``e = (u, v)`` of signed polarity ``s`` gives::

    e~ = e - s delta - p,   w = R(theta)^T e~,   A = diag(1/l1, 1/l2),   A_bar = R A R^T
    y  = A_bar e~ = R A w                      observed 0, noise I_2     (normalised residual)
    h2 = sum_j |A w_j|^2  over the M older ring-buffer residuals w_j       observed 2M, noise 4M

Jacobian ``C`` (3x10, ``Omega = [[0,-1],[1,0]]``)::

    dy/dp = -A_bar,   dy/dl_k = -R e_k w_k / l_k^2,   dy/dtheta = R (Omega A - A Omega) w,   dy/ddelta = -s A_bar
    dh2/dl_k = -2 sum_j w_jk^2 / l_k^3,   every other entry 0

Background weighting (an extension, off with ``bg_density = 0``): the event is weighted by the probability that
the blob emitted it rather than the background, ``beta = r / (r + rho 2 pi l1 l2 exp(m/2))``, with ``r`` the blob's
event rate (decaying count, time constant ``rate_tau_us``) and ``rho`` the background density (ev/px/s, fixed or
estimated by the propagation kernel in ``s.bg[0]``). The rows of ``y`` get noise ``I_2 / beta``; the ring keeps each
entry's beta, and the shape term becomes ``h2 = sum_j beta_j |A w_j|^2`` observed ``2 B`` with noise ``4 B``,
``B = sum_j beta_j``. With ``beta = 1`` this is exactly the AEB update.

Update: ``S = C P C^T + diag(1/beta, 1/beta, 4B)``, ``K = P C^T S^-1``, ``x <- x + K (z - h)``, ``P <- P - K (P C^T)^T``
(kept exactly symmetric), then ``l1, l2 >= lambda_min`` (AEMOT's clamp). Deviation from the released AEB code
(documented in docs/tracker.md): the shape term sums over the older entries only and so targets 2M with M the
number of those entries (AEB sums N-1 terms but targets 2N, biasing l low by about sqrt((N-1)/N)). With no older
entries the third row is dropped. The current event's residual ``w`` is pushed into the ring afterwards.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.params import I_BG_DENSITY, I_LAMBDA_MIN, I_RATE_TAU_US, N_STATE


@njit(cache=True, nogil=True, inline="always")
def update_a(X, Pc, rate, t_update, ring_w, ring_b, ring_head, ring_n, n_events, bg, i, ex, ey, sg, t, prm, work):
    """:func:`update_blob` on the arrays of the state it uses (inlined into the chunk kernel)."""
    x = X[i]
    P = Pc[i]
    c = math.cos(x[6])
    sn = math.sin(x[6])
    l1 = x[4]
    l2 = x[5]
    il1 = 1.0 / l1
    il2 = 1.0 / l2
    rx = ex - sg * x[8] - x[0]
    ry = ey - sg * x[9] - x[1]
    w0 = c * rx + sn * ry
    w1 = -sn * rx + c * ry
    a0 = w0 * il1
    a1 = w1 * il2
    y0 = c * a0 - sn * a1
    y1 = sn * a0 + c * a1
    A11 = c * c * il1 + sn * sn * il2
    A12 = c * sn * (il1 - il2)
    A22 = sn * sn * il1 + c * c * il2
    d = il1 - il2
    m = a0 * a0 + a1 * a1

    # event rate of the blob (decaying count) and background weight
    tau = prm[I_RATE_TAU_US]
    rate[i] = rate[i] * math.exp(-(t - t_update[i]) / tau) + 1e6 / tau
    rho = prm[I_BG_DENSITY]
    if rho < 0.0:
        rho = bg[0]
    beta = 1.0
    if rho > 0.0:
        beta = rate[i] / (rate[i] + rho * 2.0 * math.pi * l1 * l2 * math.exp(0.5 * m))
        if beta < 1e-6:
            beta = 1e-6
    ibeta = 1.0 / beta

    Ct = work[0]  # C transposed, 10 x 3
    PC = work[1]  # P C^T, 10 x 3
    K = work[2]
    for j in range(N_STATE):
        Ct[j, 0] = 0.0
        Ct[j, 1] = 0.0
        Ct[j, 2] = 0.0
    Ct[0, 0] = -A11
    Ct[0, 1] = -A12
    Ct[1, 0] = -A12
    Ct[1, 1] = -A22
    Ct[4, 0] = -c * w0 * il1 * il1
    Ct[4, 1] = -sn * w0 * il1 * il1
    Ct[5, 0] = sn * w1 * il2 * il2
    Ct[5, 1] = -c * w1 * il2 * il2
    Ct[6, 0] = d * (c * w1 - sn * w0)
    Ct[6, 1] = d * (sn * w1 + c * w0)
    Ct[8, 0] = -sg * A11
    Ct[8, 1] = -sg * A12
    Ct[9, 0] = -sg * A12
    Ct[9, 1] = -sg * A22

    # shape pseudo-measurement over the older ring entries
    L = ring_w.shape[1]
    M = ring_n[i]
    h2 = 0.0
    g1 = 0.0
    g2 = 0.0
    B = 0.0
    for k in range(M):
        bk = ring_b[i, k]
        u0 = ring_w[i, k, 0]
        u1 = ring_w[i, k, 1]
        q0 = bk * u0 * u0 * il1 * il1
        q1 = bk * u1 * u1 * il2 * il2
        h2 += q0 + q1
        g1 += q0
        g2 += q1
        B += bk
    r2 = 0.0
    R33 = 1.0
    if M > 0:
        Ct[4, 2] = -2.0 * g1 * il1
        Ct[5, 2] = -2.0 * g2 * il2
        r2 = 2.0 * B - h2
        R33 = 4.0 * B

    # P C^T, skipping the zero rows of C^T (v, omega)
    for a in range(N_STATE):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in (0, 1, 4, 5, 6, 8, 9):
            pj = P[a, j]
            s0 += pj * Ct[j, 0]
            s1 += pj * Ct[j, 1]
            s2 += pj * Ct[j, 2]
        PC[a, 0] = s0
        PC[a, 1] = s1
        PC[a, 2] = s2
    S00 = ibeta
    S01 = 0.0
    S02 = 0.0
    S11 = ibeta
    S12 = 0.0
    S22 = R33
    for j in (0, 1, 4, 5, 6, 8, 9):
        S00 += Ct[j, 0] * PC[j, 0]
        S01 += Ct[j, 0] * PC[j, 1]
        S02 += Ct[j, 0] * PC[j, 2]
        S11 += Ct[j, 1] * PC[j, 1]
        S12 += Ct[j, 1] * PC[j, 2]
        S22 += Ct[j, 2] * PC[j, 2]
    # symmetric 3x3 inverse by cofactors
    c00 = S11 * S22 - S12 * S12
    c01 = S02 * S12 - S01 * S22
    c02 = S01 * S12 - S02 * S11
    c11 = S00 * S22 - S02 * S02
    c12 = S01 * S02 - S00 * S12
    c22 = S00 * S11 - S01 * S01
    det = S00 * c00 + S01 * c01 + S02 * c02
    idet = 1.0 / det
    i00 = c00 * idet
    i01 = c01 * idet
    i02 = c02 * idet
    i11 = c11 * idet
    i12 = c12 * idet
    i22 = c22 * idet
    r0 = -y0
    r1 = -y1
    for a in range(N_STATE):
        p0 = PC[a, 0]
        p1 = PC[a, 1]
        p2 = PC[a, 2]
        k0 = p0 * i00 + p1 * i01 + p2 * i02
        k1 = p0 * i01 + p1 * i11 + p2 * i12
        k2 = p0 * i02 + p1 * i12 + p2 * i22
        K[a, 0] = k0
        K[a, 1] = k1
        K[a, 2] = k2
        x[a] += k0 * r0 + k1 * r1 + k2 * r2
    for a in range(N_STATE):
        for b in range(a, N_STATE):
            v = P[a, b] - (K[a, 0] * PC[b, 0] + K[a, 1] * PC[b, 1] + K[a, 2] * PC[b, 2])
            P[a, b] = v
            P[b, a] = v
    lmin = prm[I_LAMBDA_MIN]
    if x[4] < lmin:
        x[4] = lmin
    if x[5] < lmin:
        x[5] = lmin

    h = ring_head[i]
    ring_w[i, h, 0] = w0
    ring_w[i, h, 1] = w1
    ring_b[i, h] = beta
    ring_head[i] = (h + 1) % L
    if M < L:
        ring_n[i] = M + 1
    n_events[i] += 1
    t_update[i] = t
    return beta


@njit(cache=True, nogil=True)
def update_blob(s, i, ex, ey, sg, t, prm, work):
    """Measurement update of slot ``i`` (already predicted to internal time ``t``, us) with event ``(ex, ey)`` px
    of signed polarity ``sg``; ``work`` is scratch ``float64[3, 10, 3]``. Returns the event's weight beta."""
    return update_a(s.x, s.P, s.rate, s.t_update, s.ring_w, s.ring_b, s.ring_head, s.ring_n, s.n_events, s.bg,
                    i, ex, ey, sg, t, prm, work)
