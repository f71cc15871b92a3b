"""The clickable timeline: the strip of UAV lanes under the sensor image in the 3D scene. Pure parts (image,
time of a point) against direct computations; then through viser's websocket protocol (no browser): a click on
the strip moves the view to that time and seeds nothing, while a click on the sensor image still seeds."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import viser
import websockets
from viser import _messages as M

from annotator import timeline as TL
from annotator.app import AnnotatorApp, start_pose
from annotator.model import Annotation
from test_annotator_model import W, H, drone_centre, make_scene
from test_annotator_ws import Tab, enc, until


def test_strip_time_and_image():
    t0, t1 = 1_000_000, 11_000_000
    assert TL.strip_time(0.0, width=1280, t0_us=t0, t1_us=t1) == t0
    assert TL.strip_time(1280.0, width=1280, t0_us=t0, t1_us=t1) == t1
    assert TL.strip_time(320.0, width=1280, t0_us=t0, t1_us=t1) == 3_500_000
    assert TL.strip_time(-5.0, width=1280, t0_us=t0, t1_us=t1) == t0  # clamped
    lanes = [TL.Lane(1, None, spans=[(2_000_000, 4_000_000)], ends=[(4_000_000, "lost")]),
             TL.Lane(1, 7, spans=[(2_000_000, 4_000_000)])]
    img = TL.strip(lanes, t0_us=t0, t1_us=t1, width=1000, height=24, cursor_us=8_000_000, window_us=33_000)
    assert img.shape == (24, 1000, 3)
    row = img[6]
    from annotator.render import uav_colour
    lit = np.flatnonzero((row == uav_colour(1)).all(axis=1))
    # column c shows time t0 + (c + 0.5) / 1000 (t1 - t0): the span 2-4 s is columns 100..299
    assert lit.min() == 100 and lit.max() == 299, (lit.min(), lit.max())
    assert (img[10, 300] == (255, 40, 40)).all()  # the loss
    assert (img[10, 700] == (0, 200, 255)).all()  # the view window at 8 s
    y_top, y_bot, sw = TL.strip_geometry(1280, 720)
    assert 720 < y_top < y_bot <= 720 * 1.04 and sw == 1280  # inside the start camera's bottom margin


def test_click_on_the_strip_moves_the_view_and_seeds_nothing(tmp_path):
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,))
    ann = Annotation.open(path, block_us=100_000)
    app = AnnotatorApp(ann, port=0)
    url = f"ws://127.0.0.1:{app.port}/?token={app.token}"
    pose = start_pose(W, H)
    src = ann.source
    y_top, y_bot, sw = TL.strip_geometry(W, H)

    def ray_to(u, v):
        d = np.array([u, v, 0.0]) - np.asarray(pose.position, float)
        return tuple(map(float, pose.position)), tuple(map(float, d / np.linalg.norm(d)))

    async def scenario():
        kw = dict(subprotocols=[f"viser-v{viser.__version__}"], max_size=100 * 2**20)
        async with websockets.connect(url, **kw) as ws:
            tab = Tab(ws)
            await until(lambda: "t (ms)" in tab.gui, "the panel")
            end = time.monotonic() + 30.0
            while not app.cameras:
                assert time.monotonic() < end, "the tab never counted as connected"
                await tab.send_camera(pose)
                try:
                    await until(lambda: bool(app.cameras), "the camera", timeout=2.0)
                except AssertionError:
                    pass
            # zoomed in 4x: without the strip's own handling, the ray's point under the image would map to a
            # sensor pixel inside the sensor and seed there
            app.zoom.value = "4"
            await until(lambda: app.viewport.zoom == 4, "the zoom")
            assert app.pixel_of_ray(*ray_to(0.7 * sw, 0.5 * (y_top + y_bot)))[1] < H
            u = 0.7 * sw
            want = TL.strip_time(u, width=sw, t0_us=src.t_start_us, t1_us=src.t_end_us)
            o, d = ray_to(u, 0.5 * (y_top + y_bot))
            # what a browser sends for a click on a scene node: the node's click, then the scene's
            await ws.send(enc(M.SceneNodeClickMessage(name="/timeline_strip", instance_index=None, ray_origin=o,
                                                      ray_direction=d, screen_pos=(0.5, 0.97), modifier=None)))
            await ws.send(enc(M.ScenePointerMessage(event_type="click", ray_origin=o, ray_direction=d,
                                                    screen_pos=((0.5, 0.97),), modifier=None)))
            await until(lambda: app.review.strip_clicks == 1, "the strip's click callback")
            await until(lambda: app.t_us() <= want < app.t_us() + app.window_us(), "the view to move there")
            await until(lambda: app.frame.t_us == app.t_us(), "the frame of the new time")
            assert not ann.spec.trackers  # the scene-level click under the image seeded nothing
            # a click on the sensor image still seeds
            app.zoom.value = "1"
            await until(lambda: app.viewport.zoom == 1, "the zoom back to 1")
            t_mid = app.t_us() + app.window_us() // 2
            cx, cy = (float(v) for v in drone_centre(t_mid, 1))
            o, d = ray_to(cx, cy)
            await ws.send(enc(M.ScenePointerMessage(event_type="click", ray_origin=o, ray_direction=d,
                                                    screen_pos=((0.5, 0.5),), modifier=None)))
            await until(lambda: len(ann.spec.trackers) == 1, "the click on the image to seed")
            tab.reader.cancel()

    try:
        asyncio.run(scenario())
    finally:
        app.stop()
        ann.close()
