"""End to end in headless Chromium (Debian's chromium, driven by Playwright): open the demo, click on a drone in
the canvas, propagate, export, and check that the exported labels cover that drone's events.

Screenshots go to docs/img/ (the annotator's guide shows them); the IoU against the demo's ground truth is
printed and written to docs/img/annotator_e2e.json.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"]
IMG = Path(__file__).resolve().parents[1] / "docs" / "img"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
]


def wait_until(cond, timeout=30.0, step=0.1):
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return True
        time.sleep(step)
    return False


def test_demo_click_propagate_export(tmp_path):
    sync_playwright = pytest.importorskip("playwright.sync_api").sync_playwright
    from dataset.eventfile import EventFile
    from dataset.synth import demo_recording

    from annotator.app import AnnotatorApp
    from annotator.model import Annotation

    demo = tmp_path / "demo.h5"
    shutil.copy(demo_recording(), demo)
    with EventFile(demo) as ef:
        g = ef.tables["gt_drones"]
        gt = ef.read_labels("target")
        t_ev = ef.read(0, ef.n_events).t
    # the drone and moment with the most events in a 33 ms window: that is where an annotator would click
    k = 1
    s = g["target"] == k
    roll = np.convolve(g["n_events"][s].astype(float), np.ones(33), "same")
    j = int(np.argmax(roll))

    ann = Annotation.open(demo)
    app = AnnotatorApp(ann, port=0)
    t_ms = int((g["t_us"][s][j] - ann.source.t_start_us) // 1000) - 16
    t_seed = ann.source.t_start_us + t_ms * 1000 + 16_500  # the click seeds at the middle of the window
    row = int(np.argmin(np.abs(g["t_us"][s] - t_seed)))
    cx, cy = float(g["cx"][s][row]), float(g["cy"][s][row])
    IMG.mkdir(parents=True, exist_ok=True)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(app.url)
            assert wait_until(lambda: len(app.server.get_clients()) > 0), "the page never connected"
            time.sleep(2.5)  # first render
            for btn in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
                try:
                    btn.click(timeout=1000)
                except Exception:
                    pass
            app.t_slider.value = t_ms - 33
            time.sleep(0.3)
            page.keyboard.press("L")
            assert wait_until(lambda: app.t_slider.value == t_ms, 10), "the L (next window) hotkey did not step"
            assert not ann.spec.trackers
            time.sleep(1.0)
            page.screenshot(path=str(IMG / "annotator_view.png"))

            # the camera shows the 1280x720 image plane centred with a margin of 8 %: pixel -> screen
            sx, sy = 640 + (cx - 640) / 1.08, 360 + (cy - 360) / 1.08
            n0 = len(ann.spec.trackers)
            page.mouse.click(sx, sy)
            assert wait_until(lambda: len(ann.spec.trackers) == n0 + 1, 10), "the click did not seed"
            trk = ann.spec.trackers[-1]
            assert abs(trk.x - cx) < 4 and abs(trk.y - cy) < 4, (trk, cx, cy)

            page.get_by_role("tab", name="Propagate").click()
            page.get_by_role("button", name="Propagate forward").click()
            assert wait_until(lambda: ann.forward.k_valid == ann.forward.n_blocks and not ann.jobs.busy(), 120)
            app.t_slider.value = t_ms + 400
            time.sleep(1.5)
            page.screenshot(path=str(IMG / "annotator_propagated.png"))
            page.get_by_role("tab", name="Annotate").click()
            time.sleep(0.8)
            page.screenshot(path=str(IMG / "annotator_trackers.png"))
            # shift-click centres a 4x zoom on the drone: 1 px events become 4x4 blocks
            m = [mk for mk in ann.marks(app.t_us(), app.window_us()) if mk.id == trk.id]
            if m:
                page.keyboard.down("Shift")
                page.mouse.click(640 + (m[0].x - 640) / 1.08, 360 + (m[0].y - 360) / 1.08)
                page.keyboard.up("Shift")
                time.sleep(1.5)
                page.screenshot(path=str(IMG / "annotator_zoom.png"))
                assert app.viewport.zoom == 4
            app.zoom.value = "1"

            page.get_by_role("tab", name="Export").click()
            page.get_by_role("button", name="Labelled event file (.h5)").click()
            out = tmp_path / "demo.labels.h5"
            assert wait_until(out.exists, 60), "no export written"
            page.get_by_role("button", name="EV-UAV .npz").click()
            assert wait_until((tmp_path / "demo.labels.npz").exists, 60)
            time.sleep(1.0)
            page.screenshot(path=str(IMG / "annotator_export.png"))
            browser.close()
        with EventFile(out) as ef:
            lab = ef.read_labels("target")
        after = t_ev >= trk.t_us
        a, b = lab[after] == trk.target, gt[after] == k
        iou = float((a & b).sum() / max(1, (a | b).sum()))
        recall = float((a & b).sum() / max(1, b.sum()))
        precision = float((a & b).sum() / max(1, a.sum()))
        result = {"drone": k, "seed_t_us": trk.t_us, "seed_xy": [trk.x, trk.y], "gt_xy": [cx, cy],
                  "iou_after_seed": round(iou, 4), "recall": round(recall, 4), "precision": round(precision, 4),
                  "labelled_events": int(a.sum()), "gt_events_after_seed": int(b.sum())}
        (IMG / "annotator_e2e.json").write_text(json.dumps(result, indent=1) + "\n")
        print("annotator e2e:", result)
        assert precision > 0.9 and iou > 0.5, result
    finally:
        app.stop()
        ann.close()
