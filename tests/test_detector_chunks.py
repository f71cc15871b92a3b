"""`esuav detect` (tracker.detector.api.detect_file) writes the same labels and tables whether the recording is
streamed in one chunk or in many (chunk boundaries inside control steps, in the middle of bursts)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.eventfile import EventFile, write_event_file
from tracker.detector.api import detect_file
from tracker.detector.config import DetectorConfig
from tracker.detector.toyscene import toy_scene


@pytest.fixture(scope="module")
def cluttered(tmp_path_factory):
    sc = toy_scene(seed=7, duration_s=0.6, drones=2, clutter=6, width=480, height=320)
    src = tmp_path_factory.mktemp("chunks") / "in.h5"
    write_event_file(src, sc.events, width=sc.width, height=sc.height)
    return src


def _detect(src, out, cfg, chunk):
    res = detect_file(src, out, cfg, chunk_size=chunk)
    with EventFile(out) as ef:
        labs = {k: ef.read_labels(k) for k in ("label", "target", "score")}
        tabs = ef.tables
    return res, labs, tabs


@pytest.mark.parametrize("tiny", [False, True])
def test_detect_file_labels_do_not_depend_on_the_chunk_size(tmp_path, cluttered, tiny):
    cfg = DetectorConfig(tiny=tiny)
    res1, lab1, tab1 = _detect(cluttered, tmp_path / "one.h5", cfg, 1 << 24)
    assert res1["stats"].mce_calls > 0 and res1["stats"].patches > 0   # the scene exercises MCE and verifier
    for chunk in (997, 20_011):
        res, lab, tab = _detect(cluttered, tmp_path / f"c{chunk}.h5", cfg, chunk)
        for k in ("label", "target", "score"):
            np.testing.assert_array_equal(lab[k], lab1[k], err_msg=f"{k}, chunk {chunk}")
        for name in ("uav_tracks", "boxes"):
            assert set(tab[name]) == set(tab1[name])
            for col in tab1[name]:
                np.testing.assert_array_equal(tab[name][col], tab1[name][col], err_msg=f"{name}.{col}")
        assert res["stats"] == res1["stats"]
