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


def test_overlay_is_one_geometry_in_both_views_and_automatic_blobs_are_dotted():
    from annotator.indexed import I_UAV, draw_trackers_indexed, uav_index
    from annotator.render import TrackerMark, draw_trackers
    from tracker.uav.state import auto_id

    none = np.empty(0)
    seeded = TrackerMark(7, 1, 60.0, 50.0, 3.0, 3.0, 0.0, False, none, none)
    auto = TrackerMark(auto_id(2, 0, 1), 2, 200.0, 120.0, 3.0, 3.0, 0.0, False, none, none, auto=True)
    w, h = 320, 200
    idx = np.zeros((h, w), np.uint8)
    draw_trackers_indexed(idx, [seeded, auto], viewport=Viewport())
    rgb = np.zeros((h, w, 3), np.uint8)
    draw_trackers(rgb, [seeded, auto], viewport=Viewport())
    r = 3.0 * np.sqrt(9.21)  # support radius, px
    for m in (seeded, auto):
        mine = idx == uav_index(m.target)
        yy, xx = np.nonzero(mine)
        d = np.hypot(xx - m.x, yy - m.y)
        ring = np.abs(d - r) <= 1.5
        # the same ellipse in the RGB view (anti-aliased: within a pixel of the palette one)
        drawn = rgb.any(axis=2)
        assert all(drawn[max(0, y - 1):y + 2, max(0, x - 1):x + 2].any() for y, x in zip(yy[ring], xx[ring]))
        if m.auto:  # dotted (arcs of 20 of every 40 degrees), no id label beside it
            assert ring.all() and 0.3 * 2 * np.pi * r < ring.sum() < 0.65 * 2 * np.pi * r, ring.sum()
        else:  # a full ellipse and the id to its right
            assert ring.sum() >= 0.8 * 2 * np.pi * r and (xx > m.x + r + 2).any()
    assert set(np.unique(idx).tolist()) <= {0, uav_index(1), uav_index(2)} and I_UAV > 0
