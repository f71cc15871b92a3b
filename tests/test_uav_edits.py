"""Ending and deleting automatic blobs of the UAV layer (``uavs[].auto_edits``, tracker/uav/edits.py): the kernel,
the project rules, the annotator's undoable edit and its equality with ``esuav label``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import write_event_file
from tracker.label import replay_labels
from tracker.project import load_project, project_from_json
from tracker.uav.edits import AutoEdit, parse_auto_edits, spawn_us_of
from tracker.uav.options import UavOptions
from tracker.uav.state import is_auto_id
from tracker.uav.tracker import UavTracker

from test_uav import H, W, _project, _run, fade_scene


def _fade_run(edits=()):
    ev, src = fade_scene()
    trk = UavTracker(width=W, height=H, uavs={1: UavOptions(auto_edits=tuple(edits))})
    trk.seed(blob_id=1, target=1, t_us=0, x=100.0, y=200.0)
    assign, lab, tgt = _run(trk, ev)
    return ev, src, trk, assign, lab


@pytest.fixture(scope="module")
def fade_ref():
    ev, src, trk, assign, lab = _fade_run()
    auto = [int(b) for b in np.unique(assign[assign > 0]) if is_auto_id(int(b))]
    assert len(auto) == 1  # the re-acquisition after the fade
    bid = auto[0]
    smp = trk.samples()
    first = int(smp["t_us"][smp["blob_id"] == bid].min())
    slot = trk.slot_of(bid)
    return ev, src, assign, lab, bid, first, int(trk.state.t_start[slot])


def test_spawn_tick_from_first_sample_is_the_blobs_start(fade_ref):
    *_, first, t_start = fade_ref
    assert spawn_us_of(first, 1) == t_start and t_start % 2000 == 0
    assert 450_000 <= t_start < 470_000  # it came back at 450 ms


def test_ending_an_auto_blob_frees_its_later_events_and_changes_nothing_before(fade_ref):
    ev, src, assign, lab, bid, _, spawn = fade_ref
    end = spawn + 100_000
    _, _, _, a2, lab2 = _fade_run([AutoEdit(1, spawn, end)])
    before = ev.t < end
    assert np.array_equal(a2[before], assign[before]) and np.array_equal(lab2[before], lab[before])
    assert (assign[~before] == bid).sum() > 500
    assert not np.any(a2[~before] == bid)  # none of its events after the end is that blob's
    # the UAV goes on by its rules: a later blob of the same UAV takes the drone again
    later = np.unique(a2[~before & (a2 > 0)])
    assert later.size and all(is_auto_id(int(b)) and int(b) != bid for b in later)


def test_deleting_an_auto_blob_gives_it_no_event_and_no_sample(fade_ref):
    ev, src, assign, lab, bid, _, spawn = fade_ref
    _, _, trk, a2, _ = _fade_run([AutoEdit(1, spawn, spawn)])
    assert not np.any(a2 == bid)
    assert not np.any(trk.samples()["blob_id"] == bid)
    before = ev.t < spawn
    assert np.array_equal(a2[before], assign[before])
    # an edit of another tick (none spawns there) changes nothing
    _, _, _, a3, _ = _fade_run([AutoEdit(1, spawn - 20_000, spawn - 20_000), AutoEdit(-1, spawn, spawn)])
    assert np.array_equal(a3, assign)


@pytest.mark.parametrize("edits, msg", [
    ({"spawn_us": 1}, "must be a list"),
    ([{"spawn_us": 3000, "end_us": 4000}], "is not a UAV tick"),
    ([{"spawn_us": 4000, "end_us": 2000}], "end_us 2000 is before its spawn_us 4000"),
    ([{"spawn_us": 4000, "end_us": 6000, "direction": -1}], "end_us 6000 is after its spawn_us 4000"),
    ([{"spawn_us": 4000, "end_us": 4000}, {"spawn_us": 4000, "end_us": 8000}], "a second edit"),
    ([{"spawn_us": 4000, "end_us": 4000, "direction": 2}], "direction must be 1 or -1"),
    ([{"spawn_us": 4000}], "end_us is missing"),
    ([{"spawn_us": 4000.5, "end_us": 5000}], "spawn_us must be an integer"),
    ([{"spawn_us": 4000, "end_us": 4000, "why": 1}], "unknown key 'why'"),
    ([{"spawn_us": 2_000_000_000, "end_us": 2_000_000_000}], "outside the recording"),
])
def test_bad_auto_edits_exit_2_and_leave_the_project(tmp_path, capsys, edits, msg):
    ev, _ = fade_scene()
    rec = tmp_path / "r.h5"
    write_event_file(rec, ev.slice(0, 2000), width=W, height=H)
    pj = tmp_path / "p.json"
    d = _project(rec, [{"target": 1, "auto_edits": edits}], t0=int(ev.t[0]))
    pj.write_text(json.dumps(d))
    before = pj.read_bytes()
    out = tmp_path / "out.h5"
    assert main(["label", str(pj), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err and "auto_edits" in err, err
    assert pj.read_bytes() == before and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "r.h5"]


def test_parse_auto_edits_sorts_and_round_trips():
    got = parse_auto_edits([{"spawn_us": 8000, "end_us": 9000}, {"spawn_us": 4000, "end_us": 0, "direction": -1}])
    assert got == (AutoEdit(-1, 4000, 0), AutoEdit(1, 8000, 9000))
    assert parse_auto_edits([e.to_json() for e in got]) == got
    assert got[0].to_json() == {"spawn_us": 4000, "end_us": 0, "direction": -1} and not got[0].deleted
    with pytest.raises(EsuavError, match="must be a list"):
        UavOptions.from_dict({"target": 1, "auto_edits": "x"})


def test_annotator_delete_and_end_auto_blob_undo_redo_and_replay(tmp_path, fade_ref):
    """Deleting / ending an automatic blob in the annotator is an undoable edit stored in the project; undo gives
    the exact labels back; the saved project replays (``esuav label``) to the annotator's labels."""
    from annotator.model import Annotation
    from annotator.source import EventSource

    ev, src, assign, _, bid, _, spawn = fade_ref
    rec = tmp_path / "f.h5"
    write_event_file(rec, ev, width=W, height=H)
    pj = tmp_path / "f.h5.esuav.json"
    ann = Annotation(EventSource.open(rec), project_path=pj, block_us=100_000)
    ann.add_seed(t_us=int(ev.t[0]), x=100.0, y=200.0)
    ann.propagate().wait(120)
    base = ann.labels(0, ev.size).copy()
    # the annotator's labels are the plain replay's (same seeds), the automatic blob found by its spawn tick
    assert np.array_equal(base > 0, replay_labels(load_project(pj)).label > 0)
    (row,) = [r for r in ann.auto_rows() if r.id == bid]
    assert row.seed_us == spawn and ann.auto_blob_name(bid) == (1, 1, spawn)

    def labels():
        ann.wait(120)
        ann.propagate().wait(120)
        return ann.labels(0, ev.size).copy()

    ann.delete_auto_blob(bid)
    deleted = labels()
    saved = json.loads(pj.read_text())
    assert saved["uavs"] == [{"target": 1, "auto_edits": [{"spawn_us": spawn, "end_us": spawn}]}]
    assert not any(r.id == bid for r in ann.auto_rows())
    assert np.array_equal(replay_labels(load_project(pj), chunk_size=7_777).target, deleted)
    assert ann.undo().startswith("delete automatic blob")
    assert np.array_equal(labels(), base)
    assert "uavs" not in json.loads(pj.read_text())
    ann.redo()
    assert np.array_equal(labels(), deleted)
    ann.undo()
    labels()
    end = spawn + 100_000
    ann.end_auto_blob(bid, end)
    ended = labels()
    res = replay_labels(load_project(pj), chunk_size=9_999)
    assert np.array_equal(res.target, ended)
    late = ev.t >= end
    assert np.array_equal(ended[~late], base[~late])
    assert not np.any(res.tracks["blob_id"][res.tracks["t_us"] >= end] == bid)
    (row,) = [r for r in ann.auto_rows() if r.id == bid]
    assert row.end_us == end and row.last_us < end
    ann.close()
    # reopened, the edit and its undo log are there
    ann = Annotation.open(pj)
    assert ann.spec.auto_edits == ((1, AutoEdit(1, spawn, end)),)
    ann.wait(120)
    ann.propagate().wait(120)
    assert np.array_equal(ann.labels(0, ev.size), ended)
    ann.undo()
    assert ann.spec.auto_edits == ()
    ann.close()


