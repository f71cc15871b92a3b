"""The simulated annotator of annotator/effort.py: failing bins by the policy's rules, and a whole policy run on a
small scene where the UAV layer saves the re-seed that plain trackers need."""

from __future__ import annotations

import numpy as np

from annotator.effort import EffortPolicy, SimulatedAnnotator, bin_counts, failing_bins
from tracker.params import BlobParams
from tracker.testing import GaussBlob, blob_scene
from tracker.uav.options import UavOptions
from tracker.uav.tracker import make_tracker


def test_failing_bins_follow_the_policy():
    # drone 1 over 4 bins of 50 ms; labels: bin 0 good, bin 1 recall 0.4, bin 2 precision 0.4, bin 3 few events
    t, gt, lab = [], [], []
    def add(b, n, g, l):
        t.extend([b * 50_000 + 10 + k for k in range(n)]); gt.extend([g] * n); lab.extend([l] * n)
    add(0, 30, 1, 1)
    add(1, 12, 1, 1); add(1, 18, 1, 0)
    add(2, 20, 1, 1); add(2, 30, 0, 1)
    add(3, 10, 1, 0)
    c = bin_counts(np.array(gt), np.array(t), np.array(lab), [1], t0_us=0, n_bins=4)[1]
    assert c["n_drone"].tolist() == [30, 30, 20, 10] and c["n_hit"].tolist() == [30, 12, 20, 0]
    assert c["n_uav"].tolist() == [30, 12, 50, 0]
    fail, vis = failing_bins(c, EffortPolicy())
    assert vis.tolist() == [True, True, True, False]
    assert fail.tolist() == [False, True, True, False]


def _fade_scene():
    W, H = 320, 240
    blobs = [GaussBlob(x0=60, y0=120, vx=80, vy=0, s1=2.5, s2=2.5, rate=8000, t1_us=700_000, target=1),
             GaussBlob(x0=60 + 80 * 0.7 + 10, y0=108, vx=-40, vy=10, s1=2.5, s2=2.5, rate=8000, t0_us=850_000,
                       target=1)]
    ev, src = blob_scene(blobs, width=W, height=H, duration_us=1_500_000, noise_rate=5e3, seed=9)
    gt = (src >= 0).astype(np.int32)
    # a per-millisecond truth table as dataset.synth writes it
    ms = np.arange(0, 1_500_000, 1000)
    b = np.where(ms < 700_000, 0, 1)
    cx = np.where(b == 0, 60 + 80 * ms * 1e-6, blobs[1].centre(ms)[0])
    cy = np.where(b == 0, 120.0, blobs[1].centre(ms)[1])
    n = np.bincount(ev.t[gt > 0] // 1000, minlength=ms.size)[:ms.size]
    gd = {"t_us": ms, "target": np.ones(ms.size, np.int32), "cx": cx, "cy": cy, "n_events": n}
    return ev, gt, gd, W, H


def test_policy_run_counts_the_reseed_that_the_uav_layer_saves():
    ev, gt, gd, W, H = _fade_scene()
    out = {}
    for on in (False, True):
        uavs = {1: UavOptions(enabled=on)}
        sa = SimulatedAnnotator(ev, gt, gd, width=W, height=H, rng_seed=1,
                                make_tracker=lambda d: make_tracker(width=W, height=H, params=BlobParams(),
                                                                    direction=d, uavs=uavs))
        out[on] = sa.run()
    plain, uav = out[False], out[True]
    assert [c.kind for c in plain.clicks][:2] == ["seed", "reseed"]
    assert 850_000 <= plain.clicks[1].t_us < 900_000  # the first bin after the drone is back
    assert uav.corrections == 0 and plain.corrections >= 1
    assert uav.iou > 0.9 and plain.iou > 0.9  # the click fixed the plain labels
    assert abs(plain.visible_s - uav.visible_s) < 1e-9 and 1.2 < uav.visible_s < 1.5
