"""The jitted kernels agree with their pure-Python versions (the same code run with NUMBA_DISABLE_JIT=1)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np

SCRIPT = textwrap.dedent("""
    import sys, numpy as np
    from tracker.blobs import BlobTracker
    from tracker.testing import GaussBlob, blob_scene
    blobs = [GaussBlob(x0=60, y0=60, vx=300, vy=0, s1=3, s2=2, theta=0.3, rate=20000, dx=0.7, target=1),
             GaussBlob(x0=160, y0=64, vx=-300, vy=0, s1=3, s2=3, rate=20000, target=2)]
    ev, _ = blob_scene(blobs, width=240, height=180, duration_us=300_000, noise_rate=2e4, seed=8)
    ev = ev.slice(0, 12000)
    trk = BlobTracker(width=240, height=180, capacity=2, params=__import__('tracker.params').params.BlobParams(
        q_vel_switch_events=300, ring_len=8))
    trk.seed(blob_id=1, target=1, t_us=0, x=60.0, y=60.0)
    trk.seed(blob_id=2, target=2, t_us=1000, x=160.0, y=64.0)
    trk.seed(blob_id=3, target=1, t_us=0, x=230.0, y=170.0, end_us=50_000, status=1)
    r1 = trk.step(ev.slice(0, 5000)); r2 = trk.step(ev.slice(5000, ev.size))
    out = {f: np.concatenate([getattr(r1, f), getattr(r2, f)]) for f in ("assign", "label", "target")}
    out.update({"state_" + k: v for k, v in zip(trk.state._fields, trk.state)})
    out.update({"smp_" + k: v for k, v in trk.samples().items()})
    np.savez(sys.argv[1], **out)
""")


def _run(path, disable: bool):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable else "0")
    subprocess.run([sys.executable, "-c", SCRIPT, str(path)], check=True, env=env, timeout=300)
    return np.load(path)


def test_jit_equals_pure_python(tmp_path):
    jit = _run(tmp_path / "jit.npz", False)
    py = _run(tmp_path / "py.npz", True)
    assert set(jit.files) == set(py.files)
    for k in ("assign", "label", "target", "smp_blob_id", "smp_t_us", "smp_status", "state_status",
              "state_reason", "state_n_events", "state_n_ambiguous", "state_cell", "state_head"):
        assert np.array_equal(jit[k], py[k]), k
    for k in jit.files:
        np.testing.assert_allclose(jit[k].astype(float), py[k].astype(float), rtol=1e-9, atol=1e-9, err_msg=k)
    a = jit["assign"]
    assert (a == 1).sum() > 1000 and (a == 2).sum() > 1000 and (a == -1).sum() > 100 and (a == -2).sum() > 100
    assert (a == 3).sum() > 0  # the candidate (Euclidean gate) took some
    assert jit["state_reason"][2] == 4  # blob 3 ended
