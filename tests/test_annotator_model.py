"""The annotation model without a browser: edits, undo / redo, propagation with checkpoints, save / resume,
replay equality with ``esuav label``, exports, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.eventfile import EventFile, write_event_file
from dataset.events import Events

from annotator import exports, spec as S
from annotator.model import Annotation
from annotator.project_file import safe_child
from annotator.render import OFF_RGB, ON_RGB, Viewport, render_events, uav_colour

W, H = 160, 120
T0 = 1000


def drone_centre(t_us, k: int):
    """Centre (px) of synthetic drone k at time t (us)."""
    f = (np.asarray(t_us, np.float64) - T0) / 1e6
    if k == 1:
        return 20 + 100 * f, 60 + 10 * np.sin(6 * f)
    return 130 - 60 * f, 25 + 15 * f


def make_scene(path, *, duration_us=1_000_000, seed=0, noise_rate=3000, drone_rate=30_000, drones=(1, 2)):
    """Two drones as Gaussian event clouds (sigma 1.5 px) over uniform noise; returns (events, gt target)."""
    rng = np.random.default_rng(seed)
    xs, ys, ts, gts = [], [], [], []
    for k in drones:
        n = int(drone_rate * duration_us / 1e6)
        t = rng.integers(T0, T0 + duration_us, n)
        cx, cy = drone_centre(t, k)
        xs.append(np.round(cx + rng.normal(0, 1.5, n)))
        ys.append(np.round(cy + rng.normal(0, 1.5, n)))
        ts.append(t)
        gts.append(np.full(n, k, np.int32))
    n = int(noise_rate * duration_us / 1e6)
    xs.append(rng.integers(0, W, n))
    ys.append(rng.integers(0, H, n))
    ts.append(rng.integers(T0, T0 + duration_us, n))
    gts.append(np.zeros(n, np.int32))
    x, y, t, gt = (np.concatenate(a) for a in (xs, ys, ts, gts))
    x, y = np.clip(x, 0, W - 1), np.clip(y, 0, H - 1)
    o = np.argsort(t, kind="stable")
    ev = Events.from_arrays(x[o], y[o], t[o], rng.integers(0, 2, t.size))
    write_event_file(path, ev, width=W, height=H, label=(gt[o] > 0).astype(np.uint8), target=gt[o])
    return ev, gt[o]


@pytest.fixture()
def scene(tmp_path):
    ev, gt = make_scene(tmp_path / "scene.h5")
    return tmp_path / "scene.h5", ev, gt


def open_ann(path, **kw):
    return Annotation.open(path, block_us=kw.pop("block_us", 100_000), **kw)


def seed_drone(ann, k, t_us, **kw):
    x, y = drone_centre(t_us, k)
    return ann.add_seed(t_us=t_us, x=float(x), y=float(y), **kw)


def iou(a, b):
    return ((a > 0) & (b > 0)).sum() / max(1, ((a > 0) | (b > 0)).sum())


# -- the spec and its undo log ---------------------------------------------------------------------------
def test_every_edit_undoes_and_redoes(scene):
    path, _, _ = scene
    ann = open_ann(path)
    states = [ann.spec]
    a = seed_drone(ann, 1, 100_000)
    states.append(ann.spec)
    b = seed_drone(ann, 2, 200_000)
    states.append(ann.spec)
    assert [t.target for t in ann.spec.trackers] == [1, 2]
    c = seed_drone(ann, 1, 300_000, target=1)  # a second blob of UAV 1
    states.append(ann.spec)
    ann.delete_from(a, 500_000)
    assert ann.spec.tracker(a).end_us == 500_000
    states.append(ann.spec)
    d = ann.reseed(c, t_us=600_000, x=50.0, y=50.0)
    assert ann.spec.tracker(c).end_us == 600_000
    assert ann.spec.tracker(d).target == 1 and ann.spec.tracker(d).t_us == 600_000
    states.append(ann.spec)
    ann.move_tracker(b, 1)
    assert ann.spec.tracker(b).target == 1 and ann.spec.target_ids() == [1]
    states.append(ann.spec)
    ann.move_tracker(b, None)
    new_uav = ann.spec.tracker(b).target
    assert new_uav not in (1, 2)
    states.append(ann.spec)
    ann.merge_uavs(1, new_uav)
    assert {t.target for t in ann.spec.trackers} == {1}
    states.append(ann.spec)
    ann.delete_tracker(a)
    assert a not in [t.id for t in ann.spec.trackers]
    states.append(ann.spec)
    for want in reversed(states[:-1]):
        ann.undo()
        assert ann.spec == want
    with pytest.raises(EsuavError, match="nothing to undo"):
        ann.undo()
    for want in states[1:]:
        ann.redo()
        assert ann.spec == want
    with pytest.raises(EsuavError, match="nothing to redo"):
        ann.redo()
    ann.close()


def test_bad_clicks_are_refused_and_change_nothing(scene):
    path, _, _ = scene
    ann = open_ann(path)
    seed_drone(ann, 1, 100_000)
    before = ann.spec
    with pytest.raises(EsuavError, match="outside the 160x120 sensor"):
        ann.add_seed(t_us=100_000, x=170.0, y=10.0)
    with pytest.raises(EsuavError, match="outside the recording"):
        ann.add_seed(t_us=5_000_000, x=10.0, y=10.0)
    with pytest.raises(EsuavError, match="no tracker 99"):
        ann.delete_tracker(99)
    with pytest.raises(EsuavError, match="two different"):
        ann.merge_uavs(1, 1)
    assert ann.spec == before and len(ann.log.done) == 1
    ann.close()


# -- propagation ------------------------------------------------------------------------------------------
def test_propagation_labels_the_seeded_drones(scene):
    path, ev, gt = scene
    ann = open_ann(path)
    seed_drone(ann, 1, 50_000)
    seed_drone(ann, 2, 50_000)
    job = ann.propagate()
    assert job.wait(60) and job.state == "done"
    lab = ann.labels(0, ev.size)
    after = ev.t >= 50_000
    for k in (1, 2):
        assert iou(lab[after] == k, gt[after] == k) > 0.8
    rows = {r.id: r for r in ann.tracker_rows(500_000)}
    assert rows[1].status == "alive" and rows[1].n_events > 10_000
    uavs = {u.id: u for u in ann.uav_rows()}
    assert uavs[1].n_labelled == int((lab == 1).sum())
    ann.close()


def test_mid_edit_resumes_from_checkpoint_and_equals_a_fresh_run(scene, tmp_path):
    path, ev, _ = scene
    ann = open_ann(path)
    a = seed_drone(ann, 1, 50_000)
    seed_drone(ann, 2, 50_000)
    ann.propagate().wait(60)
    early = {k: ann.forward.blocks[k] for k in range(5)}
    ann.delete_from(a, 650_000)  # block 6 of 100 ms
    assert ann.forward.k_valid <= 7
    ann.wait(60)
    assert all(ann.forward.blocks[k] is early[k] for k in range(5)), "blocks before the edit were recomputed"
    fresh = open_ann(path, project=tmp_path / "fresh.json")
    seed_drone(fresh, 1, 50_000)
    seed_drone(fresh, 2, 50_000)
    fresh.delete_from(1, 650_000)
    fresh.propagate().wait(60)
    lab, lab_fresh = ann.labels(0, ev.size), fresh.labels(0, ev.size)
    assert np.array_equal(lab, lab_fresh)
    assert not np.any(lab[ev.t >= 650_000] == 1)
    ann.close()
    fresh.close()


def test_cancel_keeps_finished_blocks_and_resumes(scene):
    path, ev, _ = scene
    ann = open_ann(path, block_us=20_000)
    seed_drone(ann, 1, 50_000)
    ann.wait(60)
    job = ann.propagate()
    job.cancel()
    job.wait(60)
    assert job.state in ("cancelled", "done")
    ann.propagate().wait(60)
    assert ann.forward.k_valid == ann.forward.n_blocks
    ref = open_ann(path, project=path.with_suffix(".ref.json"), block_us=20_000)
    seed_drone(ref, 1, 50_000)
    ref.propagate().wait(60)
    assert np.array_equal(ann.labels(0, ev.size), ref.labels(0, ev.size))
    ann.close()
    ref.close()


# -- project file ------------------------------------------------------------------------------------------
def test_save_and_resume_exactly(scene):
    path, ev, _ = scene
    ann = open_ann(path)
    seed_drone(ann, 1, 50_000)
    b = seed_drone(ann, 2, 300_000, back=False)
    ann.delete_from(b, 800_000)
    ann.set_view(420_000, 20_000)
    ann.propagate(until_us=700_000).wait(60)
    ann.save()
    lab = ann.labels(0, ev.size)
    project = ann.project_path
    ann.close()
    assert project.name == "scene.h5.esuav.json"
    again = Annotation.open(project, block_us=100_000)
    assert again.spec == ann.spec
    assert (again.view_t_us, again.window_us) == (420_000, 20_000)
    assert [w for w, _, _ in again.log.done] == [w for w, _, _ in ann.log.done]
    again.wait(60)
    assert np.array_equal(again.labels(0, ev.size), lab)
    again.undo()
    assert again.spec.tracker(b).end_us is None
    again.close()


def test_replayed_labels_equal_esuav_label(scene):
    from tracker.label import replay_labels
    from tracker.project import load_project

    path, ev, _ = scene
    ann = open_ann(path)
    a = seed_drone(ann, 1, 300_000)
    seed_drone(ann, 2, 100_000)
    ann.delete_from(a, 900_000)
    ann.propagate(back_to_us=150_000).wait(60)  # tracker 1 also runs backward to 150 ms
    ann.propagate().wait(60)
    assert ann.spec.tracker(a).start_us == 150_000
    ann.save()
    res = replay_labels(load_project(ann.project_path))
    mine = ann.labels(0, ev.size)
    # exactly equal: both feed the events through tracker.replay.SeededRun (same seed placement, and each
    # direction's tracker starts at its first seed, not at the start of the block holding it)
    assert np.array_equal(res.target, mine), int((res.target != mine).sum())
    assert np.array_equal(res.label, (res.target > 0).astype(np.uint8))
    assert (mine[(ev.t >= 150_000) & (ev.t < 300_000)] == 1).sum() > 1000  # the backward part labels
    ann.close()


def test_replay_equality_survives_edits_and_block_size(scene):
    """Edits after a propagation resume from checkpoints; the result still equals a fresh ``esuav label``."""
    from tracker.label import replay_labels
    from tracker.project import load_project

    path, ev, _ = scene
    ann = open_ann(path, block_us=20_000)
    a = seed_drone(ann, 1, 300_000)
    b = seed_drone(ann, 2, 100_000)
    ann.propagate(back_to_us=150_000).wait(60)
    ann.propagate().wait(60)
    ann.delete_from(a, 700_000)   # end moved: resumes from the checkpoint before 700 ms
    uav2 = ann.spec.tracker(b).target
    seed_drone(ann, 2, 520_000, target=uav2)  # a second tracker on drone 2, seeded mid-block
    ann.delete_from(b, 450_000)
    ann.wait(60)
    ann.propagate().wait(60)
    ann.save()
    res = replay_labels(load_project(ann.project_path), chunk_size=7_777)
    mine = ann.labels(0, ev.size)
    assert np.array_equal(res.target, mine), int((res.target != mine).sum())
    assert (mine[(ev.t >= 450_000) & (ev.t < 520_000)] == uav2).sum() == 0  # drone 2 untracked in the gap
    assert (mine[ev.t >= 520_000] == uav2).sum() > 1000
    ann.close()


def test_corrupt_project_is_kept_and_named(scene):
    path, _, _ = scene
    project = path.with_name("scene.h5.esuav.json")
    project.write_text('{"recording": "scene.h5", "trackers": [ {"id": 1,')
    before = project.read_bytes()
    with pytest.raises(EsuavError, match="left untouched") as e:
        Annotation.open(path)
    assert str(project) in str(e.value)
    assert project.read_bytes() == before


def test_project_of_another_recording_is_refused(scene, tmp_path):
    path, _, _ = scene
    ann = open_ann(path)
    seed_drone(ann, 1, 50_000)
    ann.close()
    other = tmp_path / "other.h5"
    make_scene(other, seed=1, drones=(1,))
    before = ann.project_path.read_bytes()
    with pytest.raises(EsuavError, match="made for"):
        Annotation.open(other, project=ann.project_path)
    assert ann.project_path.read_bytes() == before


def test_names_from_the_browser_stay_in_the_folder(tmp_path):
    assert safe_child(tmp_path, "labels.h5") == (tmp_path / "labels.h5").resolve()
    for bad in ("../x.h5", "/etc/passwd", "a/b.h5", "..", "", ".hidden", "x\\..\\y"):
        with pytest.raises(EsuavError):
            safe_child(tmp_path, bad)
    # an export stem of 240 characters: one clear line, not the file system's "name too long" mid-write
    with pytest.raises(EsuavError, match="bytes long"):
        safe_child(tmp_path, "s" * 240 + ".labels.h5")
    assert safe_child(tmp_path, "s" * 180 + ".labels.h5").parent == tmp_path.resolve()


# -- exports and the view ---------------------------------------------------------------------------------
def test_exports_match_the_labels(scene, tmp_path):
    path, ev, _ = scene
    ann = open_ann(path)
    seed_drone(ann, 1, 50_000)
    seed_drone(ann, 2, 50_000)
    ann.propagate().wait(60)
    lab = ann.labels(0, ev.size)
    out = exports.export_all(ann, tmp_path, "scene")
    with EventFile(out["h5"]) as ef:
        assert np.array_equal(ef.read_labels("target"), lab)
        assert np.array_equal(ef.read_labels("label"), (lab > 0).astype(np.uint8))
        assert np.array_equal(ef.read(0, ev.size).t, ev.t)
        assert "blobs" in ef.tables and "boxes" in ef.tables
    z = np.load(out["npz"])
    assert np.array_equal(z["id"], lab) and set(np.unique(z["p"])) <= {-1, 1}
    assert np.array_equal(z["p"] > 0, ev.p > 0) and np.array_equal(z["x"], ev.x)
    rows = np.loadtxt(out["mot"], delimiter=",", dtype=np.int64)
    assert rows.shape[1] == 10
    # independent box of UAV 2 in frame 10 (33.33 ms frames from the first event)
    fr = ((ev.t - ev.t[0]) / (1e5 / 3)).astype(np.int64) + 1
    sel = (fr == 10) & (lab == 2)
    want = [10, 2, ev.x[sel].min(), ev.y[sel].min(), ev.x[sel].max() - ev.x[sel].min() + 1,
            ev.y[sel].max() - ev.y[sel].min() + 1]
    got = rows[(rows[:, 0] == 10) & (rows[:, 1] == 2)][0, :6]
    assert got.tolist() == want
    ann.close()


def test_render_colours_and_zoom():
    x = np.array([3, 5, 7], np.uint16)
    y = np.array([2, 4, 6], np.uint16)
    p = np.array([1, 0, 1], np.uint8)
    tgt = np.array([0, 0, 2], np.int32)
    img = render_events(x, y, p, tgt, width=16, height=12)
    assert img.shape == (12, 16, 3)
    assert tuple(img[2, 3]) == ON_RGB and tuple(img[4, 5]) == OFF_RGB and tuple(img[6, 7]) == uav_colour(2)
    assert (img.reshape(-1, 3) != img[0, 0]).any(axis=1).sum() == 3
    # a labelled event is never hidden by a later background event on the same pixel
    img = render_events(np.array([3, 3], np.uint16), np.array([2, 2], np.uint16), np.array([1, 1], np.uint8),
                        np.array([1, 0], np.int32), width=16, height=12)
    assert tuple(img[2, 3]) == uav_colour(1)
    # zoom 4 around (6, 5): each sensor px becomes a 4x4 block
    vp = Viewport(zoom=4).centred(6, 5, 16, 12)
    img = render_events(x, y, p, tgt, width=16, height=12, viewport=vp)
    u0, v0 = (5 - vp.x0) * 4, (4 - vp.y0) * 4
    assert (img[v0:v0 + 4, u0:u0 + 4] == OFF_RGB).all()
    assert tuple(img[v0 + 4, u0 + 4]) != OFF_RGB


def test_viewport_maps_plane_points_back_to_sensor_pixels():
    vp = Viewport(zoom=4, scale=2).centred(100, 50, 160, 120)
    # the plane spans the sensor size; a point u on it shows sensor px x0 + u / zoom
    for x, y in ((100.3, 50.7), (vp.x0 + 0.5, vp.y0 + 0.5)):
        u, v = (x - vp.x0) * 4, (y - vp.y0) * 4
        assert np.allclose(vp.to_sensor(u, v), (x, y))


def test_spec_cut_at_or_before_seed_deletes():
    sensor = S.Sensor(W, H, T0, 1_000_000)
    spec, _, tid = S.add_seed(S.Spec(), sensor, t_us=5000, x=1.0, y=1.0)
    spec2, t_aff = S.delete_from(spec, sensor, tid, 5000)
    assert spec2.trackers == () and t_aff == 5000
