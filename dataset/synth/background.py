"""The static background: a view from a ground camera (sky, skyline, street), linear intensity 0..1.

The camera does not move, so the background itself never fires; it only sets the contrast that moving objects
make against it (a dark drone against bright sky fires strongly, the same drone over a building barely).

Layout (fractions of the height ``H``): sky above the horizon ``h = 0.58 H`` (bright, vertical gradient, faint
static clouds); a skyline of buildings with window grids rising above the horizon; a sidewalk band at
``0.74-0.80 H``, a road at ``0.80-0.95 H`` with lane marks, and kerb/grass below. That is the ``urban`` kind;
the other kinds (``BACKGROUNDS``) move the horizon and change the skyline:

========== ======= ========================================================================================
kind       horizon skyline
========== ======= ========================================================================================
urban      0.58 H  buildings 0.04-0.30 H tall
sky        0.92 H  none: open sky down to a strip of ground (sidewalk 0.93-0.95 H, road below)
buildings  0.78 H  tall, close blocks 0.25-0.70 H (sidewalk 0.82-0.86 H, road 0.86-0.98 H)
streets    0.40 H  low buildings 0.03-0.18 H over a deep street (sidewalk 0.52-0.60 H, road 0.60-0.92 H)
========== ======= ========================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Layout:
    """Where things are, px."""

    horizon: float
    sidewalk: tuple[float, float]
    road: tuple[float, float]
    lanes: tuple[float, ...]


BACKGROUNDS = ("urban", "sky", "buildings", "streets")
# kind: horizon, sidewalk, road (fractions of H), building height range (fractions of H), building width range px
_KINDS = {
    "urban": (0.58, (0.74, 0.80), (0.80, 0.95), (0.04, 0.30), (40, 220)),
    "sky": (0.92, (0.93, 0.95), (0.95, 1.0), None, None),
    "buildings": (0.78, (0.82, 0.86), (0.86, 0.98), (0.25, 0.70), (50, 160)),
    "streets": (0.40, (0.52, 0.60), (0.60, 0.92), (0.03, 0.18), (30, 140)),
}


def layout(width: int, height: int, kind: str = "urban") -> Layout:
    H = float(height)
    hz, sw, rd, _, _ = _KINDS[kind]
    road = (rd[0] * H, rd[1] * H)
    return Layout(horizon=hz * H, sidewalk=(sw[0] * H, sw[1] * H), road=road,
                  lanes=(road[0] + 0.30 * (road[1] - road[0]), road[0] + 0.75 * (road[1] - road[0])))


def smooth_noise(rng: np.random.Generator, width: int, height: int, cell: float) -> np.ndarray:
    """Zero-mean, unit-variance-ish smooth random field (float32 (H, W)) with feature size ``cell`` px."""
    gw = max(2, int(np.ceil(width / cell)) + 2)
    gh = max(2, int(np.ceil(height / cell)) + 2)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(g, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    return np.ascontiguousarray(big[:height, :width])


def render_background(rng: np.random.Generator, width: int, height: int,
                      kind: str = "urban") -> tuple[np.ndarray, Layout]:
    """Background linear intensity float32 (H, W) in (0, 1) and its layout (``kind``: one of ``BACKGROUNDS``)."""
    if kind not in _KINDS:
        raise ValueError(f"unknown background {kind!r}")
    W, H = width, height
    lay = layout(W, H, kind)
    _, _, _, b_h, b_w = _KINDS[kind]
    yy = np.arange(H, dtype=np.float32)[:, None]
    img = np.empty((H, W), np.float32)
    hz = lay.horizon
    # sky: brighter towards the horizon haze, faint clouds
    sky = 0.62 + 0.22 * np.clip(yy / max(hz, 1.0), 0, 1) + 0.05 * smooth_noise(rng, W, H, 160.0)
    img[:] = sky
    # skyline: buildings standing on the horizon
    x = -rng.uniform(0, 60) if b_h is not None else float(W)
    while x < W:
        bw = rng.uniform(*b_w)
        bh = rng.uniform(*b_h) * H
        tone = rng.uniform(0.18, 0.50)
        x0, x1 = int(max(x, 0)), int(min(x + bw, W))
        y0, y1 = int(max(hz - bh, 0)), int(min(lay.sidewalk[0], H))
        if x1 > x0 and y1 > y0:
            blk = np.full((y1 - y0, x1 - x0), tone, np.float32)
            wx, wy = rng.uniform(8, 18), rng.uniform(10, 20)
            lit = rng.uniform(0.5, 1.0)
            gx = ((np.arange(x1 - x0)[None, :] % wx) < 0.55 * wx)
            gy = ((np.arange(y1 - y0)[:, None] % wy) < 0.5 * wy)
            win = gx & gy
            blk[win] = tone * rng.uniform(0.55, 0.8) if lit < 0.75 else min(0.95, tone * 1.5)
            img[y0:y1, x0:x1] = blk
        x += bw + rng.uniform(-10, 40)
    # ground
    g0 = int(lay.sidewalk[0])
    img[g0:, :] = 0.42 + 0.03 * smooth_noise(rng, W, H - g0, 30.0)
    r0, r1 = int(lay.road[0]), int(min(lay.road[1], H))
    if r1 > r0:
        img[r0:r1, :] = 0.16 + 0.015 * smooth_noise(rng, W, r1 - r0, 12.0)
    mid = int(0.5 * (lay.road[0] + lay.road[1]))
    if 0 <= mid < H - 2:
        dash = (np.arange(W) % 80) < 40
        img[mid:mid + 2, dash] = 0.7
    if int(lay.road[1]) < H:
        img[int(lay.road[1]):, :] = 0.30 + 0.04 * smooth_noise(rng, W, H - int(lay.road[1]), 8.0)
    return np.clip(img, 0.02, 0.98).astype(np.float32), lay
