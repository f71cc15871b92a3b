"""Lifecycle of seeded blobs: exact end time, out of frame, inactivity, degenerate shape; backward runs."""

from __future__ import annotations

import numpy as np

from tracker.blobs import BlobTracker
from tracker.params import BlobParams
from tracker.testing import GaussBlob, blob_scene


def test_end_time_is_exact():
    ev, _ = blob_scene([GaussBlob(x0=300, y0=300, vx=50, s1=3, s2=3, rate=20000)], duration_us=500_000,
                       noise_rate=1e4, seed=1)
    trk = BlobTracker(width=1280, height=720)
    trk.seed(blob_id=5, target=3, t_us=100_000, x=305.0, y=300.0, end_us=300_000)
    res = trk.step(ev)
    mine = res.assign == 5
    assert ev.t[mine].min() >= 100_000 and ev.t[mine].max() < 300_000
    assert ev.t[res.label == 1].max() < 300_000 and ev.t[res.label == 1].min() >= 100_000
    assert (ev.t[mine] > 299_000).any()  # it tracked right up to its end
    assert set(np.unique(res.target[res.label == 1])) == {3}
    smp = trk.samples()
    assert smp["t_us"].min() == 100_000 and smp["t_us"].max() == 299_000
    assert trk.blobs(include_lost=True)["reason"][0] == "ended"


def test_out_of_frame_inactive_degenerate():
    w, h = 400, 300
    blobs = [GaussBlob(x0=40, y0=150, vx=-200, s1=3, s2=3, rate=10000),        # leaves at x < 0 near 0.2 s
             GaussBlob(x0=200, y0=100, s1=3, s2=3, rate=10000, t1_us=200_000),  # goes silent at 0.2 s
             GaussBlob(x0=200, y0=220, s1=9, s2=0.6, rate=20000)]               # a line: axis ratio > 5
    ev, _ = blob_scene(blobs, width=w, height=h, duration_us=600_000, seed=2)
    trk = BlobTracker(width=w, height=h, params=BlobParams(max_axis_ratio=5.0, inactive_us=50_000))
    trk.seed(blob_id=1, target=1, t_us=0, x=40.0, y=150.0)
    trk.seed(blob_id=2, target=1, t_us=0, x=200.0, y=100.0)
    trk.seed(blob_id=3, target=1, t_us=0, x=200.0, y=220.0, l1=4.0, l2=4.0)
    trk.step(ev)
    b = trk.blobs(include_lost=True)
    reason = dict(zip(b["blob_id"].tolist(), b["reason"].tolist()))
    assert reason == {1: "out_of_frame", 2: "inactive", 3: "degenerate"}
    smp = trk.samples()
    last = {k: smp["t_us"][smp["blob_id"] == k].max() for k in (1, 2, 3)}
    assert 150_000 < last[1] < 260_000
    assert 240_000 <= last[2] <= 252_000  # last update just before 0.2 s, plus 50 ms
    assert last[3] < 200_000
    assert smp["x"][smp["blob_id"] == 1].min() >= 0.0


def test_backward_propagation():
    b = GaussBlob(x0=200, y0=300, vx=250.0, vy=60.0, s1=3, s2=3, rate=10000)
    ev, _ = blob_scene([b], duration_us=1_000_000, noise_rate=2e4, seed=3)
    cx1, cy1 = b.centre(1_000_000)
    trk = BlobTracker(width=1280, height=720, direction=-1)
    trk.seed(blob_id=1, target=1, t_us=999_999, x=float(cx1), y=float(cy1), end_us=100_000)
    rev = ev.take(slice(None, None, -1))
    for s in range(0, rev.size, 5000):
        res = trk.step(rev.slice(s, s + 5000))
    smp = trk.samples()
    assert smp["t_us"].max() == 999_000 and smp["t_us"].min() == 101_000
    assert np.all(np.diff(smp["t_us"]) < 0)
    late = smp["t_us"] < 800_000
    cx, cy = b.centre(smp["t_us"][late])
    assert np.mean(np.hypot(smp["x"][late] - cx, smp["y"][late] - cy)) < 0.5
    assert abs(np.mean(smp["vx"][late]) - 250.0) < 12.5 and abs(np.mean(smp["vy"][late]) - 60.0) < 12.5
