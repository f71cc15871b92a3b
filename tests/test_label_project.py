"""Annotation projects and ``esuav label``: replay, determinism, backward seeds, and bad input."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile, write_event_file
from tracker.label import replay_labels
from tracker.project import (Project, TrackerSeed, load_project, project_from_json, recording_fingerprint,
                             save_project)
from tracker.testing import GaussBlob, blob_scene, drone_blobs, event_iou

W, H = 640, 480


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("label")
    blobs = drone_blobs(x0=100, y0=200, vx=300, vy=20, target=1, rate=5000) + [
        GaussBlob(x0=500, y0=100, vx=-150, vy=150, s1=4, s2=2.5, rate=8000, target=2)]
    ev, src = blob_scene(blobs, width=W, height=H, duration_us=1_000_000, noise_rate=2e5, seed=21)
    rec = d / "rec.h5"
    write_event_file(rec, ev, width=W, height=H)
    return d, rec, ev, src, blobs


def _project(rec, blobs, *, t_us=None, start=None, fingerprint=True):
    if t_us is None:
        t_us = int(EventFile(rec).read(0, 1).t[0])
    trs = []
    for k, b in enumerate(blobs):
        cx, cy = b.centre(t_us)
        trs.append({"id": k + 1, "target": b.target, "seed": {"t_us": t_us, "x": float(cx), "y": float(cy)},
                    "end_us": None, **({"start_us": start} if start is not None else {})})
    d = {"recording": os.path.basename(rec), "trackers": trs, "extra": {"note": "test"}}
    if fingerprint:
        d["recording_fingerprint"] = recording_fingerprint(rec, n_events=EventFile(rec).n_events)
    return d


def _write(path, d):
    path.write_text(json.dumps(d))
    return path


def test_label_command_writes_labels_and_tracks(scene, capsys):
    d, rec, ev, src, blobs = scene
    pj = _write(d / "p.json", _project(rec, blobs))
    out = d / "out.h5"
    assert main(["label", str(pj), "--out", str(out)]) == 0
    with EventFile(out) as f:
        assert f.n_events == ev.size
        lab, tgt = f.read_labels("label"), f.read_labels("target")
        e = f.read()
        assert np.array_equal(e.t, ev.t) and np.array_equal(e.x, ev.x)
        tr = f.tables["blob_tracks"]
    iou, pd = event_iou(lab, src >= 0)
    assert iou > 0.75 and pd > 0.85, (iou, pd)
    gt_target = np.where(src >= 0, np.array([b.target for b in blobs])[np.maximum(src, 0)], 0)
    both = (lab == 1) & (src >= 0)
    assert np.mean(tgt[both] == gt_target[both]) > 0.99
    assert set(tr) >= {"blob_id", "target", "t_us", "x", "y", "vx", "vy", "l1", "l2", "theta", "status"}
    five = tr["blob_id"] == 5
    assert five.sum() > 900 and np.all(tr["target"][five] == 2)
    cx, cy = blobs[4].centre(tr["t_us"][five])
    assert np.median(np.hypot(tr["x"][five] - cx, tr["y"][five] - cy)) < 0.5
    # deterministic, and the in-memory replay gives the same labels
    mem = replay_labels(load_project(pj))
    assert np.array_equal(mem.label, lab) and np.array_equal(mem.target, tgt)
    assert "labelled" in capsys.readouterr().out


def test_backward_from_a_mid_recording_seed(scene):
    d, rec, ev, src, blobs = scene
    proj = project_from_json(_project(rec, blobs, t_us=500_000, start=0), path=str(d / "q.json"))
    res = replay_labels(proj, chunk_size=50_000)
    gt = src >= 0
    early = ev.t < 500_000
    iou_early, _ = event_iou(res.label[early], gt[early])
    iou_late, _ = event_iou(res.label[~early], gt[~early])
    assert iou_early > 0.75 and iou_late > 0.75, (iou_early, iou_late)
    tr = res.tracks
    assert set(np.unique(tr["direction"]).tolist()) == {-1, 1}
    one = tr["blob_id"] == 5
    assert np.all(np.diff(tr["t_us"][one]) > 0)  # one table sorted by time, both passes
    assert tr["t_us"][one].min() <= 2_000


def test_save_load_round_trip(tmp_path):
    p = Project("r.raw", [TrackerSeed(3, 2, 10, 1.5, 2.5, end_us=99, start_us=5, l1=2.0, extra={"a": 1})],
                recording_fingerprint={"size": 1}, params={"support_gate": 6.0}, extra={"k": [1, 2]})
    save_project(tmp_path / "p.json", p)
    q = load_project(tmp_path / "p.json")
    assert q.to_json() == p.to_json()
    assert q.blob_params().support_gate == 6.0
    assert [f.name for f in tmp_path.iterdir()] == ["p.json"]


BAD = {
    "missing recording": (lambda d: d.update(recording="nope.h5"), "does not exist"),
    "different recording": (lambda d: d["recording_fingerprint"].update(n_events=5), "differs"),
    "different events": (lambda d: (d["recording_fingerprint"].pop("sha256_head"),
                                    d["recording_fingerprint"].pop("sha256_tail"),
                                    d["recording_fingerprint"].pop("size"),
                                    d["recording_fingerprint"].update(n_events=5)), "5"),
    "seed outside sensor": (lambda d: d["trackers"][0]["seed"].update(x=700.0), "outside the 640x480"),
    "seed before recording": (lambda d: d["trackers"][0]["seed"].update(t_us=-5), "outside the recording"),
    "seed after recording": (lambda d: d["trackers"][0]["seed"].update(t_us=2_000_000), "outside the recording"),
    "duplicate ids": (lambda d: d["trackers"][1].update(id=1), "duplicate tracker id 1"),
    "target zero": (lambda d: d["trackers"][0].update(target=0), "target must be >= 1"),
    "end before seed": (lambda d: d["trackers"][0].update(end_us=-1), "not after its seed"),
    "bad params": (lambda d: d.update(params={"gate": -1}), "gate"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_projects_fail_before_any_output(scene, case, capsys):
    d, rec, ev, src, blobs = scene
    proj = _project(rec, blobs)
    if case == "different recording":
        proj["recording_fingerprint"]["size"] += 1
    else:
        BAD[case][0](proj)
    sub = d / f"bad_{case.replace(' ', '_')}"
    sub.mkdir()
    os.link(rec, sub / "rec.h5")
    pj = _write(sub / "p.json", proj)
    out = sub / "out.h5"
    assert main(["label", str(pj), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "p.json" in err and (BAD[case][1] in err), err
    assert sorted(f.name for f in sub.iterdir()) == ["p.json", "rec.h5"]


def test_not_json(tmp_path, capsys):
    (tmp_path / "p.json").write_text("{nope")
    assert main(["label", str(tmp_path / "p.json"), "--out", str(tmp_path / "o.h5")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
