"""End to end in headless Chromium, dataset mode: open a dataset folder of two sequences, run the detector's
proposals, accept one, propagate, export into the sequence and move to the next one. Every step waits on
state the app exposes (a job state, a tracker count, a file, the browser's open counter), never on a fixed
sleep. Screenshots go to a temporary folder."""

from __future__ import annotations

import json

import numpy as np

from browser_page import NEEDS_CHROMIUM, open_page, wait_until

W, H = 480, 320

pytestmark = NEEDS_CHROMIUM


def fast_detector(w, h):
    from tracker.detector.config import DetectorConfig
    from tracker.detector.pipeline import Detector

    # the 10 ms MCE cool-down: with the default 20 ms the detector proposes no track on seq_a's toy drone in 0.8 s
    return Detector(width=w, height=h, config=DetectorConfig(use_mt=False, mce_cooldown_us=10_000))


def test_dataset_proposals_accept_propagate_export_next(tmp_path):
    from playwright.sync_api import sync_playwright
    from dataset.eventfile import EventFile, write_event_file
    from tracker.detector.toyscene import toy_scene

    from annotator.dataset_app import DatasetBrowser

    root = tmp_path / "ds"
    scenes = {}
    for i, name in enumerate(("seq_a", "seq_b")):
        (root / name).mkdir(parents=True)
        sc = toy_scene(seed=11 + i, duration_s=0.8, drones=1, clutter=0, width=W, height=H)
        write_event_file(root / name / "recording.h5", sc.events, width=W, height=H)
        scenes[name] = sc
    shots = tmp_path / "shots"
    shots.mkdir()

    browser = DatasetBrowser(root, port=0, make_detector=fast_detector)
    try:
        assert browser.session.current == "seq_a"
        with sync_playwright() as p:
            chrome, page = open_page(p, browser.url, browser.server)
            page.get_by_role("tab", name="Dataset").click()
            page.get_by_text("seq_b").first.wait_for()
            page.screenshot(path=str(shots / "1_dataset.png"))

            # proposals: run the detector from the Proposals tab
            app = browser.app
            props = app.proposals.props
            page.get_by_role("tab", name="Proposals").click()
            page.get_by_role("button", name="run detector").click()
            wait_until(lambda: props.jobs.current is not None and props.jobs.current.finished.is_set(), 300,
                       "the detector")
            assert props.jobs.current.state == "done", props.message
            assert props.items and not app.ann.spec.trackers
            v = app.proposals.version
            wait_until(lambda: app.proposals.version >= v and app.proposals.pick.value != "-", 20, "the list")
            page.screenshot(path=str(shots / "2_proposals.png"))

            # accept the first one: a seed at its first row
            first = props.open()[0]
            page.get_by_role("button", name="accept", exact=True).click()
            wait_until(lambda: len(app.ann.spec.trackers) == 1, 30, "the accepted seed")
            trk = app.ann.spec.trackers[0]
            wait_until(lambda: app.proposals.last_action == f"accepted {first.id} -> tracker {trk.id}", 10,
                       "the panel to finish the accept")
            assert (trk.t_us, round(trk.x, 3)) == (first.t_first, round(float(first.cx[0]), 3))

            # propagate to the end (hotkey P)
            page.keyboard.press("P")
            ann = app.ann
            wait_until(lambda: ann.forward.k_valid == ann.forward.n_blocks and not ann.jobs.busy(), 300,
                       "the propagation")
            page.screenshot(path=str(shots / "3_propagated.png"))

            # export into the sequence from the Dataset tab
            page.get_by_role("tab", name="Dataset").click()
            page.get_by_role("button", name="Export to the sequence (labels.h5, meta.json)").click()
            wait_until(lambda: (root / "seq_a" / "labels.h5").is_file() and (root / "seq_a" / "meta.json").is_file()
                       and "wrote" in browser.app.dataset_panel.export_md.content, 120, "the export")
            page.screenshot(path=str(shots / "4_exported.png"))

            # next recording
            page.get_by_role("button", name="next ▶").click()
            wait_until(lambda: browser.version == 2 and browser.session.current == "seq_b", 60, "the next sequence")
            page.get_by_role("tab", name="Dataset").click()
            page.get_by_text("seq_b ◀").first.wait_for()
            page.screenshot(path=str(shots / "5_next.png"))
            chrome.close()

        sc = scenes["seq_a"]
        with EventFile(root / "seq_a" / "labels.h5") as ef:
            tgt = ef.read_labels("target")
        drone = sc.target > 0
        assert np.mean(tgt[drone] > 0) > 0.3 and np.mean(drone[tgt > 0]) > 0.8
        proj = json.loads((root / "seq_a" / "project.json").read_text())
        assert len(proj["trackers"]) == 1 and proj["extra"]["export"]["n_labelled"] == int((tgt > 0).sum())
        listed = {e.name: e for e in browser.session.entries}
        assert listed["seq_a"].status in ("in progress", "reviewed") and listed["seq_b"].status == "not started"
        assert len(list(shots.glob("*.png"))) == 5
    finally:
        browser.stop()
