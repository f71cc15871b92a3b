"""`esuav detect` (tracker.detector.api.detect_file) writes the same labels and tables whether the recording is
streamed in one chunk or in many (chunk boundaries inside control steps, in the middle of bursts)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.eventfile import EventFile, write_event_file
from tracker.detector.api import detect_file
from tracker.detector.config import DetectorConfig
from tracker.detector.toyscene import toy_scene


def _scene_file(tmp_path_factory, duration_s):
    sc = toy_scene(seed=7, duration_s=duration_s, drones=2, clutter=6, width=480, height=320)
    src = tmp_path_factory.mktemp("chunks") / "in.h5"
    write_event_file(src, sc.events, width=sc.width, height=sc.height)
    return src


@pytest.fixture(scope="module")
def cluttered(tmp_path_factory):
    return _scene_file(tmp_path_factory, 0.6)


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """A longer scene whose UAV tracks start after its first events (what the smoother labels back to)."""
    return _scene_file(tmp_path_factory, 1.0)


def _detect(src, out, cfg, chunk):
    res = detect_file(src, out, cfg, chunk_size=chunk)
    with EventFile(out) as ef:
        labs = {k: ef.read_labels(k) for k in ("label", "target", "score")}
        tabs = ef.tables
    return res, labs, tabs


@pytest.mark.parametrize("tiny, lag_us", [(False, 0), (True, 0), (False, 150_000)])
def test_detect_file_labels_do_not_depend_on_the_chunk_size(tmp_path, cluttered, tracked, tiny, lag_us):
    cfg = DetectorConfig(tiny=tiny, lag_us=lag_us)
    src = tracked if lag_us else cluttered
    res1, lab1, tab1 = _detect(src, tmp_path / "one.h5", cfg, 1 << 24)
    assert res1["stats"].mce_calls > 0 and res1["stats"].patches > 0   # the scene exercises MCE and verifier
    for chunk in (997, 20_011):
        res, lab, tab = _detect(src, tmp_path / f"c{chunk}.h5", cfg, chunk)
        for k in ("label", "target", "score"):
            np.testing.assert_array_equal(lab[k], lab1[k], err_msg=f"{k}, chunk {chunk}")
        for name in ("uav_tracks", "boxes"):
            assert set(tab[name]) == set(tab1[name])
            for col in tab1[name]:
                np.testing.assert_array_equal(tab[name][col], tab1[name][col], err_msg=f"{name}.{col}")
        assert res["stats"] == res1["stats"]


def test_smoothing_only_adds_labels_to_the_causal_output(tmp_path, tracked):
    """With a lag, every causal UAV event keeps its label and identity; the events added before a track starts
    belong to identities of the ``uav_tracks`` table, whose added rows precede their first causal row."""
    _, causal, tab0 = _detect(tracked, tmp_path / "causal.h5", DetectorConfig(), 20_011)
    _, lag, tab = _detect(tracked, tmp_path / "lag.h5", DetectorConfig(lag_us=150_000), 20_011)
    was = causal["label"] == 1
    assert np.array_equal(lag["target"][was], causal["target"][was])
    new = (lag["label"] == 1) & ~was
    assert new.any()
    assert set(np.unique(lag["target"][new]).tolist()) <= set(np.unique(tab["uav_tracks"]["target"]).tolist())
    assert set(np.unique(tab["uav_tracks"]["target"]).tolist()) == set(np.unique(tab0["uav_tracks"]["target"]).tolist())
    assert tab["uav_tracks"]["t_us"].size > tab0["uav_tracks"]["t_us"].size
