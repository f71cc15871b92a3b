"""End to end in headless Chromium: move the view by a click on the timeline strip, seed a drone by a click, propagate (P), jump to the first review item (F),
fix it with a re-seed (R + click) and export; every step waits on state the app or the page exposes (a tracker
count, the review queue's refresh counter, the job state, a file), never on a fixed sleep. Screenshots go to a
temporary folder.

The scene: one Gaussian drone at 150 px/s that jumps 90 px back at 0.6 s (its tracker loses it there) and flies
on; the first problem of the queue points at that moment, and a re-seed on the drone fixes the labels after it.
"""

from __future__ import annotations

import time

import numpy as np

from browser_page import NEEDS_CHROMIUM, click_until, open_page, screen_of, wait_until

W, H = 1280, 720
JUMP_US = 600_000

pytestmark = NEEDS_CHROMIUM


def drone_xy(t_us: float) -> tuple[float, float]:
    if t_us < JUMP_US:
        return 300 + 150 * t_us * 1e-6, 350.0
    return 300 + 150 * (t_us - JUMP_US) * 1e-6, 360.0


def test_seed_propagate_review_reseed_export(tmp_path):
    from playwright.sync_api import sync_playwright
    from dataset.eventfile import EventFile, write_event_file
    from tracker.testing import GaussBlob, blob_scene

    from annotator.app import AnnotatorApp
    from annotator.model import Annotation

    x1, _ = drone_xy(JUMP_US)
    blobs = [GaussBlob(x0=300, y0=350, vx=150, rate=6000, t0_us=0, t1_us=JUMP_US, target=1),
             GaussBlob(x0=300, y0=360, vx=150, rate=6000, t0_us=JUMP_US, t1_us=1_500_000, target=1)]
    ev, source = blob_scene(blobs, width=W, height=H, duration_us=1_500_000, noise_rate=50_000, seed=3)
    rec = tmp_path / "scene.h5"
    write_event_file(rec, ev, width=W, height=H)
    shots = tmp_path / "shots"
    shots.mkdir()

    ann = Annotation.open(rec)
    app = AnnotatorApp(ann, port=0)
    try:
        with sync_playwright() as p:
            browser, page = open_page(p, app.url, app.server, ready=lambda: app.cameras)

            # 0. the timeline strip under the sensor image takes clicks: its middle is the middle of the recording
            from annotator import timeline as TL

            y_top, y_bot, sw = TL.strip_geometry(W, H)
            src = ann.source
            want = TL.strip_time(0.5 * sw, width=sw, t0_us=src.t_start_us, t1_us=src.t_end_us)
            n0 = app.review.strip_clicks
            end = time.monotonic() + 60
            while app.review.strip_clicks == n0:  # the first clicks may land before the scene is ready
                assert time.monotonic() < end, "clicking the strip never reached its callback"
                page.mouse.click(*screen_of(app, 0.5 * sw - 0.5, 0.5 * (y_top + y_bot) - 0.5))
                t_try = time.monotonic() + 3
                while app.review.strip_clicks == n0 and time.monotonic() < t_try:
                    time.sleep(0.05)
            wait_until(lambda: app.t_us() <= want < app.t_us() + app.window_us(), 10, "the view at the strip's time")
            assert not ann.spec.trackers  # the click under the image seeded nothing
            page.screenshot(path=str(shots / "0_strip_click.png"))

            # 1. seed the drone with a click at 200 ms
            app.t_slider.value = 200
            t_seed = ann.source.t_start_us + 200_000 + app.window_us() // 2
            x, y = drone_xy(t_seed)
            click_until(page, app, x, y, lambda: len(ann.spec.trackers) == 1, "a seed")
            trk = ann.spec.trackers[0]
            assert abs(trk.x - x) < 4 and abs(trk.y - y) < 4, (trk, x, y)
            page.screenshot(path=str(shots / "1_seeded.png"))

            # 2. propagate to the end (hotkey P); the review queue refreshes after the job
            v0 = app.review.version
            page.keyboard.press("P")
            wait_until(lambda: ann.forward.k_valid == ann.forward.n_blocks and not ann.jobs.busy(), 120,
                       "the propagation")
            wait_until(lambda: app.review.version > v0 and app.review.queue.found, 60, "the review queue")
            page.screenshot(path=str(shots / "2_propagated.png"))

            # 3. F jumps to the first review item: view time, 4x zoom on its place, its tracker selected
            first = app.review.queue.open()[0]
            page.keyboard.press("F")
            wait_until(lambda: app.review.queue.current == first and app.viewport.zoom == 4
                       and app.t_us() <= first.t_us < app.t_us() + app.window_us(), 20, "the jump")
            t_view = app.t_us()
            assert t_view <= first.t_us < t_view + app.window_us()
            assert first.target == trk.target and abs(first.t_us - JUMP_US) <= 100_000, first
            assert app.selected == trk.id
            page.screenshot(path=str(shots / "3_review_item.png"))

            # 4. fix it: R, then a click on the drone where it really is now
            page.keyboard.press("R")
            wait_until(lambda: app.click_does.value == "re-seed selected", 10, "re-seed mode")
            # the loss is flagged at (or just before) the jump: step (L) to a window whose middle is past it
            while app.t_us() + app.window_us() // 2 < JUMP_US + 5_000:
                t_before = app.t_us()
                page.keyboard.press("L")
                wait_until(lambda: app.t_us() > t_before, 10, "a step forward")
            t_fix = app.t_us() + app.window_us() // 2
            fx, fy = drone_xy(t_fix)
            click_until(page, app, fx, fy, lambda: len(ann.spec.trackers) == 2, "a re-seed")
            new = ann.spec.trackers[-1]
            assert new.target == trk.target and abs(new.x - fx) < 4 and abs(new.y - fy) < 4, (new, fx, fy)
            assert ann.spec.tracker(trk.id).end_us == new.t_us
            job0 = ann.jobs.current
            page.keyboard.press("P")
            wait_until(lambda: ann.jobs.current is not job0 and ann.jobs.current.state == "done"
                       and ann.forward.k_valid == ann.forward.n_blocks, 120, "the propagation after the fix")
            page.screenshot(path=str(shots / "4_fixed.png"))

            # 5. export from the Export tab
            page.get_by_role("tab", name="Export").click()
            page.get_by_role("button", name="Labelled event file (.h5)").click()
            out = tmp_path / "scene.labels.h5"
            wait_until(out.exists, 60, "the export")
            page.screenshot(path=str(shots / "5_exported.png"))
            browser.close()
        with EventFile(out) as ef:
            lab = ef.read_labels("target")
        after = ev.t >= new.t_us
        drone = source >= 0
        recall = float(np.mean(lab[after & drone] == trk.target))
        precision = float(np.mean(drone[after & (lab == trk.target)]))
        assert recall > 0.8 and precision > 0.8, (recall, precision, new, first)
        assert len(list(shots.glob("*.png"))) == 6
    finally:
        app.stop()
        ann.close()
