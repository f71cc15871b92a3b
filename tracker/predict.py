"""EKF prediction of one blob to an event's own timestamp (AEB tracker ``kalman.cpp``, AEMOT ``Kalman.cpp``).

Motion model, with ``dt = (t - t_pred) * 1e-6`` s the event's own time step::

    p <- p + dt v,   theta <- theta + dt omega,   everything else a random walk
    F = I_10 with F[0,2] = F[1,3] = F[6,7] = dt
    P <- F P F^T + Q dt

``Q`` is diagonal (``BlobParams.q_*``) except for the velocity block after ``q_vel_switch_events`` updates:
``Q_v = q_vel (r u u^T + (1 - r)(I - u u^T))``, ``u = v / |v|`` (AEMOT divides by ``|v|`` instead of using the
unit vector; we use the unit projector, see docs/tracker.md). Before the switch ``Q_v = q_vel_init I``.

The measurement geometry of an event ``e = (u, v)`` with signed polarity ``s`` under the state predicted to its
time: ``e~ = e - s delta - p``, ``w = R(theta)^T e~`` (residual in the principal axes), and the true squared
Mahalanobis distance ``m = e~^T Sigma^-1 e~ = (w_0 / l1)^2 + (w_1 / l2)^2`` with
``Sigma = R diag(l1^2, l2^2) R^T``.
"""

from __future__ import annotations

import math

from numba import njit

from tracker.params import I_Q, I_Q_VEL, I_Q_VEL_RATIO, I_Q_VEL_SWITCH, N_STATE


# The kernels come twice: ``*_a`` functions on the plain arrays they use (inlined into the chunk kernel, so
# that no per-event call passes the whole state tuple) and the documented ``BlobState`` wrappers around them.
@njit(cache=True, nogil=True, inline="always")
def predict_a(X, Pc, t_pred, n_events, i, t, prm):
    """:func:`predict_blob` on the arrays ``x, P, t_pred, n_events`` of the state."""
    dt = (t - t_pred[i]) * 1e-6
    if dt <= 0.0:
        return
    t_pred[i] = t
    x = X[i]
    P = Pc[i]
    x[0] += dt * x[2]
    x[1] += dt * x[3]
    x[6] += dt * x[7]
    # F P F^T: rows then columns (rows 2, 3, 7 are untouched sources)
    for j in range(N_STATE):
        P[0, j] += dt * P[2, j]
        P[1, j] += dt * P[3, j]
        P[6, j] += dt * P[7, j]
    for j in range(N_STATE):
        P[j, 0] += dt * P[j, 2]
        P[j, 1] += dt * P[j, 3]
        P[j, 6] += dt * P[j, 7]
    for j in range(N_STATE):
        P[j, j] += prm[I_Q + j] * dt
    if n_events[i] >= prm[I_Q_VEL_SWITCH]:
        # replace the isotropic initial velocity noise added above by the anisotropic one
        P[2, 2] -= prm[I_Q + 2] * dt
        P[3, 3] -= prm[I_Q + 3] * dt
        q = prm[I_Q_VEL] * dt
        vx, vy = x[2], x[3]
        n2 = vx * vx + vy * vy
        if n2 > 1e-18:
            r = prm[I_Q_VEL_RATIO]
            uxx, uxy, uyy = vx * vx / n2, vx * vy / n2, vy * vy / n2
            P[2, 2] += q * (r * uxx + (1.0 - r) * (1.0 - uxx))
            P[3, 3] += q * (r * uyy + (1.0 - r) * (1.0 - uyy))
            off = q * (2.0 * r - 1.0) * uxy
            P[2, 3] += off
            P[3, 2] += off
        else:
            P[2, 2] += 0.5 * q
            P[3, 3] += 0.5 * q


@njit(cache=True, nogil=True, inline="always")
def residual_a(X, t_pred, i, ex, ey, sg, t):
    """:func:`predicted_residual` on the arrays ``x, t_pred`` of the state."""
    dt = (t - t_pred[i]) * 1e-6
    if dt < 0.0:
        dt = 0.0
    px = X[i, 0] + dt * X[i, 2]
    py = X[i, 1] + dt * X[i, 3]
    th = X[i, 6] + dt * X[i, 7]
    c = math.cos(th)
    sn = math.sin(th)
    rx = ex - sg * X[i, 8] - px
    ry = ey - sg * X[i, 9] - py
    w0 = c * rx + sn * ry
    w1 = -sn * rx + c * ry
    a = w0 / X[i, 4]
    b = w1 / X[i, 5]
    return w0, w1, a * a + b * b


@njit(cache=True, nogil=True, inline="always")
def centre_a(X, t_pred, i, t):
    """:func:`predicted_centre` on the arrays ``x, t_pred`` of the state."""
    dt = (t - t_pred[i]) * 1e-6
    return X[i, 0] + dt * X[i, 2], X[i, 1] + dt * X[i, 3]


@njit(cache=True, nogil=True)
def predict_blob(s, i, t, prm):
    """Predicts slot ``i`` of state ``s`` in place to internal time ``t`` (us); no-op when ``t <= t_pred``."""
    predict_a(s.x, s.P, s.t_pred, s.n_events, i, t, prm)


@njit(cache=True, nogil=True)
def predicted_residual(s, i, ex, ey, sg, t):
    """Residual of an event to slot ``i`` predicted to internal time ``t``, without changing the state.

    Args:
        ex, ey: event position, px. sg: signed polarity (+1.0 ON, -1.0 OFF). t: internal time, us.
    Returns:
        ``(w0, w1, m)``: residual along the two principal axes, px, and the squared Mahalanobis distance.
    """
    return residual_a(s.x, s.t_pred, i, ex, ey, sg, t)


@njit(cache=True, nogil=True)
def predicted_centre(s, i, t):
    """``(px, py)`` of slot ``i`` extrapolated to internal time ``t`` (us), without changing the state."""
    return centre_a(s.x, s.t_pred, i, t)
