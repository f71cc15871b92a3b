"""The view: the events of a time window drawn as an image at sensor resolution, with the trackers on top.

Each event paints its pixel (one kernel, :func:`splat_indexed`, into palette indices; the RGB view is their colours): ON events light grey, OFF events blue, events labelled for a UAV in that UAV's
colour (painted last, so background activity never hides a drone). A zoom ``z`` shows the sub-rectangle
``[x0, x0 + W / z) x [y0, y0 + H / z)`` with every sensor pixel as a ``z x z`` block (nearest neighbour), so
1 px drones stay visible. Trackers are drawn as their support ellipse (``d^2 = (w1/l1)^2 + (w2/l2)^2 <= gate``,
semi-axes ``sqrt(gate) l`` px), their id, and the trail of their recent positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

BACKGROUND = (22, 22, 26)
ON_RGB = (235, 235, 235)
OFF_RGB = (70, 125, 235)
# saturated, none of them grey or blue-ish like the polarity colours
UAV_PALETTE = np.array([
    (255, 64, 64), (60, 220, 60), (255, 205, 0), (255, 0, 220), (0, 230, 210), (255, 130, 0),
    (170, 255, 80), (255, 110, 170), (160, 90, 255), (120, 255, 200), (230, 160, 60), (255, 255, 120),
], np.uint8)


def uav_colour(target: int) -> tuple[int, int, int]:
    """The colour of UAV ``target`` (>= 1), RGB."""
    return tuple(int(c) for c in UAV_PALETTE[(int(target) - 1) % len(UAV_PALETTE)])


@dataclass(frozen=True)
class Viewport:
    """Which part of the sensor the image shows: zoom factor and top-left sensor pixel (px)."""

    zoom: int = 1
    x0: int = 0
    y0: int = 0
    scale: int = 1  # display upscaling: the image has ``scale`` x the sensor size (sharp pixels on small sensors)

    def clamp(self, width: int, height: int) -> "Viewport":
        z = max(1, int(self.zoom))
        vw, vh = -(-width // z), -(-height // z)
        x0 = int(min(max(self.x0, 0), max(0, width - vw)))
        y0 = int(min(max(self.y0, 0), max(0, height - vh)))
        return Viewport(z, x0, y0, max(1, int(self.scale)))

    def centred(self, cx: float, cy: float, width: int, height: int, zoom: int | None = None) -> "Viewport":
        z = max(1, int(zoom if zoom is not None else self.zoom))
        return Viewport(z, int(round(cx - width / z / 2)), int(round(cy - height / z / 2)),
                        self.scale).clamp(width, height)

    @property
    def px(self) -> int:
        """Image pixels per sensor pixel."""
        return self.zoom * self.scale

    def to_sensor(self, u: float, v: float) -> tuple[float, float]:
        """Point ``(u, v)`` on the image plane (in sensor-size units, px) -> sensor pixel."""
        return self.x0 + u / self.zoom, self.y0 + v / self.zoom

    def to_image(self, x, y):
        """Sensor pixel -> image pixel (centre of its block)."""
        return (np.asarray(x, np.float64) - self.x0 + 0.5) * self.px - 0.5, \
               (np.asarray(y, np.float64) - self.y0 + 0.5) * self.px - 0.5


# the palette of the view: one byte per pixel (annotator.indexed sends these indices as a palette PNG)
I_BG, I_ON, I_OFF = 0, 1, 2
I_UAV = 3  # UAV k (>= 1) is index I_UAV + (k - 1) % 12
I_TRAIL = I_UAV + len(UAV_PALETTE)  # dimmed UAV colours for the trails
PALETTE = np.concatenate([np.array([BACKGROUND, ON_RGB, OFF_RGB], np.uint8), UAV_PALETTE,
                          (UAV_PALETTE.astype(np.float64) * 0.6).astype(np.uint8)]).astype(np.uint8)


@njit(cache=True, nogil=True)
def splat_indexed(img, x, y, p, target, npal, x0, y0, zoom):
    """Paints events into ``img`` (H x W uint8 palette indices): polarity first, labelled events on top."""
    h, w = img.shape[0], img.shape[1]
    n = x.shape[0]
    for rnd in range(2):
        for i in range(n):
            tg = target[i]
            if (rnd == 0) == (tg > 0):
                continue
            u0 = (np.int64(x[i]) - x0) * zoom
            v0 = (np.int64(y[i]) - y0) * zoom
            if u0 < 0 or v0 < 0 or u0 >= w or v0 >= h:
                continue
            if tg > 0:
                c = 3 + (tg - 1) % npal
            elif p[i] > 0:
                c = 1
            else:
                c = 2
            for dv in range(zoom):
                vv = v0 + dv
                if vv >= h:
                    break
                for du in range(zoom):
                    uu = u0 + du
                    if uu >= w:
                        break
                    img[vv, uu] = c


def render_indexed(x, y, p, target, *, width: int, height: int, viewport: Viewport = Viewport(),
                   out: np.ndarray | None = None) -> np.ndarray:
    """The event image as :data:`PALETTE` indices (``scale * height x scale * width`` uint8); sensor size in
    px; ``target`` int32 per event, 0 = none."""
    vp = viewport.clamp(width, height)
    shape = (height * vp.scale, width * vp.scale)
    img = out if out is not None and out.shape == shape else np.empty(shape, np.uint8)
    img.fill(I_BG)
    if target is None:
        target = np.zeros(len(x), np.int32)
    splat_indexed(img, np.ascontiguousarray(x), np.ascontiguousarray(y), np.ascontiguousarray(p),
                  np.ascontiguousarray(target, dtype=np.int32), len(UAV_PALETTE), vp.x0, vp.y0, vp.px)
    return img


def render_events(x, y, p, target, *, width: int, height: int, viewport: Viewport = Viewport(),
                  out: np.ndarray | None = None) -> np.ndarray:
    """The event image (``scale * height x scale * width x 3`` uint8) of one window: the colours of
    :func:`render_indexed`'s indices (one painting kernel for both views); ``target`` int32 per event, 0 = none;
    ``width, height`` are the sensor's, px."""
    idx = render_indexed(x, y, p, target, width=width, height=height, viewport=viewport)
    shape = idx.shape + (3,)
    img = out if out is not None and out.shape == shape else np.empty(shape, np.uint8)
    np.take(PALETTE, idx, axis=0, out=img)
    return img


