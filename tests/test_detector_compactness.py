"""The compactness trigger of MCE (tracker.detector.mce, ``compact_*`` of DetectorConfig): kappa_k against a direct
NumPy count, the three outcomes of the rule (spawn by compactness, the C_k rule between gate and tau, no ORB below
the gate), and the eta that a compactness-triggered candidate carries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.detector.config import DetectorConfig
from tracker.detector.initiation import reset_slot
from tracker.detector.mce import MceResult, MotionConsistencyEstimator
from tracker.detector.sae import NEVER, sae_patch_activity
from tracker.detector.state import new_detector_state

W, H = 200, 150
WINDOW = 30_000


def _activity_ref(T, cx, cy, t_now, window, size, radius):
    """The same counts from NumPy: the patch is the size x size square from (cx - size // 2, cy - size // 2)."""
    half = size // 2
    ys, xs = np.mgrid[cy - half:cy - half + size, cx - half:cx - half + size]
    inside = (xs >= 0) & (xs < T.shape[1]) & (ys >= 0) & (ys < T.shape[0])
    age = np.full(xs.shape, -1, np.int64)
    age[inside] = t_now - T[ys[inside], xs[inside]]
    active = inside & (age >= 0) & (age <= window)
    near = active & (np.abs(xs - cx) <= radius) & (np.abs(ys - cy) <= radius)
    return int(active.sum()), int(near.sum())


def test_patch_activity_equals_a_direct_count():
    rng = np.random.default_rng(3)
    T = np.full((H, W), NEVER, np.int64)
    on = rng.random(T.shape) < 0.25
    T[on] = rng.integers(-2_000, 32_000, int(on.sum()))   # some in the future of t_now, some older than the window
    T[70, 100], T[70, 101], T[70, 102] = 30_000, 0, -1    # age 0, age = window, one past it
    for cx, cy in ((100, 70), (0, 0), (W - 1, H - 1), (5, 140), (190, 3), (31, 32)):
        for radius in (0, 3, 6, 40):
            got = sae_patch_activity(T, cx, cy, 30_000, WINDOW, 64, radius)
            assert tuple(got) == _activity_ref(T, cx, cy, 30_000, WINDOW, 64, radius), (cx, cy, radius)


def _sae_with(points, t_now=30_000):
    T = np.full((H, W), NEVER, np.int64)
    for x, y in points:
        T[y, x] = t_now - 1_000
    return T


def test_a_small_isolated_blob_spawns_by_compactness_without_orb():
    cfg = DetectorConfig()
    blob = [(100 + dx, 70 + dy) for dx in range(-2, 3) for dy in range(-2, 3)]        # 25 px, a small drone
    T = _sae_with(blob + [(80, 50), (120, 90)])                                        # and two stray pixels
    r = MotionConsistencyEstimator(cfg).evaluate(T, 100, 70, 30_000)
    assert r.compactness == pytest.approx(25 / (27 + 1))
    assert r.trigger and math.isnan(r.consistency) and r.n_keypoints == 0 and r.n_active == 27


def test_extended_structure_below_the_gate_is_not_evaluated_by_orb():
    """A moving edge 48 px long: its events are spread over the patch, kappa_k is below the gate, no spawn and no
    ORB, though the C_k rule alone would spawn on part of the same patches."""
    from sae_scenes import edge_events, sae_of

    gated = MotionConsistencyEstimator(DetectorConfig(sae_blur=1.0))
    c_only = MotionConsistencyEstimator(DetectorConfig(sae_blur=1.0, compact_tau=0.0, compact_gate=0.0))
    c_triggers = 0
    for seed in range(6):
        x, y, t = edge_events(seed)
        T = sae_of(x, y, t)[0]
        args = (T, int(x[-1]), int(y[-1]), int(t[-1]))
        r = gated.evaluate(*args)
        assert r.compactness < DetectorConfig().compact_gate
        assert not r.trigger and math.isnan(r.consistency) and r.n_keypoints == 0
        n, near = sae_patch_activity(*args, WINDOW, 64, DetectorConfig().compact_radius)
        assert r.compactness == pytest.approx(near / (n + 1)) and r.n_active == n
        c_triggers += c_only.evaluate(*args).trigger
    assert c_triggers >= 5


def test_between_gate_and_tau_the_c_rule_decides():
    """kappa_k between the gate and tau: the result is the C_k rule's, the same C_k and keypoints as with the
    compactness trigger off."""
    rng = np.random.default_rng(5)
    cfg = DetectorConfig(sae_blur=1.0)
    gated = MotionConsistencyEstimator(cfg)
    c_only = MotionConsistencyEstimator(cfg.replace(compact_tau=0.0, compact_gate=0.0))
    seen = 0
    for k in range(40):
        # a 9x9 block around the event and a ring of spread activity: kappa_k near 81 / (81 + n_ring)
        pts = [(100 + dx, 70 + dy) for dx in range(-4, 5) for dy in range(-4, 5)]
        n_ring = int(rng.integers(150, 500))
        ang = rng.uniform(0, 2 * np.pi, n_ring)
        rad = rng.uniform(10, 30, n_ring)
        pts += list(zip((100 + rad * np.cos(ang)).astype(int), (70 + rad * np.sin(ang)).astype(int)))
        T = _sae_with(pts)
        T[70, 100] = 30_000 - int(rng.integers(0, 500))
        r = gated.evaluate(T, 100, 70, 30_000)
        if not cfg.compact_gate <= r.compactness <= cfg.compact_tau:
            continue
        seen += 1
        ref = c_only.evaluate(T, 100, 70, 30_000)
        assert (r.consistency, r.n_keypoints, r.trigger) == (ref.consistency, ref.n_keypoints, ref.trigger)
    assert seen >= 10


def test_a_compactness_triggered_candidate_carries_compact_eta():
    cfg = DetectorConfig()
    ds = new_detector_state(4, ring_len=cfg.ring_len, verify_buffer=cfg.verify_buffer)
    by_kappa = MceResult(float("nan"), 0, True, 10.0, 0.0, 0.9, 30, cfg.compact_tau + 0.1)
    by_c = MceResult(0.9, 5, True, 10.0, 0.0, 0.9, 300, cfg.compact_tau - 0.05)
    reset_slot(ds, 0, t_us=1000, result=by_kappa, cfg=cfg, cell=3)
    reset_slot(ds, 1, t_us=1000, result=by_c, cfg=cfg, cell=4)
    assert ds.c_score[0] == cfg.compact_eta and ds.c_score[1] == 0.9
    reset_slot(ds, 2, t_us=1000, result=by_kappa, cfg=cfg.replace(compact_eta=0.7), cell=3)
    assert ds.c_score[2] == 0.7
