"""The web app through viser's websocket protocol (no browser): two tabs, a click seeds, a button propagates.

Uses viser's private message classes and wire format (pinned: viser 1.1): server -> client frames are
``[8 B inner length][8 B zstd length][zstd msgpack][binary buffers]``, client -> server plain msgpack. Each
step waits, with a deadline, for the state it caused: the tabs' received GUI, the app's connected clients and
frame counter, the tracker list, the job state.
"""

from __future__ import annotations

import asyncio
import time

import msgspec
import numpy as np
import viser
import websockets
import zstandard
from viser import _messages as M

from annotator.app import AnnotatorApp, CameraPose, start_pose
from annotator.model import Annotation
from annotator.render import Viewport
from test_annotator_model import W, H, drone_centre, make_scene


def decode(raw: bytes) -> list[dict]:
    n_inner = int.from_bytes(raw[:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
    return msgspec.msgpack.decode(inner)["messages"]


def enc(msg) -> bytes:
    return msgspec.msgpack.encode(msg.as_serializable_dict())


class Tab:
    """One headless browser tab: a reader task collects GUI elements by label and the latest markdown."""

    def __init__(self, ws):
        self.ws = ws
        self.gui: dict[str, dict] = {}
        self.md: dict[str, str] = {}
        self.reader = asyncio.ensure_future(self._read())

    async def _read(self) -> None:
        async for raw in self.ws:
            for m in decode(raw):
                props = m.get("props") if isinstance(m.get("props"), dict) else {}
                if m["type"].startswith("Gui") and "uuid" in m and props.get("label") is not None:
                    self.gui[props["label"]] = m
                if m["type"] == "GuiMarkdownMessage" or props.get("_markdown") is not None:
                    self.md[m["uuid"]] = props.get("_markdown") or props.get("content") or ""
                if m["type"] == "GuiUpdateMessage" and m["uuid"] in self.md:
                    upd = m.get("updates", {})
                    self.md[m["uuid"]] = upd.get("_markdown", upd.get("content", self.md[m["uuid"]]))

    def tracker_table(self) -> str | None:
        rows = [v for v in self.md.values() if "| tracker |" in v or "no trackers yet" in v]
        return rows[-1] if rows else None

    async def send_camera(self, pose) -> None:
        await self.ws.send(enc(M.ViewerCameraMessage(
            wxyz=pose.wxyz, position=pose.position, fov=pose.fov, near=0.01, far=1e5,
            image_height=pose.image_height, image_width=pose.image_width, look_at=(W / 2, H / 2, 0.0),
            up_direction=(0.0, -1.0, 0.0))))

    async def click_from(self, eye, x: float, y: float) -> None:
        """A click whose ray runs from the camera at ``eye`` through sensor pixel ``(x, y)`` on the image plane
        (z = 0, 1 unit = 1 px at zoom 1)."""
        d = np.array([x, y, 0.0]) - np.asarray(eye, float)
        d /= np.linalg.norm(d)
        await self.ws.send(enc(M.ScenePointerMessage(
            event_type="click", ray_origin=tuple(map(float, eye)), ray_direction=tuple(map(float, d)),
            screen_pos=((0.5, 0.5),), modifier=None)))

    async def press(self, label: str) -> None:
        await self.ws.send(enc(M.GuiUpdateMessage(uuid=self.gui[label]["uuid"], updates={"value": True})))

    async def set(self, label: str, value) -> None:
        await self.ws.send(enc(M.GuiUpdateMessage(uuid=self.gui[label]["uuid"], updates={"value": value})))


async def until(cond, what: str, timeout: float = 30.0) -> None:
    """Polls ``cond`` while the tabs' readers run; AssertionError at the deadline."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        await asyncio.sleep(0.02)


def test_two_tabs_click_seed_propagate(tmp_path):
    path = tmp_path / "scene.h5"
    ev, gt = make_scene(path, drones=(1,))
    ann = Annotation.open(path, block_us=100_000)
    app = AnnotatorApp(ann, port=0)
    url = f"ws://127.0.0.1:{app.port}/?token={app.token}"
    t_ms = 300
    t0 = ann.source.t_start_us
    cx, cy = (float(v) for v in drone_centre(t0 + t_ms * 1000 + 16_500, 1))
    pose = start_pose(W, H)

    async def scenario():
        kw = dict(subprotocols=[f"viser-v{viser.__version__}"], max_size=100 * 2**20)
        async with websockets.connect(url, **kw) as ws1, websockets.connect(url, **kw) as ws2:
            a, b = Tab(ws1), Tab(ws2)
            await until(lambda: all({"t (ms)", "Propagate forward"} <= set(t.gui) for t in (a, b)),
                        "both tabs to receive the panel")
            # a camera message that reaches the server before it has hooked the tab's camera is not counted:
            # report again until both tabs are (the app's own counter, with the same deadline)
            end = time.monotonic() + 30.0
            while len(app.cameras) < 2:
                assert time.monotonic() < end, "timed out after 30 s waiting for both tabs to count as connected"
                await a.send_camera(pose)
                await b.send_camera(pose)
                try:
                    await until(lambda: len(app.cameras) == 2, "both tabs to count as connected", timeout=2.0)
                except AssertionError:
                    pass
            await a.set("t (ms)", t_ms)
            await until(lambda: app.frame.t_us == t0 + t_ms * 1000, "the frame at the slider's new time")
            await a.click_from(pose.position, cx, cy)
            await until(lambda: len(ann.spec.trackers) == 1, "the click to seed a tracker")
            await b.press("Propagate forward")  # the other tab propagates
            await until(lambda: ann.jobs.current is not None and ann.jobs.current.state == "done"
                        and ann.forward.k_valid == ann.forward.n_blocks,
                        "the forward propagation to finish", 120)
            await until(lambda: a.tracker_table() == app.trackers_md.content == b.tracker_table(),
                        "both tabs to show the app's tracker list")
            for t in (a, b):
                t.reader.cancel()
            return a, b

    try:
        a, b = asyncio.run(scenario())
        trk = ann.spec.trackers[0]
        assert abs(trk.x - cx) < 0.01 and abs(trk.y - cy) < 0.01  # the ray hit the right pixel
        assert trk.t_us == t0 + t_ms * 1000 + 16_500  # middle of the 33 ms window
        lab = ann.labels(0, ev.size)
        after = ev.t >= trk.t_us
        inter = ((lab[after] > 0) & (gt[after] > 0)).sum() / max(1, ((lab[after] > 0) | (gt[after] > 0)).sum())
        assert inter > 0.8
        assert "| 1" in a.tracker_table()  # both tabs were told the same tracker list, with tracker 1
    finally:
        app.stop()
        ann.close()


def test_screen_of_pixel_inverts_a_click(tmp_path):
    """The click position the browser test uses: the start camera frames the image with an 8 % margin, so for
    a 1280x720 sensor on a 1280x720 canvas, pixel p shows at centre + (p - centre) / 1.08; at a zoom, the plane
    shows the viewport; and a ray from a turned camera through the returned screen point hits the pixel."""
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=200_000)
    ann = Annotation.open(path)
    app = AnnotatorApp(ann, port=0)
    try:
        big = CameraPose((1.0, 0.0, 0.0, 0.0), start_pose(1280, 720).position, 0.9, 1280, 720)
        for x, y in [(0.0, 0.0), (640.0, 360.0), (1279.0, 100.0), (387.0, 286.5)]:
            sx, sy = app.screen_of_pixel(x, y, big)
            assert abs(sx - (640 + (x - 640) / 1.08)) < 1e-6 and abs(sy - (360 + (y - 360) / 1.08)) < 1e-6
        app.viewport = Viewport(zoom=4, x0=100, y0=50)
        assert np.allclose(app.screen_of_pixel(100 + 320 / 4, 50 + 180 / 4, big),
                           (640 + (320 - 640) / 1.08, 360 + (180 - 360) / 1.08))
        app.viewport = Viewport()
        # a camera turned by 10 degrees about y and moved: unproject the screen point with the pinhole model
        ang = np.deg2rad(10.0)
        wxyz = (float(np.cos(ang / 2)), 0.0, float(np.sin(ang / 2)), 0.0)
        cam = CameraPose(wxyz, (40.0, 70.0, -300.0), 0.7, 900, 600)
        rot = viser.transforms.SO3(np.array(wxyz)).as_matrix()
        f = 300 / np.tan(0.35)
        for x, y in [(80.0, 60.0), (10.0, 110.0)]:
            sx, sy = app.screen_of_pixel(x, y, cam)
            d = rot @ np.array([(sx - 450) / f, (sy - 300) / f, 1.0])
            assert np.allclose(app.pixel_of_ray(cam.position, d), (x, y), atol=1e-6)
    finally:
        app.stop()
        ann.close()


def test_no_hotkey_moves_the_camera():
    """viser's client moves or rotates the camera while W A S D Q E or an arrow key is held, whatever else the
    key does: a plain hotkey on one of them would tilt the image plane at every press."""
    from annotator.app import HOTKEYS, VISER_CAMERA_KEYS

    plain = {key.upper() if len(key) == 1 else key for key, mod in HOTKEYS.values() if mod is None}
    assert not plain & VISER_CAMERA_KEYS, plain & VISER_CAMERA_KEYS
    assert {"Next window", "Previous window", "Delete selected tracker from here"} <= set(HOTKEYS)
