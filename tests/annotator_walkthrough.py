"""A scripted annotator session in headless Chromium (Debian's chromium, driven by Playwright): open a
recording, step with the L hotkey, click on a drone, propagate, zoom, export.

Used by ``tests/test_annotator_browser.py`` (screenshots to a temporary folder) and by
``scripts/docs_images.py`` (screenshots to docs/img). Every wait observes state with a deadline: the app's
frame counter (:attr:`annotator.app.AnnotatorApp.frame`), the camera a tab reports
(:attr:`~annotator.app.AnnotatorApp.cameras`), the job state, the page's received websocket frames and
its rendered pixels; click positions come from :meth:`~annotator.app.AnnotatorApp.screen_of_pixel`.
"""

from __future__ import annotations

import hashlib
import shutil
import time
from collections import deque
from pathlib import Path

import msgspec
import numpy as np
import zstandard

from annotator.app import AnnotatorApp, start_pose
from annotator.model import Annotation
from dataset.eventfile import EventFile

from browser_page import ARGS, CHROMIUM, PAGE

SHOTS = ("annotator_view.png", "annotator_propagated.png", "annotator_trackers.png", "annotator_zoom.png",
         "annotator_export.png")


class Session:
    """One browser page on one app, with waits on observed state."""

    def __init__(self, app: AnnotatorApp, page) -> None:
        self.app, self.page = app, page
        self.images: deque[bytes] = deque(maxlen=256)  # sha1 of each image the page was sent, latest last
        self.renderer: str | None = None
        page.on("websocket", lambda ws: ws.on("framereceived", self._on_frame))
        page.on("console", self._on_console)

    def _on_frame(self, payload) -> None:
        """Notes the image bytes of each scene message in a server frame (viser 1.1's wire format, as in
        tests/test_annotator_ws.py: [8 B msgpack length][8 B zstd length][zstd msgpack][binary buffers])."""
        if not isinstance(payload, (bytes, bytearray)) or len(payload) < 16:
            return
        n_inner, n_comp = int.from_bytes(payload[:8], "little"), int.from_bytes(payload[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(bytes(payload[16:16 + n_comp]), max_output_size=n_inner)
        for m in msgspec.msgpack.decode(inner).get("messages", ()):
            for key in ("props", "updates"):
                data = m.get(key, {}).get("_data") if isinstance(m.get(key), dict) else None
                if isinstance(data, bytes):
                    self.images.append(hashlib.sha1(data).digest())

    def _on_console(self, msg) -> None:
        text = msg.text
        if text.startswith("WebGL support:") and "renderer:" in text:  # viser's BrowserWarning logs this
            self.renderer = text.split("renderer:", 1)[1].split(", vendor:")[0].strip()

    def until(self, cond, what: str, timeout: float = 30.0) -> None:
        """Polls ``cond`` (the page keeps processing events meanwhile) until true; AssertionError at the deadline."""
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
            self.page.wait_for_timeout(50)

    def client_camera(self):
        """The camera the (only) tab last reported."""
        cams = list(self.app.cameras.values())
        return cams[-1] if cams else None

    def canvas_box(self) -> dict:
        """Page box of viser's 3D canvas (the largest canvas on the page)."""
        return self.page.evaluate("""() => {
            let best = null;
            for (const c of document.querySelectorAll('canvas')) {
                const r = c.getBoundingClientRect();
                if (!best || r.width * r.height > best.width * best.height)
                    best = {x: r.x, y: r.y, width: r.width, height: r.height};
            }
            return best; }""")

    def page_xy(self, x: float, y: float) -> tuple[float, float]:
        """Page position of sensor pixel ``(x, y)`` as the tab's camera shows it."""
        sx, sy = self.app.screen_of_pixel(x, y, self.client_camera())
        box = self.canvas_box()
        return box["x"] + sx, box["y"] + sy

    def shown(self, what: str, timeout: float = 30.0) -> None:
        """Waits until the page received the app's latest frame and its pixels stopped changing."""
        def received():
            png = self.app.frame.png
            return bool(png) and hashlib.sha1(png).digest() in self.images

        self.until(received, f"the page to receive the frame of {what}", timeout)
        self.settled(what, timeout)

    def settled(self, what: str, timeout: float = 30.0) -> bytes:
        """Waits until two screenshots in a row are identical; returns the last."""
        last = [b""]

        def same():
            shot = self.page.screenshot()
            ok, last[0] = shot == last[0], shot
            return ok

        self.until(same, f"the page to settle after {what}", timeout)
        return last[0]

    def shot(self, folder: Path, name: str, what: str) -> None:
        (folder / name).write_bytes(self.settled(what))


def busiest_moment(ef: EventFile, k: int, t0: int) -> tuple[int, float, float, int]:
    """For drone ``k`` of a recording with ground truth: the start (ms after ``t0``, us) of the 33 ms window
    with the most of its events, its centre (px) and the time (us) at the window's middle."""
    g = ef.tables["gt_drones"]
    s = g["target"] == k
    roll = np.convolve(g["n_events"][s].astype(float), np.ones(33), "same")
    j = int(np.argmax(roll))
    t_ms = int((g["t_us"][s][j] - t0) // 1000) - 16
    t_seed = t0 + t_ms * 1000 + 16_500  # a click seeds at the middle of the window shown
    row = int(np.argmin(np.abs(g["t_us"][s] - t_seed)))
    return t_ms, float(g["cx"][s][row]), float(g["cy"][s][row]), t_seed


def walkthrough(recording: Path, shots: Path, *, drone: int = 1) -> dict:
    """Runs the session on ``recording`` (an event file with ``gt_drones``; exports land beside it), writes the
    screenshots :data:`SHOTS` into ``shots`` and returns what was observed, with the exported labels' IoU,
    precision and recall against the ground truth over the events after the seed."""
    from playwright.sync_api import sync_playwright

    shots.mkdir(parents=True, exist_ok=True)
    ann = Annotation.open(recording)
    t0 = ann.source.t_start_us
    with EventFile(recording) as ef:
        gt = ef.read_labels("target")
        t_ev = ef.read(0, ef.n_events).t
        t_ms, cx, cy, _ = busiest_moment(ef, drone, t0)
    app = AnnotatorApp(ann, port=0)
    obs: dict = {"drone": drone, "gt_xy": [cx, cy]}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport=PAGE)
            s = Session(app, page)
            page.goto(app.url)
            pose = start_pose(app.W, app.H)
            s.until(lambda: s.client_camera() is not None
                    and np.allclose(s.client_camera().position, pose.position, atol=0.5)
                    and np.allclose(np.abs(s.client_camera().wxyz), pose.wxyz, atol=1e-4),
                    "the tab to report the start camera")
            s.until(lambda: s.renderer is not None, "the page to report its WebGL renderer")
            obs["renderer"] = s.renderer
            if any(w in s.renderer.lower() for w in ("swiftshader", "llvmpipe", "softpipe", "software")):
                note = page.locator(".mantine-Notification-closeButton")  # viser's "software WebGL" notice
                note.first.wait_for(state="visible", timeout=30_000)
                note.first.click()
                note.first.wait_for(state="hidden", timeout=30_000)

            app.t_slider.value = t_ms - 33
            s.until(lambda: app.frame.t_us == t0 + (t_ms - 33) * 1000, "the frame one window earlier")
            page.keyboard.press("L")
            s.until(lambda: app.t_slider.value == t_ms, "the L hotkey to step one window", 10)
            obs["hotkey_stepped"] = True
            obs["trackers_before_click"] = len(ann.spec.trackers)
            s.until(lambda: app.frame.t_us == t0 + t_ms * 1000, "the frame of the drone's busiest window")
            s.shown("the drone's busiest window")
            s.shot(shots, SHOTS[0], "the drone's busiest window")

            n0 = len(ann.spec.trackers)
            page.mouse.click(*s.page_xy(cx, cy))
            s.until(lambda: len(ann.spec.trackers) == n0 + 1, "the click to seed a tracker", 10)
            trk = ann.spec.trackers[-1]
            obs.update(seed_t_us=trk.t_us, seed_xy=[trk.x, trk.y], camera=s.client_camera()._asdict())

            page.get_by_role("tab", name="Propagate").click()
            page.get_by_role("button", name="Propagate forward").click()
            s.until(lambda: ann.jobs.current is not None and ann.jobs.current.state != "running"
                    and ann.forward.k_valid == ann.forward.n_blocks, "forward propagation to finish", 120)
            obs["job"] = ann.jobs.current.state
            app.t_slider.value = t_ms + 400
            s.until(lambda: app.frame.t_us == t0 + (t_ms + 400) * 1000, "the frame 400 ms later")
            s.shown("400 ms after the seed")
            s.shot(shots, SHOTS[1], "the propagated view")
            page.get_by_role("tab", name="Annotate").click()
            s.shot(shots, SHOTS[2], "the Annotate tab")

            # shift-click centres a 4x zoom on the drone: 1 px events become 4x4 blocks
            m = [mk for mk in ann.marks(app.t_us(), app.window_us()) if mk.id == trk.id]
            obs["zoom"] = None
            if m:
                xy = s.page_xy(m[0].x, m[0].y)
                page.keyboard.down("Shift")
                page.mouse.click(*xy)
                page.keyboard.up("Shift")
                s.until(lambda: app.frame.zoom == 4, "the 4x zoom frame")
                obs["zoom"] = app.viewport.zoom
                s.shown("the 4x zoom")
                s.shot(shots, SHOTS[3], "the zoomed view")
            app.zoom.value = "1"
            s.until(lambda: app.frame.zoom == 1, "the unzoomed frame")

            page.get_by_role("tab", name="Export").click()
            page.get_by_role("button", name="Labelled event file (.h5)").click()
            out = recording.parent / f"{recording.name.split('.')[0]}.labels.h5"
            s.until(lambda: out.name in app.export_md.content, "the .h5 export", 60)
            page.get_by_role("button", name="EV-UAV .npz").click()
            s.until(lambda: ".labels.npz" in app.export_md.content, "the .npz export", 60)
            obs["exports"] = sorted(f.name for f in recording.parent.glob("*.labels.*"))
            s.shot(shots, SHOTS[4], "the Export tab")
            browser.close()
        with EventFile(out) as ef:
            lab = ef.read_labels("target")
        after = t_ev >= trk.t_us
        a, b = lab[after] == trk.target, gt[after] == drone
        obs.update(iou_after_seed=round(float((a & b).sum() / max(1, (a | b).sum())), 4),
                   recall=round(float((a & b).sum() / max(1, b.sum())), 4),
                   precision=round(float((a & b).sum() / max(1, a.sum())), 4),
                   labelled_events=int(a.sum()), gt_events_after_seed=int(b.sum()))
        return obs
    finally:
        app.stop()
        ann.close()


def demo_copy(folder: Path) -> Path:
    """The demo recording (``dataset.synth.demo_recording``) copied into ``folder`` (exports go beside it)."""
    from dataset.synth import demo_recording

    folder.mkdir(parents=True, exist_ok=True)
    dst = folder / "demo.h5"
    shutil.copy(demo_recording(), dst)
    return dst
