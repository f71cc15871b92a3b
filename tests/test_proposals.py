"""Proposals (annotator.proposals): the detector's UAV tracks and box files as seeds to accept or reject, their
cache beside the project, and what a failure leaves behind."""

from __future__ import annotations

import json
import shutil
import threading

import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import EventFile, write_event_file
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene

from annotator.model import Annotation
from annotator.proposals import ACCEPTED, OPEN, REJECTED, Proposals, cache_path, from_tracks

W, H = 480, 320
KEY = {"kind": "detector", "config": "use_mt=False"}


def fast_detector(w, h):
    """The ASUMOT detector without the CNN verifier (AEMOT's promotion rule): the same tracks API, quicker."""
    return Detector(width=w, height=h, config=DetectorConfig(use_mt=False))


@pytest.fixture(scope="module")
def scene():
    return toy_scene(seed=11, duration_s=0.8, drones=2, clutter=0, width=W, height=H)


@pytest.fixture(scope="module")
def detected(scene):
    """The detector's tracks on the scene, computed once (other tests replay them from a fake detector)."""
    det = fast_detector(W, H)
    for s in range(0, scene.events.size, 50_000):
        det.process(scene.events.slice(s, s + 50_000))
    return det.finish()


class Replay:
    """A detector stand-in that returns fixed tracks (the real detector's, computed once above)."""

    def __init__(self, tracks, *, fail_at: int | None = None, gate: threading.Event | None = None):
        self.tracks, self.fail_at, self.gate, self.calls = tracks, fail_at, gate, 0

    def __call__(self, w, h):
        return self

    def process(self, ev):
        self.calls += 1
        if self.gate is not None:
            self.gate.wait(10)
        if self.fail_at is not None and self.calls >= self.fail_at:
            raise RuntimeError("verifier weights are corrupt")

    def finish(self):
        return self.tracks


def _open(tmp_path, scene, name="rec.h5"):
    rec = tmp_path / name
    if not rec.exists():
        write_event_file(rec, scene.events, width=W, height=H)
    return Annotation.open(rec)


def test_detector_proposals_accept_replays_like_esuav_label(tmp_path, scene):
    ann = _open(tmp_path, scene)
    try:
        props = Proposals(ann, make_detector=fast_detector, key=KEY)
        job = props.detect(chunk=60_000)
        assert job.wait(300) and job.state == "done", job.message
        assert len(props.items) >= 2 and all(p.state == OPEN for p in props.items)
        assert not ann.spec.trackers and ann.labels(0, ann.source.n_events).max() == 0  # nothing labelled yet
        # each drone of the scene is near one proposal's first row
        gt = scene.gt
        for k in (1, 2):
            near = []
            for p in props.items:
                g = np.flatnonzero((gt["target"] == k) & (np.abs(gt["t_us"] - p.t_first) <= 500))
                if g.size:
                    near.append(np.hypot(gt["cx"][g[0]] - p.cx[0], gt["cy"][g[0]] - p.cy[0]))
            assert near and min(near) < 10, (k, near)

        first = props.items[0]
        (tid,) = props.accept(first.id)
        trk = ann.spec.tracker(tid)
        assert (trk.t_us, trk.x, trk.y) == (first.t_first, pytest.approx(first.cx[0]), pytest.approx(first.cy[0]))
        assert props.get(first.id).state == ACCEPTED and props.get(first.id).uav == trk.target
        with pytest.raises(EsuavError, match="already accepted"):
            props.accept(first.id)
        ann.propagate()
        assert ann.wait(300) and ann.jobs.current.state == "done"
        mine = ann.labels(0, ann.source.n_events)
        assert (mine > 0).sum() > 1000
        out = tmp_path / "replayed.h5"
        assert main(["label", str(ann.project_path), "--out", str(out)]) == 0
        with EventFile(out) as ef:
            theirs = ef.read_labels("target")
        assert np.array_equal(mine, theirs)

        # undo removes the seed (one edit), the proposal's decision stays in its cache
        ann.undo()
        assert not ann.spec.trackers
    finally:
        ann.close()


