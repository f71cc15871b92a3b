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


def test_synth_sensor_replaces_the_familys_sensor_and_changes_only_the_noise(tmp_path, capsys):
    """``--sensor clean`` on a noisy family: the recorded sensor is the clean one, the drones are the same
    (same seed), and the scene has fewer background events; an unknown name is refused by the parser."""
    from dataset.synth.families import SENSORS

    runs = {}
    for name, extra in (("family", []), ("clean", ["--sensor", "clean"])):
        out = tmp_path / f"{name}.h5"
        args = ["synth", "--out", str(out), "--duration", "0.1", "--drones", "2", "--seed", "5", "--width", "320",
                "--height", "180", "--family", "fixed-wing-buildings", "--json", *extra]
        assert main(args) == 0
        capsys.readouterr()
        with EventFile(out) as f:
            cfg = json.loads(f.info.extra["synth_config"])
            lab = f.read_labels("label")
            runs[name] = (cfg, f.n_events, int((lab == 0).sum()), f.tables["gt_drones"])
    fam, clean = runs["family"], runs["clean"]
    assert fam[0]["sensor"]["noise_hz"] == SENSORS["noisy"].noise_hz
    assert clean[0]["sensor"]["noise_hz"] == SENSORS["clean"].noise_hz
    assert clean[0]["family"] == "fixed-wing-buildings"
    assert clean[2] < fam[2]  # less background: no hot pixels, less noise
    for k in ("t_us", "target", "cx", "cy"):  # the same drones on the same paths
        assert np.array_equal(fam[3][k], clean[3][k])
    with pytest.raises(SystemExit):
        main(["synth", "--out", str(tmp_path / "x.h5"), "--sensor", "grainy"])
    assert not (tmp_path / "x.h5").exists()
