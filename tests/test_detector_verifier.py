"""Verifier: the paper's loss, the decayed local-frame patch, weights round trip, FLOP count."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dataset.errors import EsuavError
from tracker.detector.verifier import DEFAULT_WEIGHTS, Verifier, render_patch
from tracker.detector.verifier_forward import (ArrayVerifierNet, forward_dense, load_arrays, load_members,
                                               save_arrays)
from tracker.detector.verifier_net import (DEFAULT_TORCH_WEIGHTS, VerifierNet, export_arrays, flops_per_patch,
                                           load_weight_members, load_weights, save_weights, verifier_loss)


def test_loss_is_bce_plus_direction_term_on_positives_only():
    out = torch.tensor([[2.0, 1.0, 1.0], [-1.0, 0.0, 3.0], [0.5, -2.0, 0.0]])
    y = torch.tensor([1.0, 0.0, 1.0])
    phi = torch.tensor([0.0, 1.0, np.pi / 2])
    got = float(verifier_loss(out, y, phi, lambda_dir=0.7))
    p = 1 / (1 + np.exp(-np.array([2.0, -1.0, 0.5])))
    bce = -np.mean([np.log(p[0]), np.log(1 - p[1]), np.log(p[2])])
    ang_hat = np.array([np.arctan2(1, 1), np.arctan2(3, 0), np.arctan2(0, -2)])
    dir_term = np.mean(np.array([1, 0, 1]) * (1 - np.cos(ang_hat - phi.numpy())))
    assert got == pytest.approx(bce + 0.7 * dir_term, rel=1e-5)
    # a perfect direction on a confident positive costs (almost) nothing in the direction term
    perfect = verifier_loss(torch.tensor([[20.0, 1.0, 0.0]]), torch.tensor([1.0]), torch.tensor([0.0]))
    assert float(perfect) < 1e-5


def test_patch_is_decayed_signed_sum_in_local_frame_normalised():
    rx = np.array([100.0, 100.0, 103.0, 30.0], np.float32)
    ry = np.array([50.0, 50.0, 48.0, 50.0], np.float32)
    rt = np.array([1000, 2000, 3000, 3000], np.int64)
    rs = np.array([1.0, 1.0, -1.0, 1.0], np.float32)
    out = np.zeros((128, 128), np.float32)
    inside = render_patch(rx, ry, rt, rs, 4, 101.0, 50.0, 3000, 1000.0, out)
    assert inside == 3  # (30, 50) is 71 px left of the centre: outside the 128 px patch
    ref = np.zeros((128, 128))
    ref[64, 63] = np.exp(-2.0) + np.exp(-1.0)  # (100, 50) -> column 100 - 101 + 64
    ref[62, 66] = -1.0
    ref /= np.abs(ref).max()
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-7)


def test_patch_into_a_used_buffer_equals_a_numpy_accumulation():
    """Random rings (tight, wide, partly outside the patch, empty) rendered into a buffer full of old values: every
    pixel equals np.add.at of the decayed polarities, normalised by max|I| (0 everywhere without events)."""
    rng = np.random.default_rng(12)
    out = np.zeros((128, 128), np.float32)
    for spread, n in ((2.0, 300), (40.0, 512), (120.0, 200), (5.0, 0), (5.0, 1)):
        out[:] = rng.normal(0, 5, out.shape)
        cx, cy = rng.uniform(100, 500, 2)
        rx = (cx + rng.normal(0, spread, 512)).astype(np.float32)
        ry = (cy + rng.normal(0, spread, 512)).astype(np.float32)
        rt = rng.integers(0, 50_000, 512).astype(np.int64)
        rs = rng.choice([-1.0, 1.0], 512).astype(np.float32)
        inside = render_patch(rx, ry, rt, rs, n, float(cx), float(cy), 50_000, 20_000.0, out)
        u = np.floor(rx[:n].astype(np.float64) - cx + 0.5).astype(int) + 64
        v = np.floor(ry[:n].astype(np.float64) - cy + 0.5).astype(int) + 64
        ok = (u >= 0) & (u < 128) & (v >= 0) & (v < 128)
        ref = np.zeros((128, 128))
        np.add.at(ref, (v[ok], u[ok]), rs[:n][ok] * np.exp(-(50_000 - rt[:n][ok]) / 20_000.0))
        if ok.any():
            ref /= np.abs(ref).max()
        assert inside == int(ok.sum())
        np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-6)


def test_weights_round_trip_and_bad_file(tmp_path):
    torch.manual_seed(0)
    net = VerifierNet()
    path = tmp_path / "v.pt"
    save_weights(net, path, note="x")
    net2, meta = load_weights(path)
    assert meta == {"note": "x"}
    x = torch.randn(2, 1, 128, 128)
    net.eval()
    with torch.no_grad():
        np.testing.assert_allclose(net(x).numpy(), net2.eval()(x).numpy(), rtol=1e-6)
    v = Verifier(path)
    y, phi = v(np.zeros((3, 128, 128), np.float32))
    assert y.shape == (3,) and np.all((y >= 0) & (y <= 1)) and np.all(np.abs(phi) <= np.pi)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(EsuavError, match="bad.pt"):
        load_weights(bad)
    with pytest.raises(EsuavError, match="no such"):
        load_weights(tmp_path / "missing.pt")


def test_flop_counter_matches_layer_by_layer_count():
    net = VerifierNet(width=8)
    expected = 0
    size = {"stem": 64}
    # stem: 1 -> 8, 3x3, output 64x64
    expected += 2 * 8 * 64 * 64 * 1 * 9
    cin, hw = 8, 64
    for cout in (16, 32, 32):
        hw //= 2
        expected += 2 * cout * hw * hw * cin * 9      # conv1 (stride 2)
        expected += 2 * cout * hw * hw * cout * 9     # conv2
        expected += 2 * cout * hw * hw * cin          # 1x1 shortcut
        cin = cout
    expected += 2 * 32 * 3                            # head
    assert size and flops_per_patch(net) == expected


def test_packaged_default_weights_load_are_small_and_the_arrays_are_the_torch_network():
    assert DEFAULT_TORCH_WEIGHTS.exists() and DEFAULT_TORCH_WEIGHTS.stat().st_size < 2 * 1024 * 1024
    assert DEFAULT_WEIGHTS.exists() and DEFAULT_WEIGHTS.stat().st_size < 2 * 1024 * 1024
    nets, meta = load_weight_members(DEFAULT_TORCH_WEIGHTS)
    members, meta_np = load_members(DEFAULT_WEIGHTS)
    assert meta.get("n_patches", 0) > 0 and meta_np == meta
    assert len(nets) == len(members) == meta.get("members", 1)
    for net, arrays in zip(nets, members):
        fresh = export_arrays(net.eval())   # the shipped .npz is exactly the shipped .pt, folded
        for a, b in zip(_leaves(fresh), _leaves(arrays)):
            np.testing.assert_array_equal(a, b)


def _leaves(arrays):
    out = [arrays.stem_w, arrays.stem_b, arrays.head_w, arrays.head_b]
    for blk in arrays.blocks:
        out += [blk.w1, blk.b1, blk.w2, blk.b2, blk.ws, blk.bs, np.array(blk.stride)]
    return out


def test_arrays_file_round_trip_and_bad_files(tmp_path):
    torch.manual_seed(3)
    arrays = export_arrays(VerifierNet().eval())
    path = tmp_path / "v.npz"
    save_arrays(arrays, path, note="x", files=["a.h5"])
    back, meta = load_arrays(path)
    assert meta == {"note": "x", "files": ["a.h5"]}
    for a, b in zip(_leaves(arrays), _leaves(back)):
        np.testing.assert_array_equal(a, b)
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(EsuavError, match="junk.npz"):
        load_arrays(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(EsuavError, match="not a verifier arrays file"):
        load_arrays(tmp_path / "other.npz")
    d = dict(np.load(path))
    d["block1_w2"] = d["block1_w2"][:, :, :3]
    np.savez(tmp_path / "shape.npz", **d)
    with pytest.raises(EsuavError, match="inconsistent shapes"):
        load_arrays(tmp_path / "shape.npz")
    with pytest.raises(EsuavError, match="no such"):
        load_arrays(tmp_path / "missing.npz")
    # an ensemble: every member back in order; a member count the file does not hold is a bad file
    torch.manual_seed(4)
    second = export_arrays(VerifierNet(width=4).eval())
    save_arrays([arrays, second], tmp_path / "ens.npz", note="y")
    members, meta = load_members(tmp_path / "ens.npz")
    assert len(members) == 2 and meta == {"note": "y"}
    for m, ref in zip(members, (arrays, second)):
        for a, b in zip(_leaves(m), _leaves(ref)):
            np.testing.assert_array_equal(a, b)
    for n in (3, 1000):
        d = dict(np.load(tmp_path / "ens.npz"))
        d["n_members"] = np.array(n)
        np.savez(tmp_path / "count.npz", **d)
        with pytest.raises(EsuavError, match="not a verifier arrays file"):
            load_members(tmp_path / "count.npz")


def _event_patches(rng, n, spread):
    """Event-patch-like inputs: ~200 signed pixels in [-1, 1] around a centre (``spread`` px), one at a border."""
    p = np.zeros((n, 128, 128), np.float32)
    for b in range(n):
        c = rng.integers(20, 108, 2)
        xy = np.clip(np.round(c + rng.normal(0, spread, (200, 2))), 0, 127).astype(int)
        p[b, xy[:, 0], xy[:, 1]] = rng.uniform(-1, 1, 200)
    p[0, 0, 5] = p[0, 127, 127] = 0.5   # the zero padding next to marked pixels
    return p


def test_numba_forward_equals_the_torch_network():
    torch.manual_seed(1)
    net = VerifierNet()
    # non-trivial batch-norm statistics, as after training (fresh ones would make the folding an identity)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.3, 0.3)
    with pytest.raises(ValueError, match="eval"):
        export_arrays(VerifierNet().train())
    net.eval()
    arrays = export_arrays(net)
    fast = ArrayVerifierNet(arrays)
    rng = np.random.default_rng(2)
    cases = (_event_patches(rng, 6, 8.0), _event_patches(rng, 3, 40.0),
             rng.uniform(-1, 1, (2, 128, 128)).astype(np.float32), np.zeros((2, 128, 128), np.float32))
    for x in cases:
        with torch.inference_mode():
            ref = net(torch.from_numpy(x[:, None])).numpy().astype(np.float64)
        got = fast(x)
        assert got.shape == ref.shape
        assert np.max(np.abs(got - ref)) < 1e-5
        # and the dense float64 reference (every pixel of every map) agrees with both
        assert np.max(np.abs(forward_dense(arrays, x) - ref)) < 1e-5
    # the packaged weights, through the Verifier wrapper (no torch inside it): the mean of its torch networks
    v = Verifier()
    tnets, _ = load_weight_members(DEFAULT_TORCH_WEIGHTS)
    x = cases[0]
    with torch.inference_mode():
        logit = sum(t(torch.from_numpy(x[:, None])).numpy().astype(np.float64) for t in tnets) / len(tnets)
    y, phi = v(x)
    assert np.max(np.abs(v.net(x) - logit)) < 1e-5
    np.testing.assert_allclose(y, 1 / (1 + np.exp(-logit[:, 0])), atol=1e-5)
    np.testing.assert_allclose(phi, np.arctan2(logit[:, 2], logit[:, 1]), atol=1e-5)
    assert v.n_patches == x.shape[0]


def test_numba_forward_of_a_patch_does_not_depend_on_the_patches_before_it():
    # the maps keep only the pixels that differ from the empty patch's and are cleared by bounding box, so a
    # patch scored after a dense one, a border one or an empty one must give what it gives alone
    arrays = load_members(DEFAULT_WEIGHTS)[0][0]
    rng = np.random.default_rng(5)
    small = _event_patches(rng, 3, 4.0)
    dense = rng.uniform(-1, 1, (1, 128, 128)).astype(np.float32)
    corner = np.zeros((1, 128, 128), np.float32)
    corner[0, 127, 0] = corner[0, 0, 127] = 1.0
    alone = np.concatenate([ArrayVerifierNet(arrays)(small[i:i + 1]) for i in range(3)])
    net = ArrayVerifierNet(arrays)
    for before in (dense, corner, np.zeros_like(corner), small[::-1]):
        got = net(np.concatenate([before, small]))[before.shape[0]:]
        np.testing.assert_array_equal(got, alone)
    np.testing.assert_allclose(alone, forward_dense(arrays, small), atol=1e-5)


def test_detect_runs_without_importing_torch(tmp_path):
    import subprocess
    import sys

    from dataset.synth import write_scene

    scene = tmp_path / "s.h5"
    write_scene(str(scene), seed=5, duration_s=0.3, drones=1)
    code = ("import sys; from dataset.cli import main; rc = main(['detect', sys.argv[1], '--out', sys.argv[2]]); "
            "print('TORCH' if 'torch' in sys.modules else 'NO-TORCH'); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, str(scene), str(tmp_path / "p.h5")], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "NO-TORCH"