def test_smoothed_proposals_start_earlier_on_the_drone(scene):
    """With fixed-lag smoothing (what the proposals' default detector uses), a proposal starts before the causal
    track of the same identity, and its earlier rows lie on a drone. (The detector here triggers by C_k alone,
    which starts these drones late enough for the lag to show; the defaults' compactness trigger starts them
    within a few ms.)"""
    from tracker.detector.smoothing import LaggedDetector

    def late(w, h):
        return Detector(width=w, height=h, config=DetectorConfig(use_mt=False, compact_tau=0.0, compact_gate=0.0))

    causal, run = late(W, H), LaggedDetector(late(W, H), lag_us=300_000)
    for s in range(0, scene.events.size, 50_000):
        causal.process(scene.events.slice(s, s + 50_000))
        run.process(scene.events.slice(s, s + 50_000))
    detected, smoothed = causal.finish(), run.finish()
    first = {int(u): int(detected["t_us"][detected["target"] == u].min()) for u in np.unique(detected["target"])}
    assert set(np.unique(smoothed["target"]).tolist()) == set(first)
    gt = scene.gt
    earlier = 0
    for u, t0 in first.items():
        m = (smoothed["target"] == u) & (smoothed["t_us"] < t0)
        earlier += int(m.sum())
        for t, cx, cy in zip(smoothed["t_us"][m], smoothed["cx"][m], smoothed["cy"][m]):
            g = np.abs(gt["t_us"] - t) <= 1000
            assert np.min(np.hypot(gt["cx"][g] - cx, gt["cy"][g] - cy)) < 10, (u, t)
    assert earlier > 0


def test_accept_into_existing_uav_accept_all_and_reject(tmp_path, scene, detected):
    ann = _open(tmp_path, scene)
    try:
        props = Proposals(ann, make_detector=Replay(detected), key=KEY)
        assert props.detect().wait(30)
        n = len(props.items)
        assert n >= 2
        a, b = props.items[0], props.items[1]
        (t1,) = props.accept(a.id)
        uav = ann.spec.tracker(t1).target
        with pytest.raises(EsuavError, match="no UAV 99"):
            props.accept(b.id, target=99)
        (t2,) = props.accept(b.id, target=uav)
        assert ann.spec.tracker(t2).target == uav and len(ann.spec.targets) == 1
        if n > 2:
            props.reject(props.items[2].id)
            assert props.items[2] not in props.visible() and props.get(props.items[2].id).state == REJECTED
        props.reopen(a.id)  # the decision is undone; its seed stays (an ordinary tracker now)
        left = len(props.open())
        ids = props.accept_all()
        assert len(ids) == left >= 1 and not props.open()
        assert len(ann.spec.trackers) == 2 + left and len(ann.spec.targets) == 1 + left
        with pytest.raises(EsuavError, match="no open proposal"):
            props.accept_all()
    finally:
        ann.close()


