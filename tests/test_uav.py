"""The UAV layer (tracker/uav): re-acquisition after a fade, sibling blobs for a split drone, a fast dash seeded
with two clicks, neighbouring UAVs kept apart, determinism (chunking, checkpoints), the off switch, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import write_event_file
from tracker.blobs import BlobTracker
from tracker.checkpoint import load_checkpoint, save_checkpoint
from tracker.label import replay_labels
from tracker.params import BlobParams
from tracker.project import project_from_json
from tracker.testing import GaussBlob, blob_scene, event_iou
from tracker.uav.options import UavOptions, uav_options_from_project
from tracker.uav.state import auto_target, is_auto_id
from tracker.uav.tracker import UavTracker, make_tracker

W, H = 640, 480


def _run(trk, ev, cuts=None):
    cuts = cuts or list(range(0, ev.size, 40_000)) + [ev.size]
    outs = [trk.step(ev.slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:])]
    return tuple(np.concatenate([getattr(o, f) for o in outs]) for f in ("assign", "label", "target"))


def _recall(label, mask):
    return float(np.mean(label[mask] > 0)) if mask.any() else 1.0


def fade_scene(seed=3):
    """A drone (one blob) that fades out for 150 ms (no events) and comes back 10 px off its old course."""
    a = GaussBlob(x0=100, y0=200, vx=100, vy=20, s1=3, s2=2.5, rate=8000, t1_us=300_000, target=1)
    b = GaussBlob(x0=100 + 100 * 0.45 + 8, y0=200 + 20 * 0.45 - 6, vx=60, vy=-30, s1=3, s2=2.5, rate=8000,
                  t0_us=450_000, t1_us=1_000_000, target=1)
    return blob_scene([a, b], width=W, height=H, duration_us=1_000_000, noise_rate=2e4, seed=seed)


def test_fade_is_reacquired_under_the_same_uav():
    ev, src = fade_scene()
    back = ev.t >= 460_000  # 10 ms after it returns
    plain = BlobTracker(width=W, height=H)
    plain.seed(blob_id=1, target=1, t_us=0, x=100.0, y=200.0)
    _, lab_p, _ = _run(plain, ev)
    trk = UavTracker(width=W, height=H)
    trk.seed(blob_id=1, target=1, t_us=0, x=100.0, y=200.0)
    assign, lab, tgt = _run(trk, ev)
    assert _recall(lab_p, back & (src == 1)) < 0.05  # the plain tracker is lost for good
    assert _recall(lab, back & (src == 1)) > 0.95
    took = np.unique(assign[back & (src == 1) & (assign > 0)])
    assert took.size == 1 and is_auto_id(int(took[0])) and auto_target(int(took[0])) == 1
    assert np.all(tgt[back & (lab > 0)] == 1)
    iou, _ = event_iou(lab, src >= 0)
    assert iou > 0.95
    # nothing was labelled while the drone was gone (no wandering onto noise)
    gone = (ev.t >= 300_000) & (ev.t < 450_000)
    assert int(lab[gone].sum()) < 20


def split_scene(seed=4):
    """A drone seen as one blob that, from 300 ms on, shows a second blob (a rotor) 22 px beside it; both move
    together."""
    body = GaussBlob(x0=200, y0=200, vx=80, vy=10, s1=3, s2=3, rate=8000, target=1)
    rotor = GaussBlob(x0=222 + 80 * 0.3, y0=200 + 10 * 0.3, vx=80, vy=10, s1=2.5, s2=2.5, rate=6000,
                      t0_us=300_000, target=1)
    return blob_scene([body, rotor], width=W, height=H, duration_us=900_000, noise_rate=1e5, seed=seed)


def test_split_gets_a_sibling_blob_of_the_same_uav():
    ev, src = split_scene()
    late = ev.t >= 350_000
    plain = BlobTracker(width=W, height=H)
    plain.seed(blob_id=1, target=1, t_us=0, x=200.0, y=200.0)
    _, lab_p, _ = _run(plain, ev)
    trk = UavTracker(width=W, height=H)
    trk.seed(blob_id=1, target=1, t_us=0, x=200.0, y=200.0)
    assign, lab, tgt = _run(trk, ev)
    assert _recall(lab_p, late & (src == 1)) < 0.2  # one blob keeps the body only
    assert _recall(lab, late & (src == 0)) > 0.95 and _recall(lab, late & (src == 1)) > 0.9
    sib = np.unique(assign[late & (src == 1) & (assign > 0)])
    assert sib.size >= 1 and all(is_auto_id(int(b)) and auto_target(int(b)) == 1 for b in sib)
    assert np.all(tgt[lab > 0] == 1)
    rows = trk.blobs()
    assert rows["auto"].sum() >= 1 and set(rows["target"].tolist()) == {1}


def test_dash_at_10000_px_s_seeded_with_two_clicks_is_followed():
    from annotator.model import velocity_from_clicks

    dash = GaussBlob(x0=50, y0=240, vx=10_000, vy=500, s1=3, s2=2, rate=20_000, t0_us=20_000, t1_us=130_000)
    ev, src = blob_scene([dash], width=1280, height=H, duration_us=150_000, noise_rate=2e5, seed=5)
    (x1, y1), (x2, y2) = (tuple(float(v) for v in dash.centre(t)) for t in (25_000, 31_000))
    vx, vy = velocity_from_clicks((25_000, x1, y1), (31_000, x2, y2))
    assert abs(vx - 10_000) < 1 and abs(vy - 500) < 1
    after = ev.t >= 25_000
    plain = BlobTracker(width=1280, height=H)
    plain.seed(blob_id=1, target=1, t_us=25_000, x=x1, y=y1)
    _, lab_p, _ = _run(plain, ev)
    trk = UavTracker(width=1280, height=H)
    trk.seed(blob_id=1, target=1, t_us=25_000, x=x1, y=y1, vx=vx, vy=vy)
    _, lab, _ = _run(trk, ev)
    assert event_iou(lab_p[after], src[after] >= 0)[0] < 0.2  # seeded at rest it is gone at once
    iou, pd = event_iou(lab[after], src[after] >= 0)
    assert iou > 0.9 and pd > 0.9, (iou, pd)


def two_uav_scene(seed=6):
    """Drone 1 (two blobs, the second appearing at 200 ms, fading 400-550 ms) flies past drone 2 (one blob)
    with 26-40 px between the nearest parts."""
    d1 = [GaussBlob(x0=100, y0=200, vx=300, vy=0, s1=3, s2=3, rate=8000, t1_us=400_000, target=1),
          GaussBlob(x0=100 + 60 + 18, y0=200, vx=300, vy=0, s1=2.5, s2=2.5, rate=6000, t0_us=200_000,
                    t1_us=400_000, target=1),
          GaussBlob(x0=100 + 300 * 0.55, y0=200, vx=300, vy=0, s1=3, s2=3, rate=8000, t0_us=550_000, target=1)]
    d2 = [GaussBlob(x0=260, y0=230, vx=20, vy=0, s1=3, s2=3, rate=8000, target=2)]
    return blob_scene(d1 + d2, width=W, height=H, duration_us=900_000, noise_rate=1e5, seed=seed)


def test_a_uav_never_takes_a_neighbouring_uavs_events():
    ev, src = two_uav_scene()
    trk = UavTracker(width=W, height=H)
    trk.seed(blob_id=1, target=1, t_us=0, x=100.0, y=200.0)
    trk.seed(blob_id=2, target=2, t_us=0, x=260.0, y=230.0)
    assign, lab, tgt = _run(trk, ev)
    owner = {1: 1, 2: 2}
    is_d2 = src == 3
    took = assign > 0
    tg_of = np.array([owner.get(int(a), auto_target(int(a)) if is_auto_id(int(a)) else 0) for a in assign[took]])
    assert np.all(tg_of[is_d2[took]] == 2)           # every event of drone 2 that a blob took: a blob of UAV 2
    assert not np.any(tgt[is_d2] == 1)                 # none labelled as UAV 1
    assert is_auto_id(assign).sum() > 500              # UAV 1 did spawn automatic blobs (sibling, re-acquired)
    assert _recall(lab, is_d2) > 0.85


def test_chunking_and_checkpoint_resume_are_bit_identical(tmp_path):
    ev, _ = two_uav_scene()

    def fresh():
        t = UavTracker(width=W, height=H, capacity=2)
        t.seed(blob_id=1, target=1, t_us=0, x=100.0, y=200.0)
        t.seed(blob_id=2, target=2, t_us=0, x=260.0, y=230.0)
        return t

    ref_t = fresh()
    ref = _run(ref_t, ev, [0, ev.size])
    rng = np.random.default_rng(1)
    cuts = [0] + sorted(rng.choice(np.arange(1, ev.size), 30, replace=False).tolist()) + [ev.size]
    for a, b in zip(ref, _run(fresh(), ev, cuts)):
        assert np.array_equal(a, b)
    assert is_auto_id(ref[0]).sum() > 500
    k = ev.size // 2 + 13
    trk = fresh()
    first = _run(trk, ev, [0, k])
    cp = trk.checkpoint()
    save_checkpoint(tmp_path / "cp.npz", cp)
    _run(trk, ev, [k, ev.size])
    trk.restore(cp)
    second = _run(trk, ev, [k, ev.size])
    other = UavTracker.from_checkpoint(load_checkpoint(tmp_path / "cp.npz"), BlobParams())
    third = _run(other, ev, [k, ev.size])
    for a, b, c, r in zip(first, second, third, ref):
        assert np.array_equal(np.concatenate([a, b]), r) and np.array_equal(c, r[k:])
    for a, b in zip(trk.uav, ref_t.uav):
        assert np.array_equal(a, b)


def _project(rec, uavs=None, trackers=None, t0=8):
    d = {"recording": str(rec), "trackers": trackers or [
        {"id": 1, "target": 1, "seed": {"t_us": t0, "x": 100.0, "y": 200.0}, "end_us": None},
        {"id": 2, "target": 2, "seed": {"t_us": t0, "x": 260.0, "y": 230.0}, "end_us": None}]}
    if uavs is not None:
        d["uavs"] = uavs
    return d


def test_off_switch_is_bit_identical_to_plain_trackers(tmp_path):
    ev, src = two_uav_scene()
    rec = tmp_path / "r.h5"
    write_event_file(rec, ev, width=W, height=H)
    off = [{"target": 1, "enabled": False}, {"target": 2, "enabled": False}]
    t0 = int(ev.t[0])
    res = replay_labels(project_from_json(_project(rec, off, t0=t0)), chunk_size=30_000)
    plain = BlobTracker(width=W, height=H)
    plain.seed(blob_id=1, target=1, t_us=t0, x=100.0, y=200.0)
    plain.seed(blob_id=2, target=2, t_us=t0, x=260.0, y=230.0)
    _, lab, tgt = _run(plain, ev, [0, ev.size])
    assert np.array_equal(res.label, lab) and np.array_equal(res.target, tgt)
    on = replay_labels(project_from_json(_project(rec, t0=t0)))
    assert not np.array_equal(on.target, tgt)  # the default (on) differs: it re-acquires drone 1
    assert event_iou(on.label, src >= 0)[0] > event_iou(lab, src >= 0)[0] + 0.1
    assert is_auto_id(on.tracks["blob_id"]).any() and set(on.tracks["target"].tolist()) == {1, 2}


def test_options_validation():
    assert uav_options_from_project(None, {1, 2}) == {1: UavOptions(), 2: UavOptions()}
    got = uav_options_from_project([{"target": 2, "max_blobs": 3, "enabled": False}], {1, 2})
    assert got[2].max_blobs == 3 and not got[2].enabled and got[1] == UavOptions()
    for bad, msg in [([{"target": 1, "max_coast_us": -5}], "max_coast_us"),
                     ([{"target": 1, "cluster_px": 1e9}], "cluster_px"),
                     ([{"target": 1, "min_events": 2.5}], "min_events"),
                     ([{"target": 1, "enabled": "yes"}], "enabled"),
                     ([{"target": 3}], "UAV 3 has no seed"),
                     ([{"target": 1}, {"target": 1}], "duplicate"),
                     ({"target": 1}, "must be a list")]:
        with pytest.raises(EsuavError, match=msg):
            uav_options_from_project(bad, {1, 2})
    # a key that names no option (another tool's) is kept in the project and is not an option
    assert uav_options_from_project([{"target": 1, "speed": 3}], {1, 2})[1] == UavOptions()
    assert isinstance(make_tracker(width=W, height=H, uavs={1: UavOptions(enabled=False)}), BlobTracker)
    assert isinstance(make_tracker(width=W, height=H, uavs={1: UavOptions()}), UavTracker)


@pytest.mark.parametrize("uavs,msg", [([{"target": 1, "gate_px": 0}], "gate_px"),
                                      ([{"target": 7, "enabled": True}], "target 7 is not the target of any tracker")])
def test_bad_uav_options_exit_2_and_leave_the_project(tmp_path, capsys, uavs, msg):
    ev, _ = fade_scene()
    rec = tmp_path / "r.h5"
    write_event_file(rec, ev, width=W, height=H)
    pj = tmp_path / "p.json"
    pj.write_text(json.dumps(_project(rec, uavs)))
    before = pj.read_bytes()
    out = tmp_path / "out.h5"
    assert main(["label", str(pj), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err and "p.json" in err, err
    assert pj.read_bytes() == before and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "r.h5"]


def test_annotator_labels_equal_esuav_label_with_auto_blobs_and_resumes(tmp_path):
    """The annotator's checkpointed propagation (edits resume mid-recording) and ``esuav label`` give the same
    labels, automatic blobs included, also where the project ends or deletes some of them."""
    from annotator.model import Annotation
    from annotator.source import EventSource
    from tracker.project import load_project

    ev, src = two_uav_scene()
    rec = tmp_path / "two.h5"
    write_event_file(rec, ev, width=W, height=H)
    ann = Annotation(EventSource.open(rec), project_path=tmp_path / "two.h5.esuav.json", block_us=40_000)
    t0 = int(ev.t[0])
    a = ann.add_seed(t_us=t0, x=100.0, y=200.0)
    b = ann.add_seed(t_us=t0, x=260.0, y=230.0)
    ann.propagate().wait(120)
    assert any(r.target == ann.spec.tracker(a).target for r in ann.auto_rows())
    n_blocks = ann.forward.k_valid
    # edits in the middle: each resumes from the checkpoint before it
    ann.delete_from(b, 610_000)
    ann.add_seed(t_us=640_123, x=float(260 + 20 * 0.64), y=230.0, target=ann.spec.tracker(b).target)
    ann.second_click(a, t_us=t0 + 30_000, x=109.0, y=200.0)  # a velocity for tracker a: from its seed on
    ann.wait(120)
    ann.propagate().wait(120)
    assert ann.forward.k_valid == n_blocks
    # ending and deleting automatic blobs (tracker.uav.edits) replay too
    autos = ann.auto_rows()
    assert len(autos) >= 2
    ann.end_auto_blob(autos[0].id, autos[0].seed_us + 30_000)
    ann.wait(120)
    ann.propagate().wait(120)
    ann.delete_auto_blob(ann.auto_rows()[-1].id)
    ann.wait(120)
    ann.propagate().wait(120)
    assert sum(len(e.get("auto_edits", [])) for e in ann.uav_entries()) == 2
    ann.save()
    res = replay_labels(load_project(ann.project_path), chunk_size=9_999)
    mine = ann.labels(0, ev.size)
    assert np.array_equal(res.target, mine), int((res.target != mine).sum())
    assert is_auto_id(res.tracks["blob_id"]).any()
    marks = ann.marks(500_000, 50_000)
    assert any(m.auto for m in marks) and any(not m.auto for m in marks)
    img = ann.render(500_000, 50_000)
    assert img.shape == (H, W, 3)
    ann.close()
