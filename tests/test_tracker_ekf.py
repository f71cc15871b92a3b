"""EKF of the blob tracker: against an independent dense NumPy EKF (finite-difference Jacobian), and on a
moving Gaussian blob with known centre and velocity."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.blobs import BlobTracker
from tracker.params import BlobParams
from tracker.predict import predict_blob
from tracker.testing import GaussBlob, blob_scene
from tracker.update import update_blob


def _h(x, ev, sg, ring):
    """Measurement function [y; h2] of the AEB model, written directly from its definition."""
    p, l, th, d = x[0:2], x[4:6], x[6], x[8:10]
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A = np.diag(1.0 / l)
    y = R @ A @ R.T @ (ev - sg * d - p)
    h2 = sum(float(np.sum((A @ w) ** 2)) for w in ring)
    return np.concatenate([y, [h2]])


def _dense_step(x, P, ev, sg, dt, prm, ring, n_events, lmin):
    """Textbook EKF predict + update with dense matrices and a numerical Jacobian."""
    F = np.eye(10)
    F[0, 2] = F[1, 3] = F[6, 7] = dt
    Q = np.diag(prm[10:20]).astype(float)
    if n_events >= prm[22]:
        v = x[2:4]
        u = v / np.linalg.norm(v)
        r = prm[21]
        Q[2:4, 2:4] = prm[20] * (r * np.outer(u, u) + (1 - r) * (np.eye(2) - np.outer(u, u)))
    x = F @ x
    P = F @ P @ F.T + Q * dt
    M = len(ring)
    C = np.zeros((3, 10))
    for j in range(10):
        e = np.zeros(10)
        e[j] = 1e-6 * max(1.0, abs(x[j]))
        C[:, j] = (_h(x + e, ev, sg, ring) - _h(x - e, ev, sg, ring)) / (2 * e[j])
    h = _h(x, ev, sg, ring)
    z = np.array([0.0, 0.0, 2.0 * M])
    Rm = np.diag([1.0, 1.0, 4.0 * M if M else 1.0])
    if M == 0:
        C[2] = 0.0
        z[2] = h[2] = 0.0
    S = C @ P @ C.T + Rm
    K = P @ C.T @ np.linalg.inv(S)
    x = x + K @ (z - h)
    P = (np.eye(10) - K @ C) @ P
    x[4:6] = np.maximum(x[4:6], lmin)
    return x, P


@pytest.mark.parametrize("switch", [1000, 5])
def test_update_matches_dense_reference(switch):
    params = BlobParams(q_vel_switch_events=switch, ring_len=6, bg_density=0.0)  # plain AEB update
    ev, _ = blob_scene([GaussBlob(x0=100, y0=80, vx=200, vy=-50, s1=5, s2=2, theta=0.4, dx=1.0, dy=-0.5,
                                  rate=20000)], duration_us=6000, seed=3)
    trk = BlobTracker(width=320, height=240, params=params, capacity=1)
    trk.seed(blob_id=1, target=1, t_us=0, x=100.0, y=80.0, l1=6.0, l2=3.0, theta=0.3)
    s, prm = trk.state, trk.prm
    work = np.zeros((3, 10, 3))
    ring: list[np.ndarray] = []
    n_checked = 0
    for k in range(min(ev.size, 80)):
        ex, ey, t = float(ev.x[k]), float(ev.y[k]), int(ev.t[k])
        sg = 1.0 if ev.p[k] else -1.0
        x0, P0, dt = s.x[0].copy(), s.P[0].copy(), (t - s.t_pred[0]) * 1e-6
        xr, Pr = _dense_step(x0, P0, np.array([ex, ey]), sg, max(dt, 0.0), prm, list(ring), s.n_events[0], 1.0)
        predict_blob(s, 0, t, prm)
        # residual of this event in the principal axes of the predicted state (what the ring stores)
        th = s.x[0, 6]
        e = np.array([ex, ey]) - sg * s.x[0, 8:10] - s.x[0, 0:2]
        w = np.array([np.cos(th) * e[0] + np.sin(th) * e[1], -np.sin(th) * e[0] + np.cos(th) * e[1]])
        update_blob(s, 0, ex, ey, sg, t, prm, work)
        np.testing.assert_allclose(s.x[0], xr, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(s.P[0], Pr, rtol=1e-4, atol=1e-6 * np.abs(Pr).max())
        assert np.array_equal(s.P[0], s.P[0].T)
        ring.append(w)
        ring = ring[-params.ring_len:]
        n_checked += 1
    assert n_checked == 80


def test_moving_blob_centre_and_velocity():
    """A blob at 300 px/s: centre error < 0.5 px and velocity within 5 % once converged."""
    b = GaussBlob(x0=200, y0=400, vx=300.0, vy=-120.0, s1=4.0, s2=2.5, theta=0.5, rate=10000, dx=0.8, dy=0.0)
    ev, _ = blob_scene([b], duration_us=1_500_000, noise_rate=2e4, seed=1)
    trk = BlobTracker(width=1280, height=720)
    trk.seed(blob_id=7, target=1, t_us=0, x=201.0, y=399.0)
    for s in range(0, ev.size, 4000):
        trk.step(ev.slice(s, s + 4000))
    smp = trk.samples()
    late = smp["t_us"] >= 300_000
    assert late.sum() > 1000
    cx, cy = b.centre(smp["t_us"][late])
    err = np.hypot(smp["x"][late] - cx, smp["y"][late] - cy)
    assert np.mean(err) < 0.5, np.mean(err)
    assert np.percentile(err, 95) < 1.0
    v_true = np.hypot(b.vx, b.vy)
    v_err = np.hypot(smp["vx"][late] - b.vx, smp["vy"][late] - b.vy) / v_true
    assert np.mean(v_err) < 0.05, np.mean(v_err)
    # shape converges to the generating scales (pixel rounding adds 1/12 px^2 of variance)
    bl = trk.blobs()
    l = np.sort([bl["l1"][0], bl["l2"][0]])
    assert np.allclose(l, np.sqrt(np.array([2.5, 4.0]) ** 2 + 1 / 12), rtol=0.15), l


def test_lambda_never_below_minimum():
    ev, _ = blob_scene([GaussBlob(x0=50, y0=50, s1=0.2, s2=0.2, rate=20000)], width=100, height=100,
                       duration_us=200_000, seed=2)
    trk = BlobTracker(width=100, height=100, params=BlobParams(lambda_min=1.0))
    trk.seed(blob_id=1, target=1, t_us=0, x=50.0, y=50.0, l1=3.0, l2=3.0)
    trk.step(ev)
    smp = trk.samples()
    assert smp["l1"].min() >= 1.0 and smp["l2"].min() >= 1.0
    assert trk.blobs()["l1"][0] < 1.2  # it did shrink onto the clamp
