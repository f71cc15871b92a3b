"""Training data of the verifier: ground truth from labels, direction-preserving augmentation, balanced patches."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dataset.errors import EsuavError
from tracker.detector.config import DetectorConfig
from tracker.detector.toyscene import toy_scene
from tracker.detector.train import augment, collect_patches, gt_from_labels, train_verifier, zoom_patches
from tracker.detector.verifier import render_patch


def test_gt_from_labels_is_the_per_bin_centroid_of_each_target():
    t = np.array([100, 200, 300, 400, 6000, 6100, 6200, 150, 250, 350], np.int64)
    x = np.array([10, 12, 14, 9, 50, 52, 54, 100, 101, 102], np.uint16)
    y = np.array([5, 5, 6, 9, 7, 7, 7, 30, 31, 32], np.uint16)
    tg = np.array([1, 1, 1, 0, 1, 1, 1, 2, 2, 2], np.int32)
    g = gt_from_labels(t, x, y, tg, bin_us=5000)
    rows = {(int(a), int(b)): (c, d) for a, b, c, d in zip(g["t_us"], g["target"], g["cx"], g["cy"])}
    assert rows[(2500, 1)] == (pytest.approx(12.0), pytest.approx(16 / 3))
    assert rows[(7500, 1)] == (pytest.approx(52.0), pytest.approx(7.0))
    assert rows[(2500, 2)] == (pytest.approx(101.0), pytest.approx(31.0))
    assert len(rows) == 3  # the background event (target 0) is not a target


def _trail_direction(p):
    """Direction from the old (dim) end of a decayed trail to its bright head, rad (x right, y down)."""
    ys, xs = np.nonzero(np.abs(p) > 0)
    w = np.abs(p[ys, xs])
    head = np.array([xs[w > 0.8].mean(), ys[w > 0.8].mean()])
    tail = np.array([xs[w < 0.3].mean(), ys[w < 0.3].mean()])
    d = head - tail
    return np.arctan2(d[1], d[0])


@pytest.mark.parametrize("seed", range(6))
def test_augmentation_transforms_the_direction_label_with_the_patch(seed):
    phi = 0.7
    n = 40
    tt = np.arange(n, dtype=np.int64) * 500
    rx = (64 + np.cos(phi) * (tt - tt[-1]) * 1e-3).astype(np.float32)  # 1 px per ms, head at the centre
    ry = (64 + np.sin(phi) * (tt - tt[-1]) * 1e-3).astype(np.float32)
    p = np.zeros((128, 128), np.float32)
    render_patch(rx, ry, tt, np.ones(n, np.float32), n, 64.0, 64.0, int(tt[-1]), 5000.0, p)
    assert _trail_direction(p) == pytest.approx(phi, abs=0.1)
    q, phi2 = augment(p[None], np.array([phi]), np.random.default_rng(seed))
    err = np.angle(np.exp(1j * (_trail_direction(q[0]) - phi2[0])))
    assert abs(err) < 0.1


def test_patches_are_balanced_and_labelled_from_ground_truth_and_training_lowers_the_loss():
    sc = toy_scene(seed=21, duration_s=1.0, drones=3, clutter=3, width=480, height=320)
    chunks = [sc.events.slice(s, s + 50_000) for s in range(0, sc.events.size, 50_000)]
    P, y, phi = collect_patches(chunks, sc.width, sc.height, sc.gt, max_per_class=200)
    assert P.shape[1:] == (128, 128) and P.dtype == np.float16
    assert y.sum() == (1 - y).sum() > 10
    assert np.all(np.isfinite(phi)) and np.all(np.abs(phi[y > 0]) <= np.pi)
    losses = []
    train_verifier(P.astype(np.float32), y, phi, epochs=3, batch=32, log=losses.append)
    first, last = (float(m.split("loss ")[1].split(",")[0]) for m in (losses[0], losses[-1]))
    assert last < first


def test_neg_ratio_keeps_more_clutter_patches_and_ratio_one_is_the_balanced_set():
    sc = toy_scene(seed=21, duration_s=1.0, drones=3, clutter=3, width=480, height=320)
    chunks = [sc.events.slice(s, s + 50_000) for s in range(0, sc.events.size, 50_000)]
    P1, y1, _ = collect_patches(chunks, sc.width, sc.height, sc.gt, max_per_class=200)
    P1b, y1b, _ = collect_patches(chunks, sc.width, sc.height, sc.gt, max_per_class=200, neg_ratio=1.0)
    assert np.array_equal(P1, P1b) and np.array_equal(y1, y1b)
    P2, y2, _ = collect_patches(chunks, sc.width, sc.height, sc.gt, max_per_class=200, neg_ratio=2.0)
    n_pos, n_neg = int(y2.sum()), int((1 - y2).sum())
    assert n_pos == int(y1.sum())
    assert n_pos < n_neg <= 2 * n_pos


def _moments(p):
    """(weighted mean offset from the patch centre, weighted rms radius), px."""
    ys, xs = np.nonzero(p)
    w = np.abs(p[ys, xs])
    c = p.shape[-1] / 2 - 0.5
    mx, my = np.average(xs - c, weights=w), np.average(ys - c, weights=w)
    return np.array([mx, my]), float(np.sqrt(np.average((xs - c - mx) ** 2 + (ys - c - my) ** 2, weights=w)))


@pytest.mark.parametrize("s", [0.5, 0.7, 1.0, 1.6, 2.0])
def test_zoom_scales_the_drone_about_the_centre(s):
    """A sparse ring of events 8 px around a point 10 px right of the centre: after a zoom by s the ring's
    radius and its offset are s times theirs (within a pixel), and the patch is normalised to max |I| = 1."""
    p = np.zeros((1, 128, 128), np.float32)
    a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    p[0, np.round(64 + 8 * np.sin(a)).astype(int), np.round(74 + 8 * np.cos(a)).astype(int)] = np.linspace(0.2, 0.9, 48)
    (m0, r0), out = _moments(p[0]), zoom_patches(p, np.array([s]))
    m1, r1 = _moments(out[0])
    assert abs(np.abs(out).max() - 1.0) < 1e-6
    assert r1 == pytest.approx(s * r0, abs=1.0)
    assert np.allclose(m1, s * m0, atol=1.0)


@pytest.mark.parametrize("seed", range(4))
def test_zoom_and_polarity_augmentation_keep_the_direction_label(seed):
    phi = -2.0
    n = 40
    tt = np.arange(n, dtype=np.int64) * 500
    rx = (64 + np.cos(phi) * (tt - tt[-1]) * 1e-3).astype(np.float32)
    ry = (64 + np.sin(phi) * (tt - tt[-1]) * 1e-3).astype(np.float32)
    p = np.zeros((128, 128), np.float32)
    render_patch(rx, ry, tt, np.ones(n, np.float32), n, 64.0, 64.0, int(tt[-1]), 5000.0, p)
    q, phi2 = augment(p[None], np.array([phi]), np.random.default_rng(seed), scale=(0.6, 1.8), polarity=True)
    assert np.abs(q).max() == pytest.approx(1.0)
    err = np.angle(np.exp(1j * (_trail_direction(np.abs(q[0])) - phi2[0])))
    assert abs(err) < 0.15


@pytest.mark.parametrize("lo_hi", [("2", "1"), ("0", "1"), ("1", "nan")])
def test_train_verifier_rejects_an_impossible_zoom_range(tmp_path, lo_hi):
    out = tmp_path / "w.pt"
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "train-verifier", str(tmp_path / "missing.h5"),
                        "--out", str(out), "--scale-aug", *lo_hi], capture_output=True, text=True)
    assert r.returncode == 2 and "--scale-aug" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() and not out.with_suffix(".npz").exists()


@pytest.mark.parametrize("option,value", [("--width", "0"), ("--width", "65"), ("--members", "0"),
                                          ("--members", "17")])
def test_train_verifier_rejects_an_impossible_width_or_member_count(tmp_path, option, value):
    out = tmp_path / "w.pt"
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "train-verifier", str(tmp_path / "missing.h5"),
                        "--out", str(out), option, value], capture_output=True, text=True)
    assert r.returncode == 2 and option in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() and not out.with_suffix(".npz").exists()


def test_width_reaches_the_trained_network_and_its_arrays():
    from tracker.detector.verifier_forward import ArrayVerifierNet, forward_dense
    from tracker.detector.verifier_net import export_arrays

    rng = np.random.default_rng(3)
    P = (rng.random((16, 128, 128)) < 0.01).astype(np.float32)
    net = train_verifier(P, np.r_[np.ones(8), np.zeros(8)].astype(np.float32), np.zeros(16, np.float32),
                         epochs=1, width=4, log=lambda m: None)
    arrays = export_arrays(net)
    assert arrays.stem_b.size == 4 and arrays.head_w.shape == (3, 16)
    np.testing.assert_allclose(ArrayVerifierNet(arrays)(P), forward_dense(arrays, P), atol=1e-4)


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory):
    from dataset.synth import write_scene

    path = tmp_path_factory.mktemp("ens") / "scene.h5"
    write_scene(path, seed=7, duration_s=0.8, drones=3, width=480, height=320, drone_span_px=(20.0, 36.0))
    return path


def test_an_ensemble_trains_each_member_as_the_single_run_of_its_seed(small_scene, tmp_path):
    from tracker.detector.train import train_from_files
    from tracker.detector.verifier import Verifier
    from tracker.detector.verifier_forward import forward_dense, load_arrays, load_members

    kw = dict(epochs=1, max_per_class=40, width=2, log=lambda m: None)
    meta = train_from_files([str(small_scene)], tmp_path / "ens.pt", seed=3, members=2, **kw)
    assert meta["members"] == 2 and meta["member_seeds"] == [3, 4]
    single = [load_arrays(train_from_files([str(small_scene)], tmp_path / f"s{s}.npz", seed=s, **kw)["npz"])[0]
              for s in (3, 4)]
    members, _ = load_members(tmp_path / "ens.npz")
    assert len(members) == 2
    for m, s in zip(members, single):
        for a, b in zip(m[:2] + m[3:], s[:2] + s[3:]):
            np.testing.assert_array_equal(a, b)
        for ba, bb in zip(m.blocks, s.blocks):
            for a, b in zip(ba, bb):
                np.testing.assert_array_equal(a, b)
    # the verifier scores with the members' mean logits, from the .npz and from the .pt alike
    rng = np.random.default_rng(4)
    P = (rng.random((5, 128, 128)) < 0.01).astype(np.float32) * rng.uniform(-1, 1, (5, 128, 128)).astype(np.float32)
    mean = (forward_dense(single[0], P) + forward_dense(single[1], P)) / 2
    for path in (tmp_path / "ens.npz", tmp_path / "ens.pt"):
        v = Verifier(path)
        y, phi = v(P)
        np.testing.assert_allclose(y, 1 / (1 + np.exp(-mean[:, 0])), atol=1e-6)
        np.testing.assert_allclose(phi, np.arctan2(mean[:, 2], mean[:, 1]), atol=1e-4)
    with pytest.raises(EsuavError, match="ensemble of 2"):
        load_arrays(tmp_path / "ens.npz")


def test_distillation_follows_the_teacher_not_the_labels():
    import torch

    from tracker.detector.verifier_net import VerifierNet

    rng = np.random.default_rng(5)
    P = (rng.random((32, 32, 32)) < 0.05).astype(np.float32)   # small patches: the network is fully convolutional
    y = np.r_[np.ones(16), np.zeros(16)].astype(np.float32)
    teacher = VerifierNet(width=2)
    with torch.no_grad():   # a teacher sure that every patch is a UAV: sigmoid(4) = 0.98
        teacher.head.weight.zero_()
        teacher.head.bias.copy_(torch.tensor([4.0, 1.0, 0.0]))
    kw = dict(epochs=25, lr=1e-2, batch=16, width=2, log=lambda m: None)
    taught = train_verifier(P, y, np.zeros(32, np.float32), teacher=[teacher], **kw)
    plain = train_verifier(P, y, np.zeros(32, np.float32), **kw)
    with torch.no_grad():
        p_taught, p_plain = (torch.sigmoid(n(torch.from_numpy(P)[:, None])[:, 0]).numpy() for n in (taught, plain))
    assert p_taught.mean() > 0.8            # the teacher's probabilities, not the balanced labels
    assert 0.2 < p_plain.mean() < 0.8


def test_patch_sets_train_on_the_union_of_the_seeds_sets(small_scene, tmp_path):
    from tracker.detector.train import train_from_files

    kw = dict(epochs=1, max_per_class=40, width=2, log=lambda m: None)
    n = [train_from_files([str(small_scene)], tmp_path / f"s{s}.pt", seed=s, **kw)["n_patches"] for s in (3, 4)]
    meta = train_from_files([str(small_scene)], tmp_path / "u.pt", seed=3, patch_sets=2, **kw)
    assert meta["n_patches"] == sum(n) and meta["patch_sets"] == 2


@pytest.mark.parametrize("args", [["--teacher", "t.npz"], ["--teacher", "absent.pt"], ["--patch-sets", "0"]])
def test_train_verifier_rejects_a_bad_teacher_or_patch_set_count(tmp_path, args):
    (tmp_path / "t.npz").write_bytes(b"x")
    out = tmp_path / "w.pt"
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "train-verifier", str(tmp_path / "missing.h5"),
                        "--out", str(out), *[str(tmp_path / a) if a.endswith((".pt", ".npz")) else a for a in args]],
                       capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert args[0] in r.stderr or "absent.pt" in r.stderr
    assert not out.exists() and not out.with_suffix(".npz").exists()


def test_patches_are_collected_with_the_c_rule_unless_told_and_the_change_is_recorded(small_scene, tmp_path):
    """The default collection is the detector's defaults with COLLECT_CHANGES (the C_k trigger alone): the same
    patches as an explicit configuration of those; ``collect_changes`` reaches the collection (other candidates,
    other patches) and the weights' metadata."""
    from tracker.detector.train import COLLECT_CHANGES, patches_from_file, train_from_files

    assert COLLECT_CHANGES == {"compact_tau": 0.0, "compact_gate": 0.0}
    kw = dict(max_per_class=60, seed=2)
    default = patches_from_file(small_scene, **kw)
    explicit = patches_from_file(small_scene, config=DetectorConfig(**COLLECT_CHANGES), **kw)
    compact = patches_from_file(small_scene, config=DetectorConfig(), **kw)
    for a, b in zip(default, explicit):
        np.testing.assert_array_equal(a, b)
    assert default[0].shape != compact[0].shape or not np.array_equal(default[0], compact[0])
    meta = train_from_files([str(small_scene)], tmp_path / "c.pt", epochs=1, max_per_class=40, width=2,
                            collect_changes={"compact_tau": 0.25}, log=lambda m: None)
    assert meta["collect_changes"] == {"compact_tau": 0.25, "compact_gate": 0.0}
    assert "collect_changes" not in train_from_files([str(small_scene)], tmp_path / "d.pt", epochs=1,
                                                     max_per_class=40, width=2, log=lambda m: None)


@pytest.mark.parametrize("value", ["nofield=1", "compact_tau=abc"])
def test_train_verifier_rejects_a_bad_collect_set(tmp_path, value):
    out = tmp_path / "w.pt"
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "train-verifier", str(tmp_path / "missing.h5"),
                        "--out", str(out), "--collect-set", value], capture_output=True, text=True)
    assert r.returncode == 2 and "--collect-set" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists() and not out.with_suffix(".npz").exists()