def test_cache_reloads_decisions_and_ignores_another_recording(tmp_path, scene, detected):
    ann = _open(tmp_path, scene)
    try:
        props = Proposals(ann, make_detector=Replay(detected), key=KEY)
        props.detect().wait(30)
        props.reject(props.items[0].id)
        cache = cache_path(ann.project_path)
        assert cache.is_file()
    finally:
        ann.close()
    ann = _open(tmp_path, scene)
    try:
        fake = Replay(detected)
        again = Proposals(ann, make_detector=fake, key=KEY)
        assert [p.state for p in again.items][0] == REJECTED and len(again.items) == len(props.items)
        assert again.detect().wait(30) and fake.calls == 0  # the cached result is reused
    finally:
        ann.close()

    # the same project name beside another recording: the cache is ignored, the detector runs again
    other = tmp_path / "other"
    other.mkdir()
    ev = scene.events.slice(0, scene.events.size // 2)
    write_event_file(other / "rec.h5", ev, width=W, height=H)
    shutil.copy(cache, cache_path(other / "rec.h5.esuav.json"))
    ann = Annotation.open(other / "rec.h5")
    try:
        fake = Replay(detected)
        p3 = Proposals(ann, make_detector=fake, key=KEY)
        assert p3.items == [] and "another recording" in p3.message
        assert p3.detect().wait(30) and fake.calls > 0 and len(p3.items) == len(props.items)
        assert json.loads(cache_path(ann.project_path).read_text())["recording"]["size"] == \
            (other / "rec.h5").stat().st_size
    finally:
        ann.close()


def test_detector_failure_and_cancel_leave_labels_and_proposals(tmp_path, scene, detected):
    ann = _open(tmp_path, scene)
    try:
        ann.add_seed(t_us=100_000, x=100.0, y=100.0)
        before = ann.spec
        saved = ann.project_path.read_bytes()
        props = Proposals(ann, make_detector=Replay(detected, fail_at=2), key=KEY)
        job = props.detect(chunk=20_000)
        assert job.wait(30) and job.state == "failed"
        assert "verifier weights are corrupt" in props.message and "labels are unchanged" in props.message
        assert ann.spec == before and ann.project_path.read_bytes() == saved and props.items == []
        assert not cache_path(ann.project_path).exists()

        gate = threading.Event()
        slow = Replay(detected, gate=gate)
        props2 = Proposals(ann, make_detector=slow, key={"kind": "other"})
        job = props2.detect(chunk=20_000)
        assert props2.cancel()
        gate.set()
        assert job.wait(30) and job.state == "cancelled" and props2.items == []
        assert slow.calls < -(-scene.events.size // 20_000)
    finally:
        ann.close()


def _write_mot(path, gt, t0, k_drones=(1, 2), frame_us=100_000 / 3):
    rows = []
    for k in k_drones:
        g = gt["target"] == k
        for f in range(1, 24):
            mid = t0 + (f - 0.5) * frame_us
            j = np.flatnonzero(g & (np.abs(gt["t_us"] - mid) < 600))
            if j.size:
                j = j[0]
                rows.append(f"{f},{k},{gt['x0'][j]:.1f},{gt['y0'][j]:.1f},{gt['x1'][j] - gt['x0'][j]:.1f},"
                            f"{gt['y1'][j] - gt['y0'][j]:.1f},1,-1,-1,-1")
    path.write_text("\n".join(rows) + "\n")


def test_box_files_load_as_proposals(tmp_path, scene):
    ann = _open(tmp_path, scene)
    try:
        t0 = ann.source.t_start_us
        mot = tmp_path / "boxes.txt"
        _write_mot(mot, scene.gt, t0)
        props = Proposals(ann, key=KEY)
        assert props.load_boxes(mot) == 2
        p = props.items[0]
        # a box row sits at its frame's middle; its centre is the box centre
        line = mot.read_text().splitlines()[0].split(",")
        f, x, y, w, h = int(line[0]), *map(float, line[2:6])
        assert abs(p.t_first - (t0 + (f - 0.5) * 100_000 / 3)) <= 1
        assert p.cx[0] == pytest.approx(x + w / 2) and p.cy[0] == pytest.approx(y + h / 2)

        fred = tmp_path / "coordinates.txt"
        fred.write_text("0.066667: 100.0, 120.0, 110.0, 130.0\n0.1: 103.0, 121.0, 113.0, 131.0\n")
        assert props.load_boxes(fred) == 1
        q = props.items[0]
        assert q.t_us.size == 2 and q.cx[0] == pytest.approx(105.0)
        seed = q.seed(t_start_us=t0, t_end_us=ann.source.t_end_us, width=W, height=H)
        assert seed["vx"] == pytest.approx(3.0 / (1 / 30), rel=1e-3)

        bad = tmp_path / "bad.txt"
        bad.write_text("not, a, box\n")
        with pytest.raises(EsuavError):
            props.load_boxes(bad)
        assert len(props.items) == 1  # unchanged
    finally:
        ann.close()


def test_from_tracks_groups_by_target_in_first_appearance_order():
    tr = {"t_us": np.array([300, 100, 200, 50]), "target": np.array([4, 4, 4, 9]),
          "cx": np.array([3., 1., 2., 9.]), "cy": np.zeros(4), "x0": np.zeros(4), "y0": np.zeros(4),
          "x1": np.ones(4), "y1": np.ones(4)}
    ps = from_tracks(tr)
    assert [p.id for p in ps] == [1, 2]
    assert ps[0].t_us.tolist() == [50] and ps[1].t_us.tolist() == [100, 200, 300]
    assert ps[1].cx.tolist() == [1., 2., 3.] and ps[1].score.tolist() == [1., 1., 1.]
    assert ps[1].spans(gap_us=50) == [(100, 100), (200, 200), (300, 300)]