@dataclass(frozen=True)
class TrackerMark:
    """A tracker to draw: its id, UAV, state at the view time (px, rad) and trail (px); ``auto``: a blob the UAV
    layer spawned (drawn dotted, without a trail, labelled with its UAV rather than an id)."""

    id: int
    target: int
    x: float
    y: float
    l1: float
    l2: float
    theta: float
    lost: bool
    trail_x: np.ndarray
    trail_y: np.ndarray
    auto: bool = False


def draw_marks(img: np.ndarray, marks: list[TrackerMark], *, viewport: Viewport, gate: float, selected: int | None,
               colour, trail_colour, line) -> np.ndarray:
    """The tracker overlay onto ``img`` in place (OpenCV), for both views: support ellipses (semi-axes
    ``sqrt(gate) l`` px), ids, trails, a cross on lost ones; automatic blobs dotted, without trail or id.
    ``colour(target)`` / ``trail_colour(target)``: what to draw with (RGB tuple or palette index); ``line``: the
    OpenCV line type."""
    import cv2

    h, w = img.shape[:2]
    vp = viewport.clamp(w // max(1, viewport.scale), h // max(1, viewport.scale))
    sg = float(np.sqrt(gate))
    for m in marks:
        col = colour(m.target)
        u, v = vp.to_image(m.x, m.y)
        finite = bool(np.isfinite(u) and np.isfinite(v))
        ax = (max(1, int(round(sg * m.l1 * vp.px))), max(1, int(round(sg * m.l2 * vp.px)))) if finite else (1, 1)
        c = (int(round(float(u))), int(round(float(v)))) if finite else (0, 0)
        if m.auto:
            if not finite or m.lost:
                continue
            for a0 in range(0, 360, 40):  # dotted: short arcs
                cv2.ellipse(img, c, ax, float(np.degrees(m.theta)), a0, a0 + 20, col, 1, line)
            continue
        if m.trail_x.size >= 2:
            tu, tv = vp.to_image(m.trail_x, m.trail_y)
            pts = np.stack([tu, tv], axis=1).round().astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, trail_colour(m.target), 1, line)
        if not finite:
            continue
        cv2.ellipse(img, c, ax, float(np.degrees(m.theta)), 0, 360, col, 2 if m.id == selected else 1, line)
        if m.lost:
            cv2.drawMarker(img, c, col, cv2.MARKER_TILTED_CROSS, 8, 1, line)
        label = f"{m.id}" if not m.lost else f"{m.id} lost"
        _put_text(img, label, (int(u + ax[0] + 3), int(v - 3)), col, line)
    return img


def _put_text(img: np.ndarray, text: str, org: tuple[int, int], col, line) -> None:
    """``cv2.putText`` (Hershey simplex, 0.45); on an index image (2-D) through a mask, because OpenCV blends
    the glyphs' edges, which in palette indices would paint other colours of the palette."""
    import cv2

    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    if img.ndim == 3:
        cv2.putText(img, text, org, font, scale, col, 1, line)
        return
    (tw, th), base = cv2.getTextSize(text, font, scale, 1)
    mask = np.zeros((th + base + 4, tw + 4), np.uint8)
    cv2.putText(mask, text, (2, th + 2), font, scale, 255, 1, line)
    x0, y0 = org[0] - 2, org[1] - th - 2
    h, w = img.shape
    a0, b0 = max(0, y0), max(0, x0)
    a1, b1 = min(h, y0 + mask.shape[0]), min(w, x0 + mask.shape[1])
    if a1 > a0 and b1 > b0:
        roi = img[a0:a1, b0:b1]
        roi[mask[a0 - y0:a1 - y0, b0 - x0:b1 - x0] >= 128] = col


def draw_trackers(img: np.ndarray, marks: list[TrackerMark], *, viewport: Viewport, gate: float = 9.21,
                  selected: int | None = None) -> np.ndarray:
    """Draws ellipses, ids and trails onto the RGB ``img`` in place (OpenCV, anti-aliased; :func:`draw_marks`)."""
    import cv2

    return draw_marks(img, marks, viewport=viewport, gate=gate, selected=selected, colour=uav_colour,
                      trail_colour=lambda t: tuple(int(c * 0.6) for c in uav_colour(t)), line=cv2.LINE_AA)


def encode_png(img: np.ndarray, level: int = 1) -> bytes:
    """PNG bytes of an RGB image (fast setting; event images compress well)."""
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
