"""The event-frame baseline (denoising, connected components, IoU tracker) and the detector specs."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.eventfile import EventFile, write_event_file
from dataset.events import Events
from eval.bench.detectors import BUILTIN, parse_detectors
from eval.bench.frame_baseline import FrameBaselineParams, IouTracker, box_iou, detect_frame, run_frame_baseline

W, H = 120, 90


def brute_iou(a, b):
    out = np.zeros((len(a), len(b)))
    for i, p in enumerate(a):
        for j, q in enumerate(b):
            cells_p = {(x, y) for x in range(p[0], p[2] + 1) for y in range(p[1], p[3] + 1)}
            cells_q = {(x, y) for x in range(q[0], q[2] + 1) for y in range(q[1], q[3] + 1)}
            out[i, j] = len(cells_p & cells_q) / len(cells_p | cells_q)
    return out


def test_box_iou_matches_pixel_counting():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 20, (5, 2))
    a = np.c_[a, a + rng.integers(0, 8, (5, 2))]
    b = rng.integers(0, 20, (4, 2))
    b = np.c_[b, b + rng.integers(0, 8, (4, 2))]
    assert np.allclose(box_iou(a, b), brute_iou(a, b))


def test_detect_frame_removes_isolated_noise_and_boxes_blobs():
    # two dense 6x5 blobs and isolated noise pixels at least 4 px from everything
    bx = np.r_[np.repeat(np.arange(10, 16), 5), np.repeat(np.arange(70, 76), 5)]
    by = np.r_[np.tile(np.arange(20, 25), 6), np.tile(np.arange(50, 55), 6)]
    noise = np.array([[40, 5], [100, 80], [5, 70], [60, 30]])
    x = np.r_[bx, noise[:, 0]].astype(np.uint16)
    y = np.r_[by, noise[:, 1]].astype(np.uint16)
    prm = FrameBaselineParams(dilate_px=1)
    det = detect_frame(x, y, W, H, prm)
    det = det[np.lexsort((det[:, 1], det[:, 0]))]
    # the blobs, grown by the 1 px dilation; no noise component survives
    assert det.tolist() == [[9, 19, 16, 25], [69, 49, 76, 55]]
    assert detect_frame(noise[:, 0].astype(np.uint16), noise[:, 1].astype(np.uint16), W, H, prm).shape == (0, 4)


def test_iou_tracker_keeps_identities_and_confirms_after_min_hits():
    prm = FrameBaselineParams(min_hits=2, max_age=1, iou_threshold=0.2)
    trk = IouTracker(prm)
    seen = []
    for k in range(6):
        a = [10 + 2 * k, 10, 20 + 2 * k, 20]  # moves 2 px per frame: IoU with the last box stays high
        b = [60, 40 - 2 * k, 68, 48 - 2 * k]
        dets = np.array([a, b] if k != 3 else [a])  # b is missed once: survives max_age = 1
        ids, boxes = trk.step(dets)
        seen.append(dict(zip(ids.tolist(), boxes.tolist())))
    assert seen[0] == {}  # tentative on the first frame
    assert set(seen[1]) == {1, 2}
    assert all(1 in s for s in seen[1:]) and all(2 in s for s in seen[1:] if len(s) == 2)
    assert set(seen[3]) == {1} and set(seen[4]) == {1, 2}  # same id 2 after the miss
    assert seen[5][1] == [20, 10, 30, 20]


def test_run_frame_baseline_labels_the_moving_square_and_writes_tracks(tmp_path):
    rng = np.random.default_rng(2)
    n = 4000
    t = np.sort(rng.integers(0, 300_000, n))
    cx = 20 + (t / 1e6) * 100  # 100 px/s to the right
    x = (cx + rng.integers(0, 6, n)).astype(int)
    y = 40 + rng.integers(0, 6, n)
    nb = 300
    tb = rng.integers(0, 300_000, nb)
    xs, ys, ts = np.r_[x, rng.integers(0, W, nb)], np.r_[y, rng.integers(0, H, nb)], np.r_[t, tb]
    lab = np.r_[np.ones(n, np.uint8), np.zeros(nb, np.uint8)]
    o = np.argsort(ts, kind="stable")
    ev = Events.from_arrays(xs[o], ys[o], ts[o], np.zeros(o.size))
    write_event_file(tmp_path / "in.h5", ev, width=W, height=H, label=lab[o], target=lab[o].astype(np.int32))
    info = run_frame_baseline(tmp_path / "in.h5", tmp_path / "pred.h5")
    with EventFile(tmp_path / "pred.h5") as p:
        pl, pt = p.read_labels("label"), p.read_labels("target")
        tr = p.tables["uav_tracks"]
        assert np.array_equal(p.read().t, ev.t)
    gl = lab[o]
    first_frame = ev.t < 33_334  # tentative tracks are not reported in their first frame
    assert (pl[gl == 1] == 1)[~first_frame[gl == 1]].mean() > 0.95
    assert (pl[gl == 0] == 1).mean() < 0.05
    assert np.unique(pt[pl == 1]).tolist() == [1]  # one identity for the whole run
    assert info["n_frames"] == 9 and len(tr["t_us"]) == 8
    assert np.all(np.diff(tr["cx"]) > 0)  # the track moves right
    assert tr["cx"][-1] == pytest.approx(20 + 0.2833 * 100 + 2.5, abs=4)


def test_detector_specs():
    specs = parse_detectors(["frame,oracle", "external:dfine=/tmp/p/{sequence}.txt"])
    assert [s.name for s in specs] == ["frame", "oracle", "dfine"]
    assert specs[2].options == {"path": "/tmp/p/{sequence}.txt"}
    assert BUILTIN["asumot-no-mcc"].switches == {"use_mcc": False, "use_mce": True, "use_mt": True, "tiny": False}
    assert len({BUILTIN[n].key() for n in BUILTIN}) == len(BUILTIN)  # distinct outputs, distinct keys
    for bad in (["nope"], ["frame", "frame"], ["external:"], ["external:a b=/x"], []):
        with pytest.raises(EsuavError):
            parse_detectors(bad)


def test_oracle_tracks_are_the_per_frame_boxes_of_the_labelled_events(tmp_path):
    from eval.bench.oracle import run_oracle

    rng = np.random.default_rng(3)
    n = 5000
    t = np.sort(rng.integers(0, 200_000, n))
    tgt = rng.integers(0, 3, n).astype(np.int32)
    ev = Events.from_arrays(rng.integers(0, W, n), rng.integers(0, H, n), t, np.zeros(n))
    write_event_file(tmp_path / "gt.h5", ev, width=W, height=H, label=(tgt > 0).astype(np.uint8), target=tgt)
    run_oracle(tmp_path / "gt.h5", tmp_path / "or.h5")
    with EventFile(tmp_path / "or.h5") as p:
        tr = p.tables["uav_tracks"]
        assert np.array_equal(p.read_labels("target"), tgt)
    k = np.floor((t - t[0]) / 33_333.33).astype(int)
    expect = []
    for f in np.unique(k):
        for q in (1, 2):
            m = (k == f) & (tgt == q)
            if m.any():
                expect.append((q, ev.x[m].min(), ev.y[m].min(), ev.x[m].max(), ev.y[m].max()))
    got = list(zip(tr["target"].tolist(), tr["x0"].tolist(), tr["y0"].tolist(), tr["x1"].tolist(),
                   tr["y1"].tolist()))
    assert got == [tuple(float(v) if i else int(v) for i, v in enumerate(e)) for e in expect]
    assert np.all(np.diff(tr["t_us"]) >= 0)
