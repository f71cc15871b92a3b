"""The Numba ORB (tracker/detector/orb.py) against OpenCV's cv2.ORB on the same SAE patches: the same keypoints,
angles within ANGLE_TOL degrees, and the MCE's C_k within C_TOL with the same trigger."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tracker.detector.config import DetectorConfig
from tracker.detector.mce import MotionConsistencyEstimator
from tracker.detector.orb import orb_umax
from tracker.detector.sae import new_sae, sae_add, sae_image_blur

ANGLE_TOL = 0.02   # degrees: OpenCV's fastAtan2 against atan2 (measured max 0.009 on 7,714 keypoints)
C_TOL = 1e-3       # C_k (measured max 3.1e-4 on 760 patches of a cluttered synthetic scene)
W, H = 320, 240


def _scene_sae(seed):
    """An SAE with moving edges of random direction, blobs and uniform noise (all events unassociated)."""
    rng = np.random.default_rng(seed)
    xs, ys, ts = [], [], []
    dur = 30_000
    for _ in range(6):
        n = 3000
        t = np.sort(rng.integers(0, dur, n))
        ang = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        c = rng.uniform([40, 40], [W - 40, H - 40])
        s = rng.uniform(-rng.uniform(5, 30), 15, n)
        pos = c + (rng.uniform(200, 1500) * (t - dur) * 1e-6)[:, None] * d + s[:, None] * np.array([-d[1], d[0]])
        pos += rng.normal(0, 0.8, (n, 2))
        xs.append(pos[:, 0]); ys.append(pos[:, 1]); ts.append(t)
    n = int(rng.integers(2000, 12000))
    xs.append(rng.uniform(0, W, n)); ys.append(rng.uniform(0, H, n)); ts.append(rng.integers(0, dur, n))
    x = np.clip(np.concatenate(xs), 0, W - 1).astype(np.uint16)
    y = np.clip(np.concatenate(ys), 0, H - 1).astype(np.uint16)
    t = np.concatenate(ts).astype(np.int64)
    o = np.argsort(t, kind="stable")
    s = new_sae(W, H, cell=32)
    sae_add(*s, 32, x[o], y[o], t[o], np.ones(t.size, np.uint8))
    return s.T, int(t.max()), x, y


def test_umax_is_opencvs_circle():
    # ORB's 31 px patch (OpenCV's default): the rows of its well-known circle (symmetric about the diagonal)
    assert orb_umax(31).tolist()[:16] == [15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3]
    assert orb_umax(11).tolist()[:6] == [5, 5, 5, 4, 3, 2]


@pytest.mark.parametrize("blur", [1.0, 2.0])
def test_numba_orb_keypoints_and_angles_equal_opencv(blur):
    cfg = DetectorConfig(sae_blur=blur, compact_tau=0.0, compact_gate=0.0)   # C_k on every patch (no gate)
    ref = MotionConsistencyEstimator(cfg, backend="opencv")
    nb = MotionConsistencyEstimator(cfg, backend="numba")
    n_kp = n_many = 0
    for seed in range(4):
        T, t_now, x, y = _scene_sae(seed)
        for q in np.random.default_rng(seed).integers(0, x.size, 30):
            sae_image_blur(T, int(x[q]), int(y[q]), t_now, ref._lut, 64, ref._kq, ref._pad, ref._hbuf, ref._acc,
                           ref._blurred, 0)
            img = ref._blurred.copy()
            a_ref, p_ref = ref._orb_keypoints(img)
            a_nb, p_nb = nb._orb_keypoints(img)
            # the same keypoint set (OpenCV's order is not defined: compare sorted by position)
            assert sorted(map(tuple, p_ref.tolist())) == sorted(map(tuple, p_nb.tolist()))
            o_ref = np.lexsort((p_ref[:, 0], p_ref[:, 1]))
            o_nb = np.lexsort((p_nb[:, 0], p_nb[:, 1]))
            d = (a_ref[o_ref] - a_nb[o_nb] + 180.0) % 360.0 - 180.0
            assert np.all(np.abs(d) <= ANGLE_TOL)
            n_kp += a_ref.size
            n_many += a_ref.size > cfg.orb_max_keypoints  # retainBest kept the ties at the boundary
            r_ref = ref.evaluate(T, int(x[q]), int(y[q]), t_now)
            r_nb = nb.evaluate(T, int(x[q]), int(y[q]), t_now)
            assert r_ref.n_keypoints == r_nb.n_keypoints and r_ref.n_active == r_nb.n_active
            assert abs(r_ref.consistency - r_nb.consistency) <= C_TOL
            if abs(r_ref.consistency - cfg.tau_c) > C_TOL:
                assert r_ref.trigger == r_nb.trigger
    assert n_kp >= 300


def test_numba_orb_retain_best_and_borders_on_random_images():
    """Random textures (many FAST corners: the nfeatures cut with ties, the image border) and a blank image."""
    cfg = DetectorConfig(orb_max_keypoints=32)
    ref = MotionConsistencyEstimator(cfg, backend="opencv")
    nb = MotionConsistencyEstimator(cfg, backend="numba")
    rng = np.random.default_rng(3)
    cut = 0
    for k in range(20):
        img = cv2.GaussianBlur(rng.integers(0, 256, (64, 64), dtype=np.uint8), (0, 0), 1.0 + 0.1 * k)
        a_ref, p_ref = ref._orb_keypoints(img)
        a_nb, p_nb = nb._orb_keypoints(img)
        assert sorted(map(tuple, p_ref.tolist())) == sorted(map(tuple, p_nb.tolist()))
        assert p_nb.size == 0 or (p_nb.min() >= 6 and p_nb.max() < 58)
        cut += a_ref.size >= 32
    assert cut >= 5
    blank = np.zeros((64, 64), np.uint8)
    assert nb._orb_keypoints(blank)[0].size == 0 == ref._orb_keypoints(blank)[0].size
