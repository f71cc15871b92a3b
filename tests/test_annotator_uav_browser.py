"""End to end in headless Chromium: the UAV layer's page controls. Seed a drone by a click, give the seed its
velocity by the second-click gesture (G, then a click on the drone some windows later), propagate (P), delete the
automatic blob that re-acquires the drone after its fade (the panel's button), switch the UAV layer off for the UAV
(its checkbox). Every step waits on the model's state (never a fixed sleep); screenshots go to a temporary folder.

The scene (tests/test_uav.py ``fade_scene``): a drone at (100, 20) px/s that fades out at 300 ms for 150 ms and
comes back 10 px off its course; the UAV layer re-acquires it with an automatic blob.
"""

from __future__ import annotations

import json

import pytest

from browser_page import NEEDS_CHROMIUM, click_until, open_page, wait_until
from test_uav import fade_scene

pytestmark = NEEDS_CHROMIUM


def drone_xy(t_us: float) -> tuple[float, float]:
    return 100 + 100 * t_us * 1e-6, 200 + 20 * t_us * 1e-6


def test_second_click_delete_auto_blob_and_uav_switch(tmp_path):
    from playwright.sync_api import sync_playwright
    from dataset.eventfile import write_event_file
    from tracker.uav.state import is_auto_id

    from annotator.app import AnnotatorApp
    from annotator.model import Annotation
    from annotator.uav_panel import SECOND_CLICK

    ev, _ = fade_scene()
    rec = tmp_path / "fade.h5"
    write_event_file(rec, ev, width=640, height=480)
    shots = tmp_path / "shots"
    shots.mkdir()
    ann = Annotation.open(rec)
    app = AnnotatorApp(ann, port=0)

    def saved() -> dict:
        return json.loads(ann.project_path.read_text()) if ann.project_path.exists() else {}

    try:
        with sync_playwright() as p:
            browser, page = open_page(p, app.url, app.server, ready=lambda: app.cameras)
            t0 = ann.source.t_start_us

            # 1. seed the drone at 100 ms
            app.t_slider.value = 100
            t1 = t0 + 100_000 + app.window_us() // 2
            click_until(page, app, *drone_xy(t1), lambda: len(ann.spec.trackers) == 1, "a seed")
            trk = ann.spec.trackers[0]
            wait_until(lambda: app.selected == trk.id, 10, "the new tracker selected")
            assert trk.vx is None

            # 2. the second click: G, then a click on the drone 100 ms (3 windows) later gives the seed's velocity
            page.keyboard.press("G")
            wait_until(lambda: app.click_does.value == SECOND_CLICK, 10, "the second-click mode")
            app.t_slider.value = 200
            t2 = t0 + 200_000 + app.window_us() // 2
            click_until(page, app, *drone_xy(t2), lambda: ann.spec.tracker(trk.id).vx is not None, "a velocity")
            got = ann.spec.tracker(trk.id)
            x2, y2 = drone_xy(t2)
            # the model's rule on the clicks as they landed (px), and the drone's true motion within the click error
            assert got.vx == pytest.approx((x2 - trk.x) / ((t2 - trk.t_us) * 1e-6), abs=40.0)
            assert abs(got.vx - 100.0) < 40 and abs(got.vy - 20.0) < 40, got
            wait_until(lambda: app.click_does.value == "seed", 10, "the click mode back to seeding")
            assert len(ann.spec.trackers) == 1
            page.screenshot(path=str(shots / "1_velocity.png"))

            # 3. propagate to the end (P); the re-acquisition after the fade is an automatic blob of the UAV
            page.keyboard.press("P")
            wait_until(lambda: ann.forward.k_valid == ann.forward.n_blocks and not ann.jobs.busy(), 120,
                       "the propagation")
            panel = app.uav_layer
            wait_until(lambda: any(c.blob_id is not None and c.spawn_us > t0 + 400_000
                                   for c in panel._choices.values()), 30, "the automatic blob in the panel")
            page.get_by_role("tab", name="Annotate").click()
            page.get_by_text("UAV layer on").wait_for()
            page.screenshot(path=str(shots / "2_propagated.png"))

            # 4. delete it from the page: the panel's "delete" on the blob shown (its first automatic blob)
            late = [c for c in panel._choices.values() if c.blob_id is not None and c.spawn_us > t0 + 400_000]
            panel.blob.value = late[0].label
            wait_until(lambda: panel.chosen() == late[0], 10, "the blob chosen")
            page.get_by_role("button", name="delete", exact=True).click()
            wait_until(lambda: ann.spec.auto_edits, 20, "the delete edit")
            (edit,) = ann.spec.auto_edits
            assert edit == (trk.target, edit[1]) and edit[1].deleted and edit[1].spawn_us == late[0].spawn_us
            want = [{"target": trk.target, "auto_edits": [{"spawn_us": late[0].spawn_us, "end_us": late[0].spawn_us}]}]
            wait_until(lambda: saved().get("uavs") == want, 20, "the edit in the project file")
            wait_until(lambda: not ann.jobs.busy() and ann.forward.k_valid > 0
                       and late[0].blob_id not in {r.id for r in ann.auto_rows()}, 60, "the replay without it")
            page.screenshot(path=str(shots / "3_deleted.png"))

            # 5. switch the UAV layer off for the UAV: plain trackers, no automatic blob
            page.get_by_text("UAV layer on").click()
            wait_until(lambda: not ann.uav_options()[trk.target].enabled, 20, "the switch")
            wait_until(lambda: saved()["uavs"][0].get("enabled") is False, 20, "the switch in the project file")
            page.keyboard.press("P")
            wait_until(lambda: ann.forward.k_valid == ann.forward.n_blocks and not ann.jobs.busy(), 120,
                       "the propagation without the layer")
            assert not ann.auto_rows()
            assert not any(is_auto_id(m.id) for m in ann.marks(t0 + 500_000, 50_000))
            page.screenshot(path=str(shots / "4_layer_off.png"))
            browser.close()
        assert len(list(shots.glob("*.png"))) == 4
    finally:
        app.stop()
        ann.close()
