"""``esuav synth`` and the cached demo recording."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile
from dataset.synth import api


def test_synth_command_writes_labelled_events_and_truth_tables(tmp_path, capsys):
    out = tmp_path / "scene.h5"
    rc = main(["synth", "--out", str(out), "--duration", "0.2", "--drones", "2", "--seed", "3",
               "--width", "320", "--height", "180", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    with EventFile(out) as f:
        assert f.n_events == summary["events"] > 0
        assert set(f.label_names) == {"label", "target"}
        lab = f.read_labels("label")
        assert int(lab.sum()) == summary["labelled"]
        assert set(np.unique(f.read_labels("target")[lab == 1])) <= {1, 2}
        assert {"gt_drones", "gt_parts"} <= set(f.tables)
        assert f.info.extra["source"] == "esuav synth"
        assert json.loads(f.info.extra["synth_config"])["seed"] == 3


@pytest.mark.parametrize("extra, message", [
    (["--duration", "-1"], "duration"),
    (["--drones", "-2"], "drones"),
    (["--render-hz", "1234"], "render_hz"),
])
def test_synth_command_rejects_bad_input_without_leaving_files(tmp_path, capsys, extra, message):
    out = tmp_path / "x.h5"
    rc = main(["synth", "--out", str(out), *extra])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_synth_command_missing_folder_and_same_raw_and_out(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "no" / "x.h5"), "--duration", "0.05"]) == 2
    assert "does not exist" in capsys.readouterr().err
    out = tmp_path / "x.h5"
    assert main(["synth", "--out", str(out), "--raw", str(out), "--duration", "0.05"]) == 2
    assert not list(tmp_path.iterdir())
    capsys.readouterr()
    assert main(["synth", "--out", str(out), "--raw", str(tmp_path / "no" / "x.raw"), "--duration", "0.05",
                 "--width", "64", "--height", "64"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # the event file is not left behind either


def test_demo_recording_is_generated_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("ESUAV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(api, "DEMO_DURATION_S", 0.1)  # the real demo is 10 s; the caching is what is tested
    calls = []
    real = api.write_scene
    monkeypatch.setattr(api, "write_scene", lambda *a, **k: calls.append(1) or real(*a, **k))
    p1 = api.demo_recording()
    p2 = api.demo_recording()
    assert p1 == p2 and p1.exists() and p1.parent == tmp_path / "cache"
    assert len(calls) == 1
    assert [q.name for q in p1.parent.iterdir()] == [p1.name]  # no temporary left behind
    with EventFile(p1) as f:
        assert (f.info.width, f.info.height) == (1280, 720)
        assert "gt_drones" in f.tables
