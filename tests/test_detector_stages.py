"""Standalone detector stages on hand-made inputs: SAE, MCE (C_k), the plane-fit trigger, MCC."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.detector.config import DetectorConfig
from tracker.detector.mcc import cluster
from tracker.detector.mce import MotionConsistencyEstimator, consistency
from tracker.detector.sae import NEVER, sae_image, sae_plane_fit

from sae_scenes import W, H, edge_events, noise_events, sae_of


C_ONLY = {"compact_tau": 0.0, "compact_gate": 0.0}   # the seed paper's C_k trigger alone: C_k on every patch


def test_sae_keeps_latest_unassociated_time_and_cell_counters():
    x = np.array([5, 5, 40, 7], np.uint16)
    y = np.array([6, 6, 3, 6], np.uint16)
    t = np.array([10, 20, 30, 40], np.int64)
    take = np.array([1, 1, 1, 0], np.uint8)  # the last event was associated: it must not enter the SAE
    T, n, cx, cy, ct = sae_of(x, y, t, take)
    assert T[6, 5] == 20 and T[3, 40] == 30 and T[6, 7] == NEVER
    assert n[0, 0] == 2 and n[0, 1] == 1 and ct[0, 0] == 20 and (cx[0, 1], cy[0, 1]) == (40, 3)
    img = np.zeros((64, 64), np.uint8)
    active = sae_image(T, 20, 6, 30, 0.0, 1000, 64, img)
    assert active == 2 and img[32, 32 - 15] == 255 and img[32 - 3, 32 + 20] == 255 and int(img.sum()) == 510
    assert sae_image(T, 20, 6, 30, 0.0, 5, 64, img) == 1  # the pixel written at t=20 is older than 5 us


def test_consistency_formula_against_direct_computation():
    theta = np.array([0.1, 0.2, np.pi + 0.15, 1.4])
    alpha = np.array([1.0, 0.5, 0.8, 0.1])
    c, d_ref = consistency(theta, alpha)
    d = np.stack([np.cos(theta), np.sin(theta)], 1)
    s = (alpha[:, None] * d).sum(0)
    ref = s / np.linalg.norm(s)
    assert c == pytest.approx((alpha * np.abs(d @ ref)).sum() / alpha.sum(), rel=1e-6)
    # aligned orientations: C = 1; opposite ones count as consistent (|d . d_ref|)
    assert consistency(np.array([0.3, 0.3, 0.3]), np.ones(3))[0] == pytest.approx(1.0, abs=1e-6)
    assert consistency(np.array([0.0, 0.0, np.pi]), np.ones(3))[0] == pytest.approx(1.0, abs=1e-6)
    assert consistency(np.zeros(0), np.zeros(0))[0] == 0.0


def test_coherent_edge_gives_high_consistency_and_noise_low():
    # C_k itself, on a thin (1-2 px) hand-made edge: with the default blur (2 px) such an edge keeps only a few
    # FAST corners, so the formula is checked at sigma 1 px, where both the edge and dense noise have many
    mce = MotionConsistencyEstimator(DetectorConfig(sae_blur=1.0, **C_ONLY))
    c_edge, c_noise, trig_edge, trig_noise = [], [], 0, 0
    for seed in range(6):
        for gen, out in ((edge_events, c_edge), (noise_events, c_noise)):
            x, y, t = gen(seed)
            T = sae_of(x, y, t)[0]
            r = mce.evaluate(T, int(x[-1]), int(y[-1]), int(t[-1]))
            out.append(r.consistency)
            if gen is edge_events:
                trig_edge += r.trigger
            else:
                trig_noise += r.trigger
    assert min(c_edge) > max(c_noise)
    assert np.mean(c_edge) > 0.85 and np.mean(c_noise) < 0.75
    assert trig_edge >= 5 and trig_noise == 0


def test_default_blur_leaves_no_keypoints_on_sparse_isolated_noise():
    """Sparse background activity (isolated pixels, 10-50 active in the 64x64 patch, as in dense-clutter scenes)
    gives ORB corners with random orientations at sigma 1 px, which dilute C_k of a drone nearby; the default
    blur spreads an isolated pixel below the FAST threshold, so such a patch has at most n_min keypoints and can
    never trigger. A moving edge still triggers at the default blur (less often than at 1 px)."""
    cfg = DetectorConfig(**C_ONLY)
    sharp = MotionConsistencyEstimator(cfg.replace(sae_blur=1.0))
    default = MotionConsistencyEstimator(cfg)
    n_sharp, n_default = [], []
    for seed in range(8):
        x, y, t = noise_events(seed, n=500)
        T = sae_of(x, y, t)[0]
        n_sharp.append(sharp.keypoints(T, int(x[-1]), int(y[-1]), int(t[-1]))[0].size)
        n_default.append(default.keypoints(T, int(x[-1]), int(y[-1]), int(t[-1]))[0].size)
        assert not default.evaluate(T, int(x[-1]), int(y[-1]), int(t[-1])).trigger
    assert min(n_sharp) > cfg.n_min and max(n_default) <= cfg.n_min
    trig = 0
    for seed in range(6):
        x, y, t = edge_events(seed)
        T = sae_of(x, y, t)[0]
        trig += default.evaluate(T, int(x[-1]), int(y[-1]), int(t[-1])).trigger
    assert trig >= 2  # 3 of the 6 (6 of 6 at sigma 1 px, the test above): thin edges pay for the denoising


def test_plane_fit_recovers_a_planar_time_surface_and_triggers_no_mce_variant():
    T = np.full((H, W), NEVER, np.int64)
    yy, xx = np.mgrid[100:140, 100:140]
    vx, vy = 500.0, -200.0  # px/s; the surface t = (v . x) / |v|^2
    g = np.array([vx, vy]) / (vx ** 2 + vy ** 2) * 1e6
    T[yy, xx] = (100_000 + g[0] * (xx - 120) + g[1] * (yy - 120)).astype(np.int64)
    n, r2, ex, ey = sae_plane_fit(T, 120, 120, int(T.max()), 10**9, 64)
    assert n == 1600 and r2 > 0.999
    assert (ex, ey) == (pytest.approx(vx, rel=1e-2), pytest.approx(vy, rel=1e-2))
    lr = MotionConsistencyEstimator(DetectorConfig(use_mce=False, sae_window_us=10**9))
    assert lr.evaluate(T, 120, 120, int(T.max())).trigger
    x, y, t = noise_events(3)
    assert not lr.evaluate(sae_of(x, y, t)[0], int(x[-1]), int(y[-1]), int(t[-1])).trigger


def _drone_fragments(rng, centre, vel, k=3):
    p = centre + rng.normal(0, 4.0, (k, 2))
    v = vel + rng.normal(0, 20.0, (k, 2))
    return p, v


def test_mcc_puts_the_fragments_of_one_drone_into_one_uav():
    cfg = DetectorConfig()
    rng = np.random.default_rng(0)
    pa, va = _drone_fragments(rng, np.array([300.0, 200.0]), np.array([250.0, 0.0]), k=4)
    pb, vb = _drone_fragments(rng, np.array([700.0, 400.0]), np.array([250.0, 0.0]), k=2)  # same speed, far away
    p, v = np.concatenate([pa, pb]), np.concatenate([va, vb])
    eta = np.array([0.9, 0.8, 0.7, 0.95, 0.85, 0.6])
    none = np.zeros((0, 2))
    g = cluster(p, v, eta, none, none, np.zeros(0), cfg)
    assert len(set(g.blob_group[:4])) == 1 and len(set(g.blob_group[4:])) == 1
    assert g.blob_group[0] != g.blob_group[4] and g.z.shape == (2, 4)
    ga = g.blob_group[0]
    za = (eta[:4, None] * np.concatenate([pa, va], 1)).sum(0) / eta[:4].sum()
    np.testing.assert_allclose(g.z[ga], za, rtol=1e-6)
    assert g.omega[ga] == pytest.approx(eta[:4].mean(), rel=1e-6)
    # with a predicted track near drone B, B's fragments join it and A forms a new group
    g2 = cluster(p, v, eta, np.array([[702.0, 398.0]]), np.array([[240.0, 5.0]]), np.array([0.01]), cfg)
    assert g2.group_track[g2.blob_group[4]] == 0 and g2.group_track[g2.blob_group[0]] == -1
    # the ablation: one blob, one object
    g3 = cluster(p, v, eta, none, none, np.zeros(0), cfg.replace(use_mcc=False))
    assert len(set(g3.blob_group.tolist())) == 6


def test_mcc_stability_threshold_and_staleness():
    cfg = DetectorConfig()
    p = np.array([[100.0, 100.0]])
    v = np.array([[0.0, 0.0]])
    g = cluster(p, v, np.array([0.05]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), cfg)
    assert not g.stable[0]  # omega = 0.05 < tau_omega
    # a track not updated for a long time loses the blob (staleness term)
    fresh = cluster(p, v, np.array([0.9]), p + 1, v, np.array([0.0]), cfg)
    stale = cluster(p, v, np.array([0.9]), p + 1, v, np.array([2.0]), cfg)
    assert fresh.group_track[0] == 0 and stale.group_track[0] == -1


def test_fused_sae_blur_equals_opencv_gaussian_blur():
    import cv2

    from tracker.detector.sae import decay_lut, gaussian_kernel_q8, sae_image_blur, sae_image_lut

    rng = np.random.default_rng(5)
    T = np.full((90, 120), NEVER, np.int64)
    on = rng.random(T.shape) < 0.08
    T[on] = rng.integers(0, 30_000, int(on.sum()))
    T[40:50, 60:75] = 29_990                            # a dense bright block next to sparse noise
    lut = decay_lut(100e-6, 30_000)
    size = 64
    img = np.zeros((size, size), np.uint8)
    out = np.zeros((size, size), np.uint8)
    for sigma in (1.0, 2.0, 3.0):
        kq = gaussian_kernel_q8(sigma)
        r = kq.size // 2
        pad = np.zeros((size + 2 * r, size + 2 * r), np.int32)
        hbuf = np.zeros((size + 2 * r, size), np.int32)
        acc = np.zeros(size, np.int32)
        assert kq.sum() == 256
        for cx, cy in ((60, 45), (3, 2), (118, 88), (64, 30)):  # inside and across every sensor border
            n_ref = sae_image_lut(T, cx, cy, 30_000, lut, size, img)
            n = sae_image_blur(T, cx, cy, 30_000, lut, size, kq, pad, hbuf, acc, out, 0)
            assert n == n_ref
            np.testing.assert_array_equal(out, cv2.GaussianBlur(img, (0, 0), sigma))
        # every pixel at 255: the largest sums the blur accumulates (255 * 2^16)
        full = np.full_like(T, 30_000)
        sae_image_lut(full, 60, 45, 30_000, lut, size, img)
        sae_image_blur(full, 60, 45, 30_000, lut, size, kq, pad, hbuf, acc, out, 0)
        assert img.min() == 255
        np.testing.assert_array_equal(out, cv2.GaussianBlur(img, (0, 0), sigma))


def _random_blobs(rng, n, m):
    """n blobs in a few clumps (some near m tracks), eta in [0, 1]; tracks oldest first, two of them twins."""
    centres = rng.uniform(50, 900, (max(1, n // 3), 2))
    p = centres[rng.integers(0, centres.shape[0], n)] + rng.normal(0, 12, (n, 2))
    v = rng.normal(0, 200, (n, 2))
    eta = rng.uniform(0, 1, n)
    if n:
        eta[rng.integers(0, n)] = eta.max()  # a tie for the seed choice
    pt = np.concatenate([centres[:m] + rng.normal(0, 5, (min(m, centres.shape[0]), 2)),
                         rng.uniform(50, 900, (max(0, m - centres.shape[0]), 2))])[:m]
    vt = rng.normal(0, 200, (m, 2))
    if m >= 2:
        pt[-1], vt[-1] = pt[0] + 3.0, vt[0] + 10.0  # the youngest track is the oldest one seen twice
    return p, v, eta, pt, vt, rng.uniform(0, 0.2, m)


@pytest.mark.parametrize("seed", range(40))
def test_cluster_kernel_equals_the_numpy_reference(seed):
    from tracker.detector.mcc import cluster_reference

    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(0, 25)), int(rng.integers(0, 5))
    p, v, eta, pt, vt, dt = _random_blobs(rng, n, m)
    cfg = DetectorConfig()
    a = cluster(p, v, eta, pt, vt, dt, cfg)
    b = cluster_reference(p, v, eta, pt, vt, dt, cfg)
    np.testing.assert_array_equal(a.blob_group, b.blob_group)
    np.testing.assert_array_equal(a.group_track, b.group_track)
    np.testing.assert_array_equal(a.stable, b.stable)
    np.testing.assert_allclose(a.z, b.z, rtol=1e-14)
    np.testing.assert_array_equal(a.omega, b.omega)  # NumPy's pairwise summation order, bit for bit


def test_numpy_order_sum_is_bit_exact():
    from tracker.detector.mcc import _np_sum

    rng = np.random.default_rng(5)
    for n in [0, 1, 7, 8, 9, 16, 17, 127, 128, 129, 130, 200, 257, 1000, 4099]:
        a = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, n)
        assert _np_sum(a, n) == (a.sum() if n else 0.0), n


@pytest.mark.parametrize("blur", [1.0, 2.0])
def test_evaluate_fused_consistency_equals_keypoints_then_formula(blur):
    """evaluate()'s one-call C_k (keypoint_consistency after ORB) is bit-identical to keypoints() followed by
    consistency(), with the same keypoint count, on edges and noise."""
    mce = MotionConsistencyEstimator(DetectorConfig(sae_blur=blur, **C_ONLY))
    n_with_kp = 0
    for seed in range(6):
        for gen in (edge_events, noise_events):
            x, y, t = gen(seed)
            T = sae_of(x, y, t)[0]
            for k in (-1, -50, -300):
                ex, ey, et = int(x[k]), int(y[k]), int(t[-1])
                theta, alpha, n_active = mce.keypoints(T, ex, ey, et)
                c_ref = consistency(theta, alpha)[0] if theta.size else 0.0
                r = mce.evaluate(T, ex, ey, et)
                assert r.consistency == c_ref and r.n_keypoints == theta.size and r.n_active == n_active
                n_with_kp += theta.size > 0
    assert n_with_kp >= 10


def test_sae_image_lut_equals_the_exponential_image():
    """The branch-free table rendering gives sae_image's pixels and active count: ages 0, the window, one past
    it, future timestamps, never-written pixels, patches inside and across every border."""
    from tracker.detector.sae import decay_lut, sae_image_lut

    rng = np.random.default_rng(8)
    T = np.full((100, 150), NEVER, np.int64)
    on = rng.random(T.shape) < 0.3
    T[on] = rng.integers(-500, 31_500, int(on.sum()))   # some pixels in the future of t_now, some too old
    T[50, 70], T[50, 71], T[50, 72] = 30_000, 0, -1     # age 0, age = window, one past the window
    lut = decay_lut(100e-6, 30_000)
    ref, got = np.zeros((64, 64), np.uint8), np.zeros((64, 64), np.uint8)
    for cx, cy in ((75, 50), (0, 0), (149, 99), (31, 32), (118, 67), (-10, 120), (70, 50)):
        n_ref = sae_image(T, cx, cy, 30_000, 100e-6, 30_000, 64, ref)
        assert sae_image_lut(T, cx, cy, 30_000, lut, 64, got) == n_ref
        np.testing.assert_array_equal(got, ref)
    assert ref[32, 32] == 255 and ref[32, 33] >= 1 and ref[32, 34] == 0   # the patch at (70, 50)
