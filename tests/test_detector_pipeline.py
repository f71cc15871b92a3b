"""The detector end to end on small hand-made scenes (tracker.detector.toyscene), and its command line."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.eventfile import EventFile, write_event_file
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene
from tracker.params import I_BG_DENSITY
from tracker.state import CANDIDATE, VALID


def _run(scene, cfg, chunk=50_000):
    det = Detector(width=scene.width, height=scene.height, config=cfg)
    outs = [det.process(scene.events.slice(s, s + chunk)) for s in range(0, scene.events.size, chunk)]
    lab, tgt, sc = (np.concatenate([o[i] for o in outs]) for i in range(3))
    return det, lab, tgt, sc, det.finish()


@pytest.fixture(scope="module")
def clean_scene():
    return toy_scene(seed=11, duration_s=0.8, drones=2, clutter=0, width=480, height=320)


def _duplicates(tracks, gt, gate=25.0):
    """Sum over frames and GT drones of (number of UAV tracks within ``gate`` px of the drone - 1)."""
    dup = 0
    for t in np.unique(tracks["t_us"]):
        g = np.abs(gt["t_us"] - (t // 1000) * 1000) < 1
        m = tracks["t_us"] == t
        for cx, cy in zip(gt["cx"][g], gt["cy"][g]):
            near = np.hypot(tracks["cx"][m] - cx, tracks["cy"][m] - cy) < gate
            dup += max(0, int(near.sum()) - 1)
    return dup


def test_detects_drones_in_noise_with_labels_and_tracks(clean_scene):
    det, lab, tgt, sc, tracks = _run(clean_scene, DetectorConfig(use_mt=False))
    truth = clean_scene.label.astype(bool)
    pred = lab.astype(bool)
    precision = (pred & truth).sum() / max(1, pred.sum())
    recall = (pred & truth).sum() / truth.sum()
    assert precision > 0.9 and recall > 0.5
    assert np.all((tgt > 0) == pred) and np.all(sc[pred] > 0)
    # every drone is covered by a UAV track box in most of the frames after the first 0.2 s
    gt = clean_scene.gt
    hits = total = 0
    for t in np.unique(tracks["t_us"][tracks["t_us"] > 200_000]):
        m = tracks["t_us"] == t
        g = gt["t_us"] == (t // 1000) * 1000
        for cx, cy in zip(gt["cx"][g], gt["cy"][g]):
            total += 1
            hits += bool(np.any((tracks["x0"][m] - 3 <= cx) & (cx <= tracks["x1"][m] + 3)
                                & (tracks["y0"][m] - 3 <= cy) & (cy <= tracks["y1"][m] + 3)))
    assert total > 0 and hits / total > 0.6
    steps = np.diff(np.unique(tracks["t_us"]))
    assert np.allclose(steps[steps < 40_000], 33_333, atol=1)  # one row per frame of 33.33 ms


def test_chunking_does_not_change_the_result(clean_scene):
    cfg = DetectorConfig(use_mt=False)
    _, lab1, tgt1, _, tr1 = _run(clean_scene, cfg, chunk=7_777)
    _, lab2, tgt2, _, tr2 = _run(clean_scene, cfg, chunk=1 << 20)
    assert np.array_equal(lab1, lab2) and np.array_equal(tgt1, tgt2)
    assert np.array_equal(tr1["t_us"], tr2["t_us"]) and np.allclose(tr1["cx"], tr2["cx"])


def test_mcc_gives_fewer_duplicate_uav_tracks_than_one_blob_one_object():
    scene = toy_scene(seed=3, duration_s=0.8, drones=2, clutter=0, width=480, height=320, size=36.0, spread=True)
    _, _, _, _, tr_mcc = _run(scene, DetectorConfig(use_mt=False))
    _, _, _, _, tr_blob = _run(scene, DetectorConfig(use_mt=False, use_mcc=False))
    d_mcc, d_blob = _duplicates(tr_mcc, scene.gt), _duplicates(tr_blob, scene.gt)
    assert d_blob > 0 and d_mcc < d_blob


def test_time_going_backwards_is_an_error(clean_scene):
    from dataset.errors import EsuavError

    det = Detector(width=clean_scene.width, height=clean_scene.height, config=DetectorConfig(use_mt=False))
    det.process(clean_scene.events.slice(1000, 2000))
    with pytest.raises(EsuavError, match="decrease"):
        det.process(clean_scene.events.slice(0, 10))


def test_cli_writes_labels_tracks_and_boxes_and_rejects_bad_input(tmp_path, clean_scene, capsys):
    from tracker.detector.cli import main

    src = tmp_path / "in.h5"
    write_event_file(src, clean_scene.events, width=clean_scene.width, height=clean_scene.height)
    out = tmp_path / "pred.h5"
    assert main(["detect", str(src), "--out", str(out), "--no-mt"]) == 0
    with EventFile(out) as ef:
        assert ef.n_events == clean_scene.events.size
        assert set(ef.label_names) == {"label", "target", "score"}
        tabs = ef.tables
        assert {"uav_tracks", "boxes"} <= set(tabs)
        assert set(tabs["uav_tracks"]) >= {"t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1"}
        assert tabs["uav_tracks"]["t_us"].size > 0 and ef.read_labels("label").sum() > 0
    # --accurate and --lag-ms reach the detector (its configuration is recorded in the output's attributes)
    out3 = tmp_path / "pred3.h5"
    assert main(["detect", str(src), "--out", str(out3), "--no-mt", "--accurate", "--lag-ms", "250"]) == 0
    import h5py
    from tracker.detector.config import ACCURATE

    assert ACCURATE and all(getattr(DetectorConfig(), k) != v for k, v in ACCURATE.items())
    for path, want, lag in ((out, DetectorConfig(), 0), (out3, DetectorConfig().replace(**ACCURATE), 250_000)):
        with h5py.File(path) as f:
            cfg = str(f.attrs["detector_config"])
        for name in ("tau_c", "tau_y", "mce_cooldown_us", "compact_tau", "compact_gate"):
            assert f"{name}={getattr(want, name)}," in cfg, (name, cfg)
        assert "use_mt=False" in cfg and f"lag_us={lag}," in cfg
    with EventFile(out3) as ef:   # the smoothed file holds every event, in order
        assert ef.n_events == clean_scene.events.size
        assert np.array_equal(ef.read().t, clean_scene.events.t)
    for lag in ("-1", "nan", "20000"):
        out4 = tmp_path / "pred4.h5"
        assert main(["detect", str(src), "--out", str(out4), "--lag-ms", lag]) == 2
        assert not out4.exists()
        assert "--lag-ms" in capsys.readouterr().err
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"garbage")
    out2 = tmp_path / "pred2.h5"
    assert main(["detect", str(bad), "--out", str(out2)]) == 2
    assert not out2.exists() and not list(tmp_path.glob(".*part"))
    assert "bad.h5" in capsys.readouterr().err


@pytest.fixture(scope="module")
def synth_runs(tmp_path_factory):
    """One synthetic scene (seed 201: used neither for training, 0-2, nor for tuning, 10-13; 6 s, the default
    1280x720 and event rate) through the full model, --no-mcc and --tiny, each evaluated like
    ``esuav eval GT PRED --field label``. The full model's MOTA edge over --no-mcc is small per scene and grows
    with the scene's length (each re-spawned blob is a new object without MCC): on this seed it is a tie at 4 s
    (docs/detector.md, Results)."""
    from dataset.synth import write_scene
    from eval import evaluate
    from tracker.detector.api import detect_file

    d = tmp_path_factory.mktemp("synth_ablation")
    scene = d / "scene.h5"
    write_scene(scene, seed=201, duration_s=6.0, drones=3)
    out = {}
    for name, cfg in (("full", DetectorConfig()), ("no-mcc", DetectorConfig(use_mcc=False)),
                      ("tiny", DetectorConfig(tiny=True))):
        pred = d / f"{name}.h5"
        detect_file(scene, pred, cfg)
        m = evaluate([(scene, pred)], field="label").metrics
        with EventFile(pred) as ef:
            ids = np.unique(ef.tables["uav_tracks"]["target"]).size
        out[name] = (m, ids)
    return out


def test_full_model_beats_no_mcc_and_tiny_detects_drones(synth_runs):
    (full, ids_full), (nomcc, ids_nomcc), (tiny, _) = synth_runs["full"], synth_runs["no-mcc"], synth_runs["tiny"]
    assert full["pd"] > 0.3
    assert full["mota"] >= nomcc["mota"]
    # MCC keeps a UAV's identity across re-spawned blobs; one blob, one object does not
    assert ids_full < ids_nomcc
    assert tiny["pd"] > 0.3  # intermittent MCE still finds the drones (later than the full model)


@pytest.mark.parametrize("cfg", [DetectorConfig(), DetectorConfig(direction_sets=100), DetectorConfig(use_mt=False)],
                         ids=["mt", "mt-every-direction", "no-mt"])
def test_numba_control_kernels_equal_their_python_references(cfg):
    """lifecycle_kernel and promotion_kernel (Detector._lifecycle, _verify) against the NumPy/Python code of
    tests/detector_reference.py: same labels, tracks, stats and blob state."""
    from detector_reference import lifecycle_reference, verify_reference

    scene = toy_scene(seed=11, duration_s=0.8, drones=2, clutter=4, width=480, height=320)
    fast = Detector(width=scene.width, height=scene.height, config=cfg)
    ref = Detector(width=scene.width, height=scene.height, config=cfg, verifier=fast.verifier)
    ref._lifecycle = lambda t_b: lifecycle_reference(ref, t_b)
    ref._verify = lambda t_b: verify_reference(ref, t_b)
    outs = [[d.process(scene.events.slice(s, s + 30_000)) for s in range(0, scene.events.size, 30_000)]
            for d in (fast, ref)]
    for a, b in zip(*outs):
        for u, w in zip(a, b):
            np.testing.assert_array_equal(u, w)
    if cfg.use_mt:
        assert fast.stats.promoted > 5 and fast.stats.rejected > 0  # both branches of the buffer ran
    assert fast.stats == ref.stats
    for name in ("conf", "n_conf", "y_hat", "dir_set", "verified_at", "uav_of"):
        np.testing.assert_array_equal(getattr(fast.state, name), getattr(ref.state, name))
    for name in ("x", "status", "reason", "target", "head", "nxt", "prv"):
        np.testing.assert_array_equal(getattr(fast.trk.state, name), getattr(ref.trk.state, name))
    ta, tb = fast.finish(), ref.finish()
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k])


@pytest.mark.parametrize("sets", [0, 1, 3])
def test_the_verifier_sets_a_candidates_direction_at_its_first_direction_sets_verifications(sets):
    """promotion_kernel: v = s (cos phi, sin phi), s = max(|v|, spawn speed), at a candidate's first
    ``direction_sets`` verifications only; later ones (and the promotion itself) leave the velocity to the EKF."""
    from tracker.detector.promotion import KEEP, PROMOTE, promotion_kernel
    from tracker.detector.state import new_detector_state
    from tracker.params import N_STATE

    B, n = 2, 4
    ds = new_detector_state(n, ring_len=8, verify_buffer=B)
    status = np.full(n, CANDIDATE, np.int8)
    X = np.zeros((n, N_STATE))          # the core's state rows: x, y, vx, vy, ...
    X[:, 2] = 30.0                      # |v| 30 px/s from the EKF
    ds.spawn_speed[:] = 50.0            # px/s, the plane fit's speed at the spawn
    n_events = np.full(n, 100, np.int64)
    phis = [0.0, np.pi / 2, np.pi, -np.pi / 2]
    ys = [0.5, 0.5, 0.9, 0.9]           # the fourth makes two in a row above tau_y 0.6: promoted
    for k, (phi, yk) in enumerate(zip(phis, ys)):
        before = X[0, 2:4].copy()
        action = np.zeros(1, np.int64)
        promotion_kernel(np.array([0]), np.array([yk]), np.array([phi]), n_events, status, X, ds.conf, ds.n_conf,
                         ds.y_hat, ds.dir_set, ds.spawn_speed, ds.verified_at, B, 0.3, 0.6, sets, action)
        if k < sets:
            speed = max(float(np.hypot(*before)), 50.0)
            np.testing.assert_allclose(X[0, 2:4], [speed * np.cos(phi), speed * np.sin(phi)], atol=1e-9)
        else:
            np.testing.assert_array_equal(X[0, 2:4], before)
        assert action[0] == (PROMOTE if k == 3 else KEEP)
    assert bool(ds.dir_set[0]) == (sets > 0)


def test_seed_candidate_kernel_equals_blob_tracker_seed():
    """initiation.seed_candidate (the detector's one-call candidate seeding) leaves the state exactly as
    BlobTracker.seed(status=CANDIDATE) does: slot choice (FREE first, then LOST), every state array, the grid;
    -1 without a free or lost slot, -2 for an active id, -3 outside the sensor."""
    from tracker.blobs import BlobTracker
    from tracker.detector.initiation import seed_candidate
    from tracker.detector.pipeline import detector_blob_params
    from tracker.state import CANDIDATE, LOST

    p = detector_blob_params()
    a, b = (BlobTracker(width=320, height=240, params=p, capacity=4) for _ in range(2))
    rng = np.random.default_rng(5)
    for trk in (a, b):   # a used slot, then lost, with stale contents
        trk.seed(blob_id=1, target=3, t_us=100, x=50.0, y=60.0)
        trk.state.x[0, 2:] = rng.normal(size=trk.state.x.shape[1] - 2)
        trk.state.ring_w[0] = 1.5
        trk.remove(1)
    seeds = [(2, 1_000, 10.0, 20.0), (3, 2_000, 319.0, 0.0), (4, 3_000, 160.0, 239.0), (5, 4_000, 33.0, 44.0)]
    for bid, t, x, y in seeds:
        ia = a.seed(blob_id=bid, target=0, t_us=t, x=x, y=y, status=CANDIDATE)
        ib = seed_candidate(b.state, b.prm, bid, t, x, y, float(p.lambda_init), float(p.rate_init), 320, 240)
        assert ia == ib
    assert a.state.status[0] == CANDIDATE   # the LOST slot was reused last
    for name, ra, rb in zip(a.state._fields, a.state, b.state):
        assert np.array_equal(ra, rb), name
    assert seed_candidate(b.state, b.prm, 9, 5_000, 1.0, 1.0, 4.0, 2000.0, 320, 240) == -1
    b.state.status[3] = LOST   # a slot is available; blob 2 (slot 1) is still active
    assert seed_candidate(b.state, b.prm, 2, 5_000, 1.0, 1.0, 4.0, 2000.0, 320, 240) == -2
    assert seed_candidate(b.state, b.prm, 9, 5_000, 320.0, 1.0, 4.0, 2000.0, 320, 240) == -3


def test_near_blobs_kernel_equals_the_numpy_expression():
    """initiation.near_blobs gives NumPy's np.min((bx - ex) ** 2 + (by - ey) ** 2) < clear2 for the cells of one
    chunk of the evaluation order (others untouched), a NaN blob position included."""
    from tracker.detector.initiation import near_blobs

    rng = np.random.default_rng(11)
    ex = rng.integers(0, 1280, 200).astype(np.int32)
    ey = rng.integers(0, 720, 200).astype(np.int32)
    order = rng.permutation(200).astype(np.int64)
    for nb in (1, 3, 40):
        bx, by = rng.uniform(0, 1280, nb), rng.uniform(0, 720, nb)
        bx[: nb // 2] = ex[order[: nb // 2]] + rng.uniform(-5, 5, nb // 2)   # some cells close to a blob
        by[: nb // 2] = ey[order[: nb // 2]] + rng.uniform(-5, 5, nb // 2)
        if nb == 40:
            bx[7] = np.nan
        for k0 in (0, 150, 190):
            out = np.zeros(200, np.bool_)
            near_blobs(order, k0, k0 + 32, ex, ey, bx, by, 64.0, out)
            js = order[k0:k0 + 32]
            d2 = np.min((bx[None, :] - ex[js, None].astype(np.float64)) ** 2
                        + (by[None, :] - ey[js, None].astype(np.float64)) ** 2, axis=1)
            ref = np.zeros(200, np.bool_)
            ref[js] = d2 < 64.0
            assert np.array_equal(out, ref)
            assert nb != 3 or k0 != 0 or ref.any()   # the check is not vacuous (NaN: all False)


def test_valid_measurements_kernel_equals_the_numpy_expressions():
    """uav.valid_measurements (the MCC inputs of the VALID blobs) equals the NumPy expressions bit for bit."""
    from tracker.detector.uav import valid_measurements
    from tracker.state import CANDIDATE, LOST, VALID

    rng = np.random.default_rng(3)
    C = 50
    status = rng.choice(np.array([0, CANDIDATE, VALID, LOST], np.int8), C)
    X = rng.normal(0, 300, (C, 10))
    t_pred = rng.integers(10**6, 2 * 10**6, C)
    y_hat, c_score = rng.random(C), rng.random(C)
    t_b = 2_000_123
    valid, p, v, eta = valid_measurements(status, X, t_pred, y_hat, c_score, np.int64(t_b))
    ref = np.flatnonzero(status == VALID)
    dtp = (t_b - t_pred[ref]) * 1e-6
    assert ref.size > 5 and np.array_equal(valid, ref)
    assert np.array_equal(p, np.stack([X[ref, 0] + dtp * X[ref, 2], X[ref, 1] + dtp * X[ref, 3]], 1))
    assert np.array_equal(v, X[ref, 2:4]) and np.array_equal(eta, y_hat[ref] * c_score[ref])
    e = valid_measurements(np.zeros(4, np.int8), X[:4], t_pred[:4], y_hat[:4], c_score[:4], np.int64(t_b))
    assert [a.shape for a in e] == [(0,), (0, 2), (0, 2), (0,)]


@pytest.mark.parametrize("size,seed", [(3.0, 1), (3.0, 2), (4.0, 1), (4.0, 2)])
def test_a_3_to_4_px_drone_starts_a_candidate(size, seed):
    """A drone of 3-4 px keeps 1-2 FAST corners on its blurred SAE patch: the C_k rule alone (compactness trigger
    off) starts a candidate on it with the default n_min (1: two keypoints are enough), and never with n_min = 3
    (the start rule that lost the smallest drones, docs/detector.md); the compactness trigger, which needs no
    keypoints, starts it even with n_min = 3. The candidate follows the drone: at the end a live blob sits on
    it."""
    scene = toy_scene(seed=seed, duration_s=0.4, drones=1, clutter=0, width=320, height=240, size=size,
                      drone_rate=4000.0, noise_rate=20000.0)
    gt = scene.gt
    last = int(np.argmax(gt["t_us"]))
    c_only = {"compact_tau": 0.0, "compact_gate": 0.0}
    for n_min, extra, expect in ((DetectorConfig().n_min, c_only, True), (3, c_only, False), (3, {}, True)):
        det = Detector(width=scene.width, height=scene.height,
                       config=DetectorConfig(n_min=n_min, use_mt=False, **extra))
        det.process(scene.events)
        s = det.trk.state
        live = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
        on = np.hypot(s.x[live, 0] - gt["cx"][last], s.x[live, 1] - gt["cy"][last]) < 6.0
        assert (det.stats.candidates > 0) == expect and bool(on.any()) == expect, (n_min, extra, det.stats.candidates)


def test_background_density_is_estimated_at_control_steps_when_asked():
    """``bg_density=-1``: the core's background density (the EKF's background weight) follows the unassociated
    events, early-rejected ones included, at every control step; the default (0) leaves it at 0 (beta = 1)."""
    scene = toy_scene(seed=5, duration_s=0.5, drones=0, clutter=0, width=320, height=240, noise_rate=60_000.0)
    expect = 60_000.0 / (320 * 240)   # ev/px/s
    det = Detector(width=scene.width, height=scene.height, config=DetectorConfig(bg_density=-1.0, use_mt=False))
    det.process(scene.events)
    assert det.trk.prm[I_BG_DENSITY] == -1.0
    assert abs(det.trk.state.bg[0] - expect) < 0.15 * expect, det.trk.state.bg[0]
    det0 = Detector(width=scene.width, height=scene.height, config=DetectorConfig(use_mt=False))
    det0.process(scene.events)
    assert det0.trk.prm[I_BG_DENSITY] == 0.0 and det0.trk.state.bg[0] == 0.0
