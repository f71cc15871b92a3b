"""The project schema (tracker.schema) in every tool, and the annotator's round trip of fields it does not own.

* A project with every optional field (seed scales, backward limits, per-tracker ``extra``, keys of other tools
  at every level, ``params``, ``uavs``, other keys of ``extra``) opened in the annotator, edited once and saved
  keeps every other field; the annotator's labels of it equal ``esuav label``'s.
* Each bad field gives one line naming it, exit 2, and leaves the file byte-identical (sha256) in
  ``esuav label``, the annotator (model and command) and ``esuav dataset check``.
"""

from __future__ import annotations

import copy
import hashlib
import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import write_event_file
from tracker import schema
from tracker.label import replay_labels
from tracker.project import load_project, project_from_json, recording_fingerprint
from tracker.testing import GaussBlob, blob_scene

from annotator import project_file
from annotator.app import AnnotatorApp
from annotator.model import WINDOW_MAX_US, Annotation

W, H = 160, 120
BLOBS = [GaussBlob(x0=30, y0=60, vx=120, vy=10, s1=2.0, s2=1.5, rate=20_000, target=1),
         GaussBlob(x0=130, y0=25, vx=-60, vy=15, s1=2.5, s2=2.0, rate=20_000, target=2)]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    d = tmp_path_factory.mktemp("schema")
    ev, _ = blob_scene(BLOBS, width=W, height=H, duration_us=600_000, noise_rate=20_000, seed=5)
    path = d / "rec.h5"
    write_event_file(path, ev, width=W, height=H)
    return path, ev


def full_project(path, ev) -> dict:
    """A valid project that uses every optional field, and keys no tool of this toolkit knows."""
    (x1, y1), (x2, y2) = (BLOBS[0].centre(200_000), BLOBS[1].centre(100_000))
    return {
        "version": 1,
        "recording": path.name,
        "recording_fingerprint": recording_fingerprint(path, n_events=ev.size),
        "params": {"support_gate": 8.0},
        "trackers": [
            {"id": 1, "target": 1, "seed": {"t_us": 200_000, "x": float(x1), "y": float(y1), "p": "other tool"},
             "end_us": 550_000, "start_us": 50_000, "l1": 2.5, "l2": 1.5, "extra": {"reviewed": True},
             "tool_key": [1, 2]},
            {"id": 7, "target": 2, "seed": {"t_us": 100_000, "x": float(x2), "y": float(y2)}, "end_us": None,
             "l1": 3.0, "l2": 2.0, "extra": {"by": "another tool"}},
        ],
        "uavs": [{"target": 1, "class": "drone", "tags": ["hovering"], "propagation": {"on": True}},
                 {"target": 2, "class": "bird", "colour": "red"}],
        "extra": {"review": {"done": [1]}, "other_tool": 3},
        "comment": "a top-level key of another tool",
    }


def write(path, d) -> str:
    path.write_text(json.dumps(d, indent=1))
    return sha(path)


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_minimal_schema_reads_and_round_trips():
    d = {"recording": "path/to/recording.raw",
         "trackers": [{"id": 1, "target": 1, "seed": {"t_us": 1500000, "x": 640.0, "y": 300.0}, "end_us": None}]}
    p = project_from_json(d)
    assert p.trackers[0].t_us == 1500000 and p.uavs is None and p.other == {}
    assert project_from_json(p.to_json()).to_json() == p.to_json() == {"version": 1, **d, "extra": {}}


def test_every_field_survives_an_annotator_edit(rec, tmp_path):
    path, ev = rec
    (tmp_path / path.name).symlink_to(path)
    pj = tmp_path / "p.json"
    before = full_project(path, ev)
    write(pj, before)
    ann = Annotation.open(pj, block_us=100_000)
    assert ann.spec.tracker(1).l1 == 2.5 and ann.spec.tracker(7).extra == {"by": "another tool"}
    ann.delete_from(7, 450_000)  # one edit: tracker 7 ends at 450 ms
    ann.wait(120)
    ann.close()
    after = json.loads(pj.read_text())
    assert after["extra"].pop("annotator")["next_tracker"] == 8  # the annotator's own state
    assert after["trackers"][1] == {**before["trackers"][1], "end_us": 450_000}
    after["trackers"][1]["end_us"] = None
    assert after == before


