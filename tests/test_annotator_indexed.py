"""The indexed-colour view (annotator.indexed) shows exactly the RGB view's event pixels, and its palette PNG
decodes (OpenCV, an independent decoder) to the same image."""

from __future__ import annotations

import cv2
import numpy as np

from annotator.indexed import PALETTE, encode_png_indexed, render_indexed, to_rgb
from annotator.render import Viewport, render_events


def test_indexed_view_equals_rgb_view_and_png_round_trips():
    rng = np.random.default_rng(5)
    n, w, h = 5000, 320, 200
    x = rng.integers(0, w, n).astype(np.uint16)
    y = rng.integers(0, h, n).astype(np.uint16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    tgt = np.where(rng.random(n) < 0.2, rng.integers(1, 15, n), 0).astype(np.int32)
    for vp in (Viewport(), Viewport(zoom=4, x0=50, y0=30), Viewport(scale=2)):
        idx = render_indexed(x, y, p, tgt, width=w, height=h, viewport=vp)
        rgb = render_events(x, y, p, tgt, width=w, height=h, viewport=vp)
        assert np.array_equal(to_rgb(idx), rgb)
        png = encode_png_indexed(idx)
        back = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.array_equal(back, rgb)
    # a single event stays one sharp pixel of its colour
    idx = render_indexed(np.array([7], np.uint16), np.array([5], np.uint16), np.array([1], np.uint8),
                         np.array([2], np.int32), width=16, height=12)
    assert np.count_nonzero(idx) == 1 and tuple(PALETTE[idx[5, 7]]) == tuple(render_events(
        np.array([7], np.uint16), np.array([5], np.uint16), np.array([1], np.uint8), np.array([2], np.int32),
        width=16, height=12)[5, 7])
