"""End to end in headless Chromium: open the demo with the launch token, step with L, click on a drone in the
canvas, propagate, zoom, export, and check that the exported labels cover that drone's events.

The session is ``tests/annotator_walkthrough.py``; its screenshots go to a temporary folder here
(``scripts/docs_images.py`` runs the same session to regenerate docs/img).
"""

from __future__ import annotations

from annotator_walkthrough import SHOTS, demo_copy, walkthrough
from browser_page import NEEDS_CHROMIUM, PAGE

pytestmark = NEEDS_CHROMIUM


def test_demo_click_propagate_export(tmp_path):
    demo = demo_copy(tmp_path / "work")
    obs = walkthrough(demo, tmp_path / "shots")
    print("annotator e2e:", obs)
    assert obs["hotkey_stepped"] and obs["trackers_before_click"] == 0
    (sx, sy), (gx, gy) = obs["seed_xy"], obs["gt_xy"]
    assert abs(sx - gx) < 4 and abs(sy - gy) < 4, obs  # the click landed on the drone
    assert obs["job"] == "done" and obs["zoom"] == 4, obs
    assert obs["exports"] == ["demo.labels.h5", "demo.labels.npz"]
    assert obs["precision"] > 0.9 and obs["iou_after_seed"] > 0.5, obs
    for name in SHOTS:  # each screenshot is a PNG of the whole page
        head = (tmp_path / "shots" / name).read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n", name
        assert (int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")) == \
            (PAGE["width"], PAGE["height"]), name