def test_project_with_auto_edits_keeps_the_field(tmp_path):
    d = _project("r.h5", [{"target": 1, "auto_edits": [{"spawn_us": 4000, "end_us": 4000}], "class": "drone"}])
    proj = project_from_json(d)
    assert proj.uav_options()[1].auto_edits == (AutoEdit(1, 4000, 4000),)
    assert proj.to_json()["uavs"] == d["uavs"]


def test_panel_state_and_choices_follow_the_model(tmp_path, fade_ref):
    """What the UAV layer panel shows (annotator/uav_panel.py), computed from the model: the switch and options,
    the automatic blobs with their spawn ticks, the deleted ones (restorable) after a delete."""
    from annotator.model import Annotation
    from annotator.source import EventSource
    from annotator.uav_panel import auto_choices, layer_state

    ev, *_, bid, _, spawn = fade_ref
    rec = tmp_path / "f.h5"
    write_event_file(rec, ev, width=W, height=H)
    ann = Annotation(EventSource.open(rec), project_path=tmp_path / "p.json", block_us=100_000)
    tid = ann.add_seed(t_us=int(ev.t[0]), x=100.0, y=200.0)
    k = ann.spec.tracker(tid).target
    assert layer_state(ann, k).enabled and layer_state(ann, k).max_coast_ms == UavOptions().max_coast_us / 1e3
    ann.propagate().wait(120)
    (c,) = auto_choices(ann, k, t0_us=0)
    assert (c.blob_id, c.spawn_us, c.direction, c.end_us) == (bid, spawn, 1, None)
    assert c.label.startswith(f"spawned {spawn / 1e3:.1f} ms")
    ann.delete_auto_blob(bid)
    ann.wait(120)
    ann.propagate().wait(120)
    got = {(x.spawn_us, x.blob_id) for x in auto_choices(ann, k)}
    assert (spawn, None) in got and all(b != bid for _, b in got)
    assert [x.label for x in auto_choices(ann, k) if x.blob_id is None][0].endswith("deleted")
    ann.restore_auto_blob(k, spawn)
    ann.wait(120)
    ann.propagate().wait(120)
    assert [(x.blob_id, x.spawn_us) for x in auto_choices(ann, k)] == [(bid, spawn)]
    ann.set_uav_options(k, enabled=False, max_coast_us=50_000)
    assert layer_state(ann, k) == type(layer_state(ann, k))(False, 50.0, UavOptions().max_blobs)
    ann.wait(120)
    ann.propagate().wait(120)
    assert auto_choices(ann, k) == []
    with pytest.raises(EsuavError, match="undoable"):
        ann.set_uav_options(k, auto_edits=[])
    ann.close()


