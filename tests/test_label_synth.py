"""Blob-to-event labels on synthetic drone scenes (dataset.synth): one seed per visible blob at each drone's
first appearance (scene seeds 3 and 4; the support gate was chosen on scene seeds 1 and 2)."""

from __future__ import annotations

import numpy as np
import pytest

from dataset import synth
from dataset.eventfile import write_event_file
from tracker.label import replay_labels
from tracker.project import project_from_json
from tracker.testing import event_iou, seeds_from_parts


@pytest.mark.parametrize("seed", [3, 4])
def test_synthetic_drone_labels(tmp_path, seed, capsys):
    sc = synth.generate_scene(seed=seed, duration_s=1.5, drones=2)
    rec = tmp_path / "scene.h5"
    write_event_file(rec, sc.events, width=sc.width, height=sc.height)
    trackers = seeds_from_parts(sc.tables["gt_parts"], width=sc.width, height=sc.height)
    assert trackers, "no drone visible"
    res = replay_labels(project_from_json({"recording": str(rec), "trackers": trackers}))
    iou, pd = event_iou(res.label, sc.label)
    both = (res.label == 1) & (sc.label == 1)
    id_ok = float(np.mean(res.target[both] == sc.target[both])) if both.any() else 1.0
    with capsys.disabled():
        print(f"\n[synth seed {seed}] events {sc.events.size} labelled-gt {int(sc.label.sum())} trackers "
              f"{len(trackers)}: IoU {iou:.3f} Pd {pd:.3f} target-agreement {id_ok:.3f}")
    assert iou >= 0.75 and pd >= 0.75
    assert id_ok > 0.99
