"""Dataset mode (annotator.dataset_mode) and per-UAV attributes (annotator.attributes): the list with status,
broken sequences listed with their problem, open / next / previous, export where esuav dataset build reads it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.build import build_dataset, check_dataset
from dataset.errors import EsuavError
from dataset.eventfile import EventFile, write_event_file
from tracker.label import replay_labels
from tracker.project import load_project
from tracker.testing import GaussBlob, blob_scene

from annotator import dataset_mode as DM
from annotator.attributes import meta_of, with_attributes
from annotator.model import Annotation

W, H = 240, 180


def _recording(folder, seed):
    folder.mkdir()
    blobs = [GaussBlob(x0=60, y0=90, vx=120, vy=10, rate=5000, target=1)]
    ev, _ = blob_scene(blobs, width=W, height=H, duration_us=400_000, noise_rate=20_000, seed=seed)
    write_event_file(folder / "recording.h5", ev, width=W, height=H)
    return ev, blobs[0]


@pytest.fixture()
def dataset(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    scenes = {n: _recording(root / n, i) for i, n in enumerate(("s1", "s2", "s3"))}
    (root / "broken").mkdir()
    (root / "broken" / "recording.h5").write_bytes(b"x")
    (root / "broken" / "project.json").write_text("{oops")
    (root / "two").mkdir()
    for ext in ("h5", "raw"):
        (root / "two" / f"recording.{ext}").write_bytes(b"")
    (root / "notes").mkdir()
    return root, scenes


def test_list_status_problems_and_navigation(dataset):
    root, _ = dataset
    es = {e.name: e for e in DM.list_dataset(root)}
    assert sorted(es) == ["broken", "s1", "s2", "s3", "two"]
    assert all(es[n].status == DM.NOT_STARTED and es[n].openable for n in ("s1", "s2", "s3"))
    assert "project.json" in es["broken"].problem and "JSON" in es["broken"].problem
    assert "several recordings" in es["two"].problem
    with pytest.raises(EsuavError, match="cannot open broken"):
        DM.open_entry(es["broken"])
    sess = DM.DatasetSession(root)
    assert sess.neighbour(+1).name == "s1" and sess.neighbour(-1).name == "s3"
    sess.current = "s2"
    assert sess.neighbour(+1).name == "s3" and sess.neighbour(-1).name == "s1"
    sess.current = "s3"
    with pytest.raises(EsuavError, match="last sequence"):
        sess.neighbour(+1)
    with pytest.raises(EsuavError, match="not a dataset folder"):
        DM.list_dataset(root / "nope")
    with pytest.raises(EsuavError, match="no sequence"):
        DM.list_dataset(root / "notes")


def test_annotate_export_and_build(dataset):
    root, scenes = dataset
    e = DM.DatasetSession(root).get("s1")
    ev, blob = scenes["s1"]
    ann = DM.open_entry(e)
    try:
        t0 = int(ev.t[0]) + 20_000
        x, y = blob.centre(t0)
        ann.add_seed(t_us=t0, x=float(x), y=float(y))
        uav = ann.spec.trackers[0].target
        ann.set_uav_attributes(uav, cls="drone", tags=["linear flight", "hovering"])
        with pytest.raises(EsuavError, match="tags must be"):
            ann.set_uav_attributes(uav, tags=["spinning"])
        with pytest.raises(EsuavError, match="no UAV 7"):
            ann.set_uav_attributes(7, cls="bird")
        ann.propagate()
        assert ann.wait(300)
        assert DM.entry(e.folder).status == DM.IN_PROGRESS
        res = DM.export_entry(ann, e)
    finally:
        ann.close()
    assert res["n_uavs"] == 1 and res["n_labelled"] > 500
    # the labels are the project's replay, the attributes are in the project and meta.json
    proj = load_project(e.project)
    with EventFile(e.folder / "labels.h5") as ef:
        assert np.array_equal(ef.read_labels("target"), replay_labels(proj).target)
    assert proj.uavs == [{"target": 1, "class": "drone", "tags": ["hovering", "linear flight"]}]
    meta = json.loads((e.folder / "meta.json").read_text())
    assert meta == {"uavs": [{"target": 1, "class": "drone", "tags": ["hovering", "linear flight"]}],
                    "motion": ["hovering", "linear flight"]}
    listed = DM.entry(e.folder)
    assert listed.n_labelled == res["n_labelled"] and listed.n_uavs == 1
    st = proj.extra["review_status"]
    assert listed.status == (DM.REVIEWED if st["done"] else DM.IN_PROGRESS)

    # deciding every problem makes it reviewed; a later edit makes it in progress again
    ann = DM.open_entry(listed)
    try:
        from annotator.review import ReviewQueue

        ann.wait()
        q = ReviewQueue(ann)
        q.refresh(force=True)
        for p in list(q.open()):
            q.decide("dismissed", p)
        DM.summarise(ann)
        assert DM.entry(e.folder).status == DM.REVIEWED
        ann.add_seed(t_us=t0 + 100_000, x=100.0, y=100.0)
        assert DM.entry(e.folder).status == DM.IN_PROGRESS
        ann.undo()
    finally:
        ann.close()

    # esuav dataset build reads the exported sequence: its motion types come from meta.json
    for n in ("broken", "two", "s2", "s3"):
        import shutil

        shutil.rmtree(root / n)
    b = build_dataset(root, plots=False)
    seq = b.manifest["sequences"][0]
    assert seq["name"] == "s1" and seq["motion_source"] == "meta.json"
    assert seq["motion"] == ["hovering", "linear flight"] and seq["uav_count"] == 1
    assert check_dataset(root) == []


def test_project_uavs_survive_other_tools_and_bad_entries_are_refused(tmp_path):
    _recording(tmp_path / "s", 0)
    rec = tmp_path / "s" / "recording.h5"
    ann = Annotation.open(rec, project=tmp_path / "s" / "project.json")
    try:
        ann.add_seed(t_us=int(ann.source.t_start_us) + 1000, x=60.0, y=90.0)
        ann.set_uav_attributes(1, cls="bird")
    finally:
        ann.close()
    d = json.loads((tmp_path / "s" / "project.json").read_text())
    assert d["uavs"] == [{"target": 1, "class": "bird"}]
    d["uavs"][0]["other_tool_setting"] = 3  # a key someone else wrote is kept
    (tmp_path / "s" / "project.json").write_text(json.dumps(d))
    ann = Annotation.open(rec, project=tmp_path / "s" / "project.json")
    try:
        ann.set_uav_attributes(1, tags=["entry/exit"])
    finally:
        ann.close()
    d = json.loads((tmp_path / "s" / "project.json").read_text())
    assert d["uavs"] == [{"target": 1, "class": "bird", "other_tool_setting": 3, "tags": ["entry/exit"]}]
    assert meta_of(d["uavs"]) == {"uavs": [{"target": 1, "class": "bird", "tags": ["entry/exit"]}]}  # not a drone
    d["uavs"][0]["class"] = "plane"
    (tmp_path / "s" / "project.json").write_text(json.dumps(d))
    before = (tmp_path / "s" / "project.json").read_bytes()
    with pytest.raises(EsuavError, match=r"uavs\[0\]\.class: must be one of"):
        Annotation.open(rec, project=tmp_path / "s" / "project.json")
    assert (tmp_path / "s" / "project.json").read_bytes() == before
    with pytest.raises(EsuavError, match="duplicate"):
        from annotator.attributes import check_entries

        check_entries([{"target": 1}, {"target": 1}])
    assert with_attributes([], 2, cls="other") == [{"target": 2, "class": "other"}]


def test_annotate_refuses_a_folder_without_sequences(dataset, capsys):
    from dataset.cli import main

    root, _ = dataset
    assert main(["annotate", str(root / "notes")]) == 2
    assert "no sequence in this folder" in capsys.readouterr().err
    assert main(["annotate", str(root), "--project", str(root / "p.json")]) == 2
    assert "--project does not apply" in capsys.readouterr().err
