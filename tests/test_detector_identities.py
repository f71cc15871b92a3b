"""UAV identities across losses and encounters (tracker.detector.uav, re-identification): a drone that goes
silent and comes back keeps its identity; two drones that pass close to each other keep theirs apart."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene

W, H = 480, 320


def _run(events, cfg, chunk=50_000):
    det = Detector(width=W, height=H, config=cfg)
    outs = [det.process(events.slice(s, s + chunk)) for s in range(0, events.size, chunk)]
    tgt = np.concatenate([o[1] for o in outs])
    return det, tgt, det.finish()


def _silenced(seed, t0_us, gap_us, duration_s):
    """One toy drone (plus uniform noise) that emits no event in [t0_us, t0_us + gap_us), when no event falls
    near it either."""
    sc = toy_scene(seed=seed, duration_s=duration_s, drones=1, clutter=0, width=W, height=H)
    t = sc.events.t
    # nothing within 60 px of the drone either (no noise event can keep its blob alive)
    cx = np.interp(t, sc.gt["t_us"], sc.gt["cx"])
    cy = np.interp(t, sc.gt["t_us"], sc.gt["cy"])
    near = (np.hypot(sc.events.x - cx, sc.events.y - cy) < 60) | (sc.target == 1)
    keep = np.flatnonzero(~(near & (t >= t0_us) & (t < t0_us + gap_us)))
    return sc.events.take(keep), sc.target[keep]


def _ids_of(tgt, mask):
    """Identities given to the events of ``mask`` with their counts, largest first."""
    u, c = np.unique(tgt[mask & (tgt > 0)], return_counts=True)
    o = np.argsort(-c, kind="stable")
    return u[o].tolist(), c[o].tolist()


def _before_after(events, truth, tgt, t0_us, gap_us):
    t = events.t
    before = _ids_of(tgt, (truth == 1) & (t < t0_us))
    after = _ids_of(tgt, (truth == 1) & (t >= t0_us + gap_us))
    return before, after


def _uav_blob_ids(det):
    """identity -> blob ids of that UAV's blobs at the detector's last control step."""
    st = det.trk.state
    return {uid: set(st.blob_id[slots].tolist()) for uid, slots in det.uav.blobs.items()}


@pytest.mark.parametrize("seed", [11, 12])
def test_a_drone_lost_for_100_ms_keeps_its_uav_identity(seed):
    t0, gap = 500_000, 100_000
    events, truth = _silenced(seed, t0, gap, 1.2)
    assert not np.any((truth == 1) & (events.t >= t0) & (events.t < t0 + gap))  # the drone is silent
    # the subject is the identity across the silence: the 10 ms MCE cool-down starts the toy drone within the
    # 500 ms before it on both seeds (with the default 20 ms, seed 11's drone has no identity before it)
    det = Detector(width=W, height=H, config=DetectorConfig(use_mt=False, mce_cooldown_us=10_000))
    cut = int(np.searchsorted(events.t, t0))
    tgt = [det.process(events.slice(0, cut))[1]]
    blobs_before = _uav_blob_ids(det)
    tgt.append(det.process(events.slice(cut, events.size))[1])
    tgt = np.concatenate(tgt)
    det.finish()
    blobs_after = _uav_blob_ids(det)
    (ib, _), (ia, ca) = _before_after(events, truth, tgt, t0, gap)
    assert ib and ia, "the drone is tracked before and after its silence"
    # the loss is real: the UAV's blobs at the end are none of those it had before the silence
    assert set(blobs_before) == {ib[0]} and set(blobs_after) == {ib[0]}
    assert not blobs_before[ib[0]] & blobs_after[ib[0]]
    # one identity before and after, and it is the same one
    assert ia == [ib[0]] and len(ib) == 1
    assert sum(ca) > 0.25 * ((truth == 1) & (events.t >= t0 + gap)).sum()


def test_reidentification_bridges_a_silence_longer_than_the_uav_termination():
    """A 400 ms silence outlives the UAV track (uav_termination_us = 300 ms after its last blob group): without
    re-identification the drone comes back as a new UAV, with it as the same one."""
    t0, gap = 500_000, 400_000
    events, truth = _silenced(11, t0, gap, 1.4)
    cfg = DetectorConfig(use_mt=False)
    assert gap > cfg.uav_termination_us and cfg.reid_us > gap
    res = {}
    for name, c in (("off", cfg.replace(reid_us=0)), ("on", cfg)):
        det, tgt, _ = _run(events, c)
        res[name] = _before_after(events, truth, tgt, t0, gap), det.uav.reidentified
    ((ib, _), (ia, _)), n = res["off"]
    assert len(ib) == 1 and len(ia) == 1 and ia[0] != ib[0] and n == 0
    ((jb, _), (ja, _)), n = res["on"]
    assert jb == ib and ja == ib and n == 1
    # the re-identification runs on event time: the same identities whatever the chunking
    _, tgt_a, _ = _run(events, cfg, chunk=7_777)
    _, tgt_b, _ = _run(events, cfg, chunk=1 << 20)
    assert np.array_equal(tgt_a, tgt_b)


def _passing_pair(separation=30.0, speed=300.0):
    """Two toy drones flying in opposite directions along parallel lines ``separation`` px apart, passing each
    other half way through the 1 s scene (centres ``separation`` px apart at t = 0.5 s); noise, no clutter."""
    y = H / 2
    paths = ((W / 2 - speed / 2, y - separation / 2, speed, 0.0), (W / 2 + speed / 2, y + separation / 2, -speed, 0.0))
    sc = toy_scene(seed=5, duration_s=1.0, clutter=0, width=W, height=H, paths=paths)
    return sc.events, sc.target


@pytest.mark.parametrize("cfg", [DetectorConfig(use_mt=False),
                                 DetectorConfig(use_mt=False, reid_gate_px=1000.0, reid_vel_px_s=1e4)],
                         ids=["default-gate", "unbounded-gate"])
def test_two_drones_passing_close_keep_distinct_identities(cfg):
    """The unbounded gate leaves only the rule that an identity passes to a new track only when its UAV was not
    seen since that track's birth and has no live blob: two drones in view together are never merged."""
    events, truth = _passing_pair()
    det, tgt, tracks = _run(events, cfg)
    ids = {k: _ids_of(tgt, truth == k) for k in (1, 2)}
    assert ids[1][0] and ids[2][0], "both drones are tracked"
    assert not set(ids[1][0]) & set(ids[2][0]), ids
    for k in (1, 2):  # one identity carries (nearly) all of a drone's labelled events
        assert ids[k][1][0] > 0.95 * sum(ids[k][1])
    # in the track table the two drones are two UAVs in every frame where both are reported
    for t in np.unique(tracks["t_us"]):
        m = tracks["t_us"] == t
        assert np.unique(tracks["target"][m]).size == m.sum()


def test_reidentification_never_gives_a_new_drone_the_identity_of_one_in_view():
    """A second drone appears at 0.4 s 90 px beside a tracked one, flying the same way at the same speed: with an
    unbounded gate its new UAV track could only be refused the first drone's identity because that UAV is in
    view (seen after the new track's birth, its blobs alive)."""
    speed, sep = 250.0, 90.0
    paths = ((100.0, H / 2 - sep / 2, speed, 0.0), (100.0, H / 2 + sep / 2, speed, 0.0))
    sc = toy_scene(seed=7, duration_s=1.0, clutter=0, width=W, height=H, paths=paths)
    keep = np.flatnonzero(~((sc.target == 2) & (sc.events.t < 400_000)))
    events, truth = sc.events.take(keep), sc.target[keep]
    cfg = DetectorConfig(use_mt=False, reid_gate_px=1000.0, reid_vel_px_s=1e4)
    det, tgt, tracks = _run(events, cfg)
    ids = {k: _ids_of(tgt, truth == k) for k in (1, 2)}
    assert ids[1][0] and ids[2][0], "both drones are tracked"
    assert not set(ids[1][0]) & set(ids[2][0]), ids
    assert det.uav.reidentified == 0
