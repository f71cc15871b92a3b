"""esuav dataset check: one line per problem, each kind reported on a deliberately broken dataset."""

from __future__ import annotations

import json

import h5py
import numpy as np

from dataset.build import PROBLEM_KINDS, build_dataset, check_dataset
from dataset.cli import main
from dataset.eventfile import write_event_file
from dataset.events import Events

W, H = 64, 48


def events(n=500, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 200_000, n))
    return Events.from_arrays(rng.integers(0, W, n), rng.integers(0, H, n), t, rng.integers(0, 2, n))


def labels_for(ev, seed=0):
    rng = np.random.default_rng(seed + 100)
    tgt = np.where(rng.random(ev.size) < 0.2, 1, 0).astype(np.int32)
    return (tgt > 0).astype(np.uint8), tgt


def good(folder, ev, seed=0, recording=True):
    folder.mkdir(parents=True)
    lab, tgt = labels_for(ev, seed)
    write_event_file(folder / "labels.h5", ev, width=W, height=H, label=lab, target=tgt)
    if recording:
        write_event_file(folder / "recording.h5", ev, width=W, height=H)


def raw_h5(path, ev, *, width=W, height=H, **labels):
    """An event file written with plain h5py, bypassing the writer's validation."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for k in "xytp":
            f.create_dataset(f"events/{k}", data=getattr(ev, k))
        for k, v in labels.items():
            f.create_dataset(f"labels/{k}", data=v)
        f.attrs["width"], f.attrs["height"] = width, height


def test_clean_dataset_has_no_problem(tmp_path, capsys):
    ev = events()
    good(tmp_path / "s1", ev)
    good(tmp_path / "s2", events(seed=1), seed=1, recording=False)
    assert check_dataset(tmp_path) == []
    assert main(["dataset", "check", str(tmp_path)]) == 0
    assert "no problem" in capsys.readouterr().out


def test_every_kind_of_problem_is_reported_once_per_line(tmp_path, capsys):
    root = tmp_path
    ev = events()
    lab, tgt = labels_for(ev)
    # count: the recording misses its last event
    good(root / "count", ev)
    write_event_file(root / "count" / "recording.h5", ev.slice(0, ev.size - 1), width=W, height=H)
    # hash: same count, one event moved
    good(root / "hash", ev)
    x2 = ev.x.copy()
    x2[10] = (x2[10] + 1) % W
    write_event_file(root / "hash" / "recording.h5", Events(x2, ev.y, ev.t, ev.p), width=W, height=H)
    # time: two timestamps swapped
    t2 = ev.t.copy()
    t2[100], t2[101] = ev.t[101] + 5, ev.t[100]
    raw_h5(root / "time" / "labels.h5", Events(ev.x, ev.y, t2, ev.p), label=lab, target=tgt)
    # label-target: label 1 with target 0, and label 0 with a target
    lab2, tgt2 = lab.copy(), tgt.copy()
    i1 = int(np.flatnonzero(lab == 1)[0])
    i0 = int(np.flatnonzero(lab == 0)[0])
    tgt2[i1] = 0
    tgt2[i0] = 2
    raw_h5(root / "labtgt" / "labels.h5", ev, label=lab2, target=tgt2)
    # geometry: an event outside the declared sensor
    raw_h5(root / "geom" / "labels.h5", ev, width=int(ev.x.max()), label=lab, target=tgt)
    # missing: a recording without labels, and labels without the target array
    (root / "nolabels").mkdir()
    write_event_file(root / "nolabels" / "recording.h5", ev, width=W, height=H)
    raw_h5(root / "notarget" / "labels.h5", ev, label=lab)
    # ambiguous: two recordings
    good(root / "ambig", ev)
    write_event_file(root / "ambig" / "recording.dat.h5", ev, width=W, height=H)
    # unreadable: labels that are not HDF5, and a meta.json that is not JSON
    (root / "garbage").mkdir()
    (root / "garbage" / "labels.h5").write_bytes(b"not an hdf5 file at all" * 10)
    good(root / "badmeta", ev)
    (root / "badmeta" / "meta.json").write_text("{nope")
    # project: a project.json whose seed lies outside the 64x48 sensor of its labels
    good(root / "proj", ev)
    (root / "proj" / "project.json").write_text(json.dumps(
        {"recording": "recording.h5", "trackers": [{"id": 1, "target": 1, "seed": {"t_us": 1000, "x": 70.0, "y": 3.0},
                                                     "end_us": None}]}))
    # manifest: labels rewritten after the build (same events, different labels)
    good(root / "stale", ev)
    build_dataset(root, plots=False)
    write_event_file(root / "stale" / "labels.h5", ev, width=W, height=H, label=np.zeros(ev.size, np.uint8),
                     target=np.zeros(ev.size, np.int32))

    probs = check_dataset(root)
    kinds = {(p.sequence, p.kind) for p in probs}
    expected = {("count", "count"), ("hash", "hash"), ("time", "time"), ("labtgt", "label-target"),
                ("geom", "geometry"), ("nolabels", "missing"), ("notarget", "missing"), ("ambig", "ambiguous"),
                ("garbage", "unreadable"), ("badmeta", "unreadable"), ("stale", "manifest"), ("proj", "project")}
    assert expected <= kinds
    assert {k for _, k in kinds} == set(PROBLEM_KINDS)
    # nothing is reported for the parts that are fine
    assert not any(p.sequence == "stale" and p.kind != "manifest" for p in probs)
    assert not any(p.sequence == "hash" and p.kind == "count" for p in probs)
    lt = [p for p in probs if p.sequence == "labtgt"]
    assert len(lt) == 2 and "label 1 but target 0" in str(lt[0]) and f"event {min(i0, i1)}" in str(lt[0])
    pj = [str(p) for p in probs if p.sequence == "proj"]
    assert pj == ["proj/project.json: project: trackers[0] (tracker 1).seed: seed (70.0, 3.0) px lies outside the "
                  "64x48 sensor"], pj
    tm = next(p for p in probs if p.kind == "time")
    assert "first at event 101" in str(tm) and str(tm).startswith("time/labels.h5: time: ")

    assert main(["dataset", "check", str(root)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines == [str(p) for p in probs]
    assert all(": " in line and "\n" not in line for line in lines)
    # the manifest comparison can be switched off
    assert not any(p.kind == "manifest" for p in check_dataset(root, use_manifest=False))


def test_real_recordings_align_with_their_converted_labels(real_data, tmp_path):
    """Real Prophesee files (EVT3 RAW, DAT): the events hash of the recording equals that of the labelled file
    converted from it, and a labelled file missing one event is caught."""
    import shutil

    from dataset.readers import open_recording

    for name in ("driving_evt3_1280x720.raw", "ncars_obj_004397_td.dat"):
        src = real_data / name
        if not src.exists():
            continue
        rec = open_recording(src)
        ev = Events.concat(list(rec.chunks()))
        seq = tmp_path / src.stem
        seq.mkdir()
        shutil.copy(src, seq / ("recording" + src.suffix))
        zeros = np.zeros(ev.size, np.uint8)
        write_event_file(seq / "labels.h5", ev, width=rec.info.width, height=rec.info.height, label=zeros,
                         target=zeros.astype(np.int32))
        assert check_dataset(tmp_path) == []
        write_event_file(seq / "labels.h5", ev.slice(0, ev.size - 1), width=rec.info.width,
                         height=rec.info.height, label=zeros[1:], target=zeros[1:].astype(np.int32))
        probs = check_dataset(tmp_path)
        assert [(p.sequence, p.kind) for p in probs] == [(src.stem, "count")]
        assert f"{ev.size - 1} events, recording{src.suffix} {ev.size}" in probs[0].message
        shutil.rmtree(seq)