def test_annotator_labels_equal_esuav_label_with_scales_and_backward_limits(rec, tmp_path):
    path, ev = rec
    (tmp_path / path.name).symlink_to(path)
    pj = tmp_path / "p.json"
    write(pj, full_project(path, ev))
    ann = Annotation.open(pj, block_us=50_000)
    ann.propagate().wait(120)
    mine = ann.labels(0, ev.size)
    ann.close()
    res = replay_labels(load_project(pj), chunk_size=9_999)
    assert np.array_equal(res.target, mine), int((res.target != mine).sum())
    assert (mine[ev.t < 200_000] == 1).sum() > 1000  # tracker 1's backward part (from 50 ms) labels
    # the scales matter: other scales give other labels (so the annotator really replays them)
    d = full_project(path, ev)
    d["trackers"][0].update(l1=9.0, l2=9.0)
    write(pj, d)
    assert not np.array_equal(replay_labels(load_project(pj)).target, mine)


def _set(*keys, value):
    def f(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return f


BAD = {  # mutation of full_project -> what the one-line error names
    "seed x off the sensor": (_set("trackers", 0, "seed", "x", value=1e9), "trackers[0] (tracker 1).seed"),
    "seed x negative": (_set("trackers", 0, "seed", "x", value=-0.5), "trackers[0] (tracker 1).seed"),
    "seed y at the height": (_set("trackers", 1, "seed", "y", value=float(H)), "trackers[1] (tracker 7).seed"),
    "seed before the recording": (_set("trackers", 1, "seed", "t_us", value=-5), "(tracker 7).seed.t_us"),
    "seed after the recording": (_set("trackers", 1, "seed", "t_us", value=10**9), "(tracker 7).seed.t_us"),
    "seed x not a number": (_set("trackers", 0, "seed", "x", value="a"), "trackers[0].seed.x"),
    "seed x NaN": (_set("trackers", 0, "seed", "x", value=float("nan")), "trackers[0].seed.x"),
    "seed t not an integer": (_set("trackers", 0, "seed", "t_us", value=1.5), "trackers[0].seed.t_us"),
    "seed without y": (lambda d: d["trackers"][0]["seed"].pop("y"), "trackers[0].seed.y"),
    "id 1e30": (_set("trackers", 0, "id", value=1e30), "trackers[0].id"),
    "id negative": (_set("trackers", 0, "id", value=-3), "trackers[0].id"),
    "id a string": (_set("trackers", 0, "id", value="1"), "trackers[0].id"),
    "duplicate id": (_set("trackers", 1, "id", value=1), "trackers[1].id"),
    "target 1e30": (_set("trackers", 0, "target", value=1e30), "trackers[0].target"),
    "target zero": (_set("trackers", 0, "target", value=0), "trackers[0].target"),
    "target a boolean": (_set("trackers", 0, "target", value=True), "trackers[0].target"),
    "end 1e30": (_set("trackers", 0, "end_us", value=1e30), "trackers[0].end_us"),
    "end before seed": (_set("trackers", 0, "end_us", value=100_000), "trackers[0].end_us"),
    "start after seed": (_set("trackers", 0, "start_us", value=300_000), "trackers[0].start_us"),
    "start -1e30": (_set("trackers", 0, "start_us", value=-1e30), "trackers[0].start_us"),
    "scale negative": (_set("trackers", 0, "l1", value=-1.0), "trackers[0].l1"),
    "scale larger than the sensor": (_set("trackers", 0, "l2", value=1e6), "(tracker 1).l2"),
    "tracker extra not an object": (_set("trackers", 0, "extra", value=[1]), "trackers[0].extra"),
    "tracker not an object": (_set("trackers", 1, value=5), "trackers[1]"),
    "trackers not a list": (_set("trackers", value={}), "trackers"),
    "extra not an object": (_set("extra", value=5), "extra"),
    "unknown parameter": (_set("params", value={"nope": 1}), "params"),
    "parameter not a number": (_set("params", value={"gate": "x"}), "params"),
    "version 2": (_set("version", value=2), "version"),
    "fingerprint size": (lambda d: d["recording_fingerprint"].update(size=5), "recording_fingerprint.size"),
    "fingerprint count a string": (_set("recording_fingerprint", "n_events", value="abc"),
                                   "recording_fingerprint.n_events"),
    "fingerprint count": (_set("recording_fingerprint", "n_events", value=12), "n_events"),
    "uav without tracker": (_set("uavs", 0, "target", value=5), "uavs[0].target"),
    "uav twice": (_set("uavs", 1, "target", value=1), "uavs[1].target"),
    "uav class": (_set("uavs", 0, "class", value="plane"), "uavs[0].class"),
    "uav tags": (_set("uavs", 0, "tags", value="hovering"), "uavs[0].tags"),
    "uavs not a list": (_set("uavs", value={"target": 1}), "uavs"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_field_is_named_and_the_file_untouched(rec, tmp_path, case, capsys):
    path, ev = rec
    (tmp_path / path.name).symlink_to(path)
    d = copy.deepcopy(full_project(path, ev))
    mutate, field = BAD[case]
    mutate(d)
    pj = tmp_path / "p.json"
    digest = write(pj, d)
    out = tmp_path / "out.h5"
    for argv in (["label", str(pj), "--out", str(out)], ["annotate", str(pj), "--port", "0"]):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        want = "size" if argv[0] == "annotate" and case == "fingerprint size" else field
        assert want in err and "p.json" in err, (want, err)
        assert sha(pj) == digest
    with pytest.raises(EsuavError, match="left untouched"):
        Annotation.open(pj)
    assert sha(pj) == digest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json", path.name]


def test_dataset_check_names_the_bad_field(rec, tmp_path):
    path, ev = rec
    seq = tmp_path / "seq"
    seq.mkdir()
    write_event_file(seq / "labels.h5", ev, width=W, height=H, label=np.zeros(ev.size, np.uint8),
                     target=np.zeros(ev.size, np.int32))
    d = full_project(path, ev)
    write(seq / "project.json", d)
    from dataset.build import check_dataset

    assert check_dataset(tmp_path) == []
    d["trackers"][1]["seed"]["t_us"] = 700_000  # after the last event
    digest = write(seq / "project.json", d)
    probs = [str(p) for p in check_dataset(tmp_path)]
    assert len(probs) == 1 and probs[0].startswith("seq/project.json: project: trackers[1] (tracker 7).seed.t_us"), probs
    assert sha(seq / "project.json") == digest


def test_the_annotator_never_saves_an_invalid_project(rec, tmp_path):
    path, ev = rec
    pj = tmp_path / "p.json"
    (tmp_path / path.name).symlink_to(path)
    digest = write(pj, full_project(path, ev))
    d = project_file.load(pj)
    bad = d["spec"].trackers[0].__class__(3, 1, 100_000, float(W), 10.0)  # x = W lies off the sensor
    spec = d["spec"].__class__(d["spec"].trackers + (bad,), d["spec"].targets, 4, 3)
    info = {"width": W, "height": H, "t_start_us": int(ev.t[0]), "t_end_us": int(ev.t[-1]), "n_events": ev.size}
    with pytest.raises(EsuavError, match=r"trackers\[2\] \(tracker 3\).seed"):
        project_file.dump(pj, recording=path, recording_info=info, spec=spec, base=d["project"])
    assert sha(pj) == digest


def test_out_of_range_session_is_clamped_with_a_notice(rec, tmp_path):
    path, ev = rec
    (tmp_path / path.name).symlink_to(path)
    pj = tmp_path / "p.json"
    d = full_project(path, ev)
    d["extra"]["annotator"] = {"session": {"t_us": 10**12, "window_us": 10**9, "forward_until_us": -5}}
    digest = write(pj, d)
    ann = Annotation.open(pj, block_us=100_000)
    assert sha(pj) == digest  # opening writes nothing
    t0, t1 = ann.source.t_start_us, ann.source.t_end_us
    assert (ann.view_t_us, ann.window_us, ann.forward_until_us) == (t1, WINDOW_MAX_US, t0)
    assert len(ann.notices) == 3 and "view time 1000000000000 us" in ann.notices[0]
    app = AnnotatorApp(ann, port=0)  # the page starts, and says what was corrected
    try:
        assert "view time" in app.notice_md.content and "window" in app.notice_md.content
        assert app.t_slider.value == app.duration_ms
    finally:
        app.stop()
        ann.close()
    saved = json.loads(pj.read_text())["extra"]["annotator"]["session"]
    assert saved == {"t_us": t1, "window_us": WINDOW_MAX_US, "forward_until_us": t0}


def test_uav_rules_can_be_added(monkeypatch):
    def propagation(v):
        if not isinstance(v, dict) or set(v) - {"on"}:
            raise ValueError(f"unknown propagation options {v!r}")

    monkeypatch.setitem(schema.UAV_FIELDS, "propagation", propagation)
    d = {"recording": "r.h5", "trackers": [{"id": 1, "target": 1, "seed": {"t_us": 0, "x": 1.0, "y": 1.0}}],
         "uavs": [{"target": 1, "propagation": {"on": True}, "note": object()}]}
    assert project_from_json(d).uavs == d["uavs"]  # keys without a rule are kept as they are
    d["uavs"][0]["propagation"] = {"speed": 3}
    with pytest.raises(EsuavError, match=r"uavs\[0\]\.propagation: unknown propagation options"):
        project_from_json(d)