def test_uav_hotkeys_leave_the_camera_and_the_other_hotkeys_alone():
    from annotator.app import HOTKEYS, VISER_CAMERA_KEYS
    from annotator.panels import REVIEW_HOTKEYS
    from annotator.uav_panel import UAV_HOTKEYS

    mine = {(k.upper(), m) for k, m in UAV_HOTKEYS.values()}
    others = {(k.upper(), m) for k, m in {**HOTKEYS, **REVIEW_HOTKEYS}.values()}
    assert not mine & others and not {k for k, m in mine if m is None} & VISER_CAMERA_KEYS


def test_backward_auto_blob_delete_replays(tmp_path):
    """A tracker propagated backward (``start_us``) re-acquires the drone before its fade with a backward automatic
    blob; deleting it stores ``direction: -1`` and ``esuav label`` replays the annotator's labels."""
    from annotator.model import Annotation
    from annotator.source import EventSource

    ev, src = fade_scene()
    rec = tmp_path / "f.h5"
    write_event_file(rec, ev, width=W, height=H)
    pj = tmp_path / "p.json"
    ann = Annotation(EventSource.open(rec), project_path=pj, block_us=100_000)
    t = 700_000  # the drone after its fade: (153, 203) px at 450 ms, (60, -30) px/s
    ann.add_seed(t_us=t, x=153 + 60 * 0.25, y=203 - 30 * 0.25)
    ann.propagate(back_to_us=int(ev.t[0])).wait(120)
    back = [r for r in ann.auto_rows() if r.seed_us > r.first_us]
    assert back and 250_000 < back[0].seed_us <= 300_000  # re-acquired (going back in time) where it faded
    base = ann.labels(0, ev.size).copy()
    assert ann.delete_auto_blob(back[0].id) == (1, -1, back[0].seed_us)
    ann.wait(120)
    ann.propagate().wait(120)
    mine = ann.labels(0, ev.size)
    assert json.loads(pj.read_text())["uavs"] == [
        {"target": 1, "auto_edits": [{"spawn_us": back[0].seed_us, "end_us": back[0].seed_us, "direction": -1}]}]
    res = replay_labels(load_project(pj), chunk_size=7_777)
    assert np.array_equal(res.target, mine)
    assert not np.any(res.tracks["blob_id"] == back[0].id)
    assert np.array_equal(mine[ev.t >= back[0].seed_us], base[ev.t >= back[0].seed_us])  # later: unchanged
    ann.undo()
    ann.wait(120)
    ann.propagate().wait(120)
    assert np.array_equal(ann.labels(0, ev.size), base)
    ann.close()


def test_uav_options_take_edits_as_project_dicts():
    o = UavOptions(auto_edits=[{"spawn_us": 6000, "end_us": 8000}, {"spawn_us": 2000, "end_us": 2000}])
    assert o.auto_edits == (AutoEdit(1, 2000, 2000), AutoEdit(1, 6000, 8000)) and hash(o)
    with pytest.raises(EsuavError, match="not a UAV tick"):
        UavOptions(auto_edits=[{"spawn_us": 1, "end_us": 1}])
