"""The indexed-colour view (annotator.indexed) shows exactly the RGB view's event pixels, and its palette PNG
decodes (OpenCV, an independent decoder) to the same image."""

from __future__ import annotations

import cv2
import numpy as np

from annotator.indexed import PALETTE, encode_png_indexed, render_indexed, to_rgb
from annotator.render import Viewport, render_events


def reference_view(x, y, p, tgt, w, h, vp):
    """The view painted event by event in plain Python: background, then every unlabelled event (ON light grey,
    OFF blue), then every labelled one in its UAV's colour; each sensor pixel a zoom x scale block."""
    from annotator.render import BACKGROUND, OFF_RGB, ON_RGB, uav_colour

    vp = vp.clamp(w, h)
    img = np.empty((h * vp.scale, w * vp.scale, 3), np.uint8)
    img[...] = BACKGROUND
    k = vp.px
    for labelled in (False, True):
        for i in range(x.size):
            if (tgt[i] > 0) != labelled:
                continue
            u0, v0 = (int(x[i]) - vp.x0) * k, (int(y[i]) - vp.y0) * k
            if 0 <= u0 < img.shape[1] and 0 <= v0 < img.shape[0]:
                img[v0:v0 + k, u0:u0 + k] = uav_colour(tgt[i]) if labelled else (ON_RGB if p[i] else OFF_RGB)
    return img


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
        assert np.array_equal(rgb, reference_view(x, y, p, tgt, w, h, vp))
        png = encode_png_indexed(idx)
        back = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.array_equal(back, rgb)
    # a single event stays one sharp pixel of its colour
    idx = render_indexed(np.array([7], np.uint16), np.array([5], np.uint16), np.array([1], np.uint8),
                         np.array([2], np.int32), width=16, height=12)
    assert np.count_nonzero(idx) == 1 and tuple(PALETTE[idx[5, 7]]) == tuple(render_events(
        np.array([7], np.uint16), np.array([5], np.uint16), np.array([1], np.uint8), np.array([2], np.int32),
        width=16, height=12)[5, 7])
