"""esuav dataset label: every <sequence>/project.json replayed into <sequence>/labels.h5, equal to esuav label;
resumable (up-to-date sequences skipped); a broken sequence fails alone; the real Ray engine gives the same
outputs as the local run, for esuav dataset label and for esuav bench."""

from __future__ import annotations

import importlib.util
import json
import shutil

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile, write_event_file
from tracker.label import replay_labels
from tracker.label_dataset import plan, read_stamp
from tracker.project import load_project
from tracker.testing import GaussBlob, blob_scene

W, H = 240, 180


def _sequence(root, name, seed, vx):
    d = root / name
    d.mkdir()
    blobs = [GaussBlob(x0=60, y0=90, vx=vx, vy=10, rate=5000, target=1),
             GaussBlob(x0=180, y0=60, vx=-vx / 2, vy=40, s1=3, s2=2, rate=4000, target=2)]
    ev, _ = blob_scene(blobs, width=W, height=H, duration_us=400_000, noise_rate=20_000, seed=seed)
    write_event_file(d / "recording.h5", ev, width=W, height=H)
    t0 = int(ev.t[0])
    trs = [{"id": k + 1, "target": b.target, "seed": {"t_us": t0, "x": float(b.centre(t0)[0]),
                                                      "y": float(b.centre(t0)[1])}, "end_us": None}
           for k, b in enumerate(blobs)]
    (d / "project.json").write_text(json.dumps({"recording": "recording.h5", "trackers": trs}))
    return d


@pytest.fixture()
def dataset(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    for i, name in enumerate(("a", "b", "c")):
        _sequence(root, name, seed=i, vx=100 + 50 * i)
    (root / "notes").mkdir()  # not a sequence
    return root


def _labels(path):
    with EventFile(path) as ef:
        return ef.read_labels("label"), ef.read_labels("target")


def test_replays_every_project_like_esuav_label_and_resumes(dataset, capsys):
    assert main(["dataset", "label", str(dataset)]) == 0
    out = capsys.readouterr()
    assert "3 replayed, 0 up to date, 0 failed" in out.err
    for s in ("a", "b", "c"):
        ref = replay_labels(load_project(dataset / s / "project.json"))
        lab, tgt = _labels(dataset / s / "labels.h5")
        assert np.array_equal(lab, ref.label) and np.array_equal(tgt, ref.target) and ref.n_labelled > 500
        assert read_stamp(dataset / s / "labels.h5") is not None
    assert not [p for p in dataset.rglob("*") if ".tmp" in p.name]

    # a second run skips everything; editing one project replays that one only
    mtimes = {s: (dataset / s / "labels.h5").stat().st_mtime_ns for s in ("a", "b", "c")}
    assert main(["dataset", "label", str(dataset)]) == 0
    assert "0 replayed, 3 up to date" in capsys.readouterr().err
    p = json.loads((dataset / "b" / "project.json").read_text())
    p["trackers"] = p["trackers"][:1]
    (dataset / "b" / "project.json").write_text(json.dumps(p))
    jobs, skipped = plan(dataset)
    assert [j["sequence"] for j in jobs] == ["b"] and [s["sequence"] for s in skipped] == ["a", "c"]
    assert main(["dataset", "label", str(dataset)]) == 0
    assert "1 replayed, 2 up to date" in capsys.readouterr().err
    assert (dataset / "a" / "labels.h5").stat().st_mtime_ns == mtimes["a"]
    assert set(np.unique(_labels(dataset / "b" / "labels.h5")[1]).tolist()) == {0, 1}
    assert main(["dataset", "label", str(dataset), "--force", "--sequences", "a"]) == 0
    assert "1 replayed, 0 up to date" in capsys.readouterr().err


def test_a_broken_sequence_fails_alone(dataset, capsys):
    (dataset / "b" / "project.json").write_text("{not json")
    (dataset / "c" / "recording.h5").unlink()
    assert main(["dataset", "label", str(dataset)]) == 1
    out = capsys.readouterr()
    assert "1 replayed, 0 up to date, 2 failed" in out.err
    assert "b: error:" in out.out and "not valid JSON" in out.out and "c: error:" in out.out
    assert (dataset / "a" / "labels.h5").is_file()
    assert not (dataset / "b" / "labels.h5").exists() and not (dataset / "c" / "labels.h5").exists()
    # bad input: one line, exit 2
    assert main(["dataset", "label", str(dataset / "nope")]) == 2
    assert main(["dataset", "label", str(dataset), "--sequences", "zz"]) == 2
    assert main(["dataset", "label", str(dataset), "--workers", "0"]) == 2
    assert main(["dataset", "label", str(dataset / "notes")]) == 2
    err = capsys.readouterr().err
    assert "not a dataset folder" in err and "no project for sequence(s) zz" in err and "no sequence with" in err


def test_process_pool_gives_the_same_labels(dataset, tmp_path):
    other = tmp_path / "pool"
    shutil.copytree(dataset, other)
    assert main(["dataset", "label", str(dataset)]) == 0
    assert main(["dataset", "label", str(other), "--workers", "2"]) == 0
    for s in ("a", "b", "c"):
        for x, y in zip(_labels(dataset / s / "labels.h5"), _labels(other / s / "labels.h5")):
            assert np.array_equal(x, y)


@pytest.fixture(scope="module")
def ray_session():
    if importlib.util.find_spec("ray") is None:
        pytest.skip("Ray is not installed (pip install 'esuav[test]')")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_real_ray_engine_equals_the_local_run(dataset, tmp_path, ray_session):
    from eval.bench.runner import run_bench

    other = tmp_path / "ray"
    shutil.copytree(dataset, other)
    assert main(["dataset", "label", str(dataset)]) == 0
    assert main(["dataset", "label", str(other), "--engine", "ray"]) == 0
    for s in ("a", "b", "c"):
        for x, y in zip(_labels(dataset / s / "labels.h5"), _labels(other / s / "labels.h5")):
            assert np.array_equal(x, y)

    # esuav bench on the labelled folder: the Ray tables equal the local ones (timings aside)
    timing = ("events_per_s", "seconds", "cpu_seconds")

    def rows(out, name):
        rs = json.loads((out / "tables" / f"{name}.json").read_text())["rows"]
        return [{k: v for k, v in r.items() if k not in timing} for r in rs]

    run_bench(dataset, tmp_path / "b_local", detectors=["oracle", "frame"])
    assert main(["bench", str(dataset), "--out", str(tmp_path / "b_ray"), "--detectors", "oracle", "frame",
                 "--engine", "ray"]) == 0
    for name in ("detection", "tracking", "per_sequence"):
        assert rows(tmp_path / "b_ray", name) == rows(tmp_path / "b_local", name), name
        assert rows(tmp_path / "b_ray", name)
