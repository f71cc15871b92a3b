"""Checkpoints and determinism: resume is bit-identical, chunking does not matter, npz round trip."""

from __future__ import annotations

import numpy as np

from tracker.blobs import BlobTracker
from tracker.checkpoint import load_checkpoint, save_checkpoint
from tracker.params import BlobParams
from tracker.testing import GaussBlob, blob_scene, drone_blobs


def _scene():
    blobs = drone_blobs(x0=100, y0=100, vx=250, vy=80, target=1) + [
        GaussBlob(x0=600, y0=300, vx=-300, vy=0, s1=4, s2=2, rate=6000, target=2)]
    return blob_scene(blobs, width=800, height=600, duration_us=600_000, noise_rate=1e5, seed=11)


def _tracker():
    trk = BlobTracker(width=800, height=600, params=BlobParams(), capacity=2)
    for k, (x, y) in enumerate(((94, 94), (106, 94), (94, 106), (106, 106))):
        trk.seed(blob_id=k + 1, target=1, t_us=0, x=float(x), y=float(y), l1=3.0, l2=3.0)
    trk.seed(blob_id=9, target=2, t_us=0, x=600.0, y=300.0)
    return trk


def _run(trk, ev, cuts):
    outs = [trk.step(ev.slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:])]
    return tuple(np.concatenate([getattr(o, f) for o in outs]) for f in ("assign", "label", "target"))


def test_resume_from_checkpoint_is_bit_identical(tmp_path):
    ev, _ = _scene()
    n = ev.size
    ref_trk = _tracker()
    ref = _run(ref_trk, ev, [0, n])
    k = (2 * n) // 5 + 7  # mid-chunk, mid-millisecond
    trk = _tracker()
    first = _run(trk, ev, [0, n // 5, k])
    cp = trk.checkpoint()
    save_checkpoint(tmp_path / "cp.npz", cp)
    _run(trk, ev, [k, n])  # carry on, then go back
    trk.restore(cp)
    second = _run(trk, ev, [k, (3 * n) // 4, n])
    for a, b, r in zip(first, second, ref):
        assert np.array_equal(np.concatenate([a, b]), r)
    for a, b in zip(trk.state, ref_trk.state):
        assert np.array_equal(a, b)
    s_ref, s = ref_trk.samples(), trk.samples()
    for key in s_ref:
        assert np.array_equal(s[key], s_ref[key]), key
    # a fresh tracker from the saved file continues identically too
    fresh = BlobTracker.from_checkpoint(load_checkpoint(tmp_path / "cp.npz"), BlobParams())
    third = _run(fresh, ev, [k, n])
    for b, r in zip(third, ref):
        assert np.array_equal(b, r[k:])
    tail = s_ref["t_us"] > ev.t[k - 1]
    assert np.array_equal(fresh.samples()["x"], s_ref["x"][tail])


def test_labels_do_not_depend_on_chunking():
    ev, _ = _scene()
    a = _run(_tracker(), ev, [0, ev.size])
    rng = np.random.default_rng(0)
    cuts = [0] + sorted(rng.choice(np.arange(1, ev.size), 40, replace=False).tolist()) + [ev.size]
    b = _run(_tracker(), ev, cuts)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert a[1].sum() > 1000
