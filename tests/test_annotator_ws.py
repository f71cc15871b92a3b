"""The web app through viser's websocket protocol (no browser): two tabs, a click seeds, a button propagates.

Uses viser's private message classes and wire format (pinned: viser 1.1): server -> client frames are
``[8 B inner length][8 B zstd length][zstd msgpack][binary buffers]``, client -> server plain msgpack.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

msgspec = pytest.importorskip("msgspec")
websockets = pytest.importorskip("websockets")
zstandard = pytest.importorskip("zstandard")
viser = pytest.importorskip("viser")
from viser import _messages as M  # noqa: E402

from annotator.app import AnnotatorApp  # noqa: E402
from annotator.model import Annotation  # noqa: E402
from test_annotator_model import W, H, drone_centre, make_scene  # noqa: E402


def decode(raw: bytes) -> list[dict]:
    n_inner = int.from_bytes(raw[:8], "little")
    n_comp = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
    return msgspec.msgpack.decode(inner)["messages"]


def enc(msg) -> bytes:
    return msgspec.msgpack.encode(msg.as_serializable_dict())


class Tab:
    """One headless browser tab: collects GUI elements by label and the latest markdown contents."""

    def __init__(self, ws):
        self.ws = ws
        self.gui: dict[str, dict] = {}
        self.md: dict[str, str] = {}

    async def pump(self, seconds: float) -> None:
        end = time.time() + seconds
        while time.time() < end:
            try:
                raw = await asyncio.wait_for(self.ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            for m in decode(raw):
                props = m.get("props") if isinstance(m.get("props"), dict) else {}
                if m["type"].startswith("Gui") and "uuid" in m and props.get("label") is not None:
                    self.gui[props["label"]] = m
                if m["type"] == "GuiMarkdownMessage" or props.get("_markdown") is not None:
                    self.md[m["uuid"]] = props.get("_markdown") or props.get("content") or ""
                if m["type"] == "GuiUpdateMessage" and m["uuid"] in self.md:
                    upd = m.get("updates", {})
                    self.md[m["uuid"]] = upd.get("_markdown", upd.get("content", self.md[m["uuid"]]))

    async def connect_camera(self) -> None:
        await self.ws.send(enc(M.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(W / 2, H / 2, -400.0), fov=0.9, near=0.01, far=1000.0,
            image_height=720, image_width=1280, look_at=(W / 2, H / 2, 0.0), up_direction=(0.0, -1.0, 0.0))))

    async def click_pixel(self, x: float, y: float) -> None:
        await self.ws.send(enc(M.ScenePointerMessage(
            event_type="click", ray_origin=(x, y, -400.0), ray_direction=(0.0, 0.0, 1.0),
            screen_pos=((0.5, 0.5),), modifier=None)))

    async def press(self, label: str) -> None:
        await self.ws.send(enc(M.GuiUpdateMessage(uuid=self.gui[label]["uuid"], updates={"value": True})))

    async def set(self, label: str, value) -> None:
        await self.ws.send(enc(M.GuiUpdateMessage(uuid=self.gui[label]["uuid"], updates={"value": value})))


def test_two_tabs_click_seed_propagate(tmp_path):
    path = tmp_path / "scene.h5"
    ev, gt = make_scene(path, drones=(1,))
    ann = Annotation.open(path, block_us=100_000)
    app = AnnotatorApp(ann, port=0)
    url = f"ws://127.0.0.1:{app.port}/?token={app.token}"
    t_ms = 300
    cx, cy = (float(v) for v in drone_centre(ann.source.t_start_us + t_ms * 1000 + 16_500, 1))

    async def scenario():
        kw = dict(subprotocols=[f"viser-v{viser.__version__}"], max_size=100 * 2**20)
        async with websockets.connect(url, **kw) as ws1, websockets.connect(url, **kw) as ws2:
            a, b = Tab(ws1), Tab(ws2)
            await asyncio.gather(a.pump(1.5), b.pump(1.5))
            await a.connect_camera()
            await b.connect_camera()
            await a.set("t (ms)", t_ms)
            await a.pump(0.5)
            assert app.t_slider.value == t_ms
            await a.click_pixel(cx, cy)
            await asyncio.gather(a.pump(1.0), b.pump(1.0))
            assert len(ann.spec.trackers) == 1
            await b.press("Propagate forward")  # the other tab propagates
            for _ in range(100):
                await asyncio.gather(a.pump(0.1), b.pump(0.1))
                if not ann.jobs.busy() and ann.forward.k_valid == ann.forward.n_blocks:
                    break
            await asyncio.gather(a.pump(0.8), b.pump(0.8))
            return a, b

    a, b = asyncio.run(scenario())
    try:
        trk = ann.spec.trackers[0]
        assert abs(trk.x - cx) < 0.01 and abs(trk.y - cy) < 0.01  # the ray hit the right pixel
        assert trk.t_us == ann.source.t_start_us + t_ms * 1000 + 16_500  # middle of the 33 ms window
        lab = ann.labels(0, ev.size)
        after = ev.t >= trk.t_us
        inter = ((lab[after] > 0) & (gt[after] > 0)).sum() / max(1, ((lab[after] > 0) | (gt[after] > 0)).sum())
        assert inter > 0.8
        # both tabs were told the same tracker list
        rows_a = [v for v in a.md.values() if "| tracker |" in v]
        rows_b = [v for v in b.md.values() if "| tracker |" in v]
        assert rows_a and rows_b and rows_a[-1] == rows_b[-1] and "| 1" in rows_a[-1]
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
