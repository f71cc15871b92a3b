"""Drawing primitives: the row layout the renderer reads, and NumPy helpers that fill rows for many steps at once.

Every object in a scene is drawn, at each render time, as a few primitives composited in linear intensity over
the static background (painter's order)::

    I <- I (1 - c) + I_prim c,    c = coverage(pixel) * alpha,    coverage in [0, 1]

A primitive is one row of ``K`` float64 values; an object contributes a fixed number of rows per step, so the
whole scene at ``S`` render times is one ``(S, P, K)`` array. Coordinates are px with pixel centres at integers.

Row layout (column indices below):

``KIND``   NONE (skipped), ELLIPSE, SEGMENT, RECT, TEXTURE
``TAG``    owner tag: 0 none, 1 clutter, ``16 * target + part`` for a drone part (target >= 1)
``INT``    intensity (linear, 0..1); ``ALPHA`` opacity multiplier (0..1)
``P0..P7`` kind parameters:
    ELLIPSE  cx, cy, a, b (semi-axes, px), cos(angle), sin(angle)
    SEGMENT  x0, y0, x1, y1, half-width (px): a capsule
    RECT     x0, y0, x1, y1 (continuous edges, px): exact area coverage
    TEXTURE  x0, y0 (top-left), tw, th (texels), offset into the texture buffer, dx_top, dx_bottom, dy: the
             texture is shifted by dx(y) = dx_bottom + (dx_top - dx_bottom) (1 - (y - y0) / th) and dy
``BX0, BY0, BX1, BY1``  inclusive integer pixel box outside which coverage is zero
"""

from __future__ import annotations

import numpy as np

K = 16
KIND, TAG, INT, ALPHA = 0, 1, 2, 3
P0 = 4
BX0, BY0, BX1, BY1 = 12, 13, 14, 15

NONE, ELLIPSE, SEGMENT, RECT, TEXTURE = 0, 1, 2, 3, 4

TAG_NONE = 0
TAG_CLUTTER = 1
PART_BITS = 4  # tag = target << PART_BITS | part


def drone_tag(target: int, part: int) -> int:
    return (int(target) << PART_BITS) | int(part)


def empty(S: int, n: int) -> np.ndarray:
    """``(S, n, K)`` rows of kind NONE with empty boxes."""
    out = np.zeros((S, n, K), np.float64)
    out[..., BX0] = out[..., BY0] = 1.0
    out[..., BX1] = out[..., BY1] = 0.0
    return out


def _box(out, j, xlo, ylo, xhi, yhi, on):
    out[:, j, BX0] = np.where(on, np.floor(xlo), 1.0)
    out[:, j, BY0] = np.where(on, np.floor(ylo), 1.0)
    out[:, j, BX1] = np.where(on, np.ceil(xhi), 0.0)
    out[:, j, BY1] = np.where(on, np.ceil(yhi), 0.0)


def ellipse(out, j, on, tag, inten, alpha, cx, cy, a, b, angle=0.0):
    """Fills row ``j`` of ``out`` (S, n, K) with ellipses; all arguments broadcast over the S steps."""
    on = np.broadcast_to(on, (out.shape[0],))
    out[:, j, KIND] = np.where(on, ELLIPSE, NONE)
    out[:, j, TAG] = tag
    out[:, j, INT] = inten
    out[:, j, ALPHA] = alpha
    c, s = np.cos(angle), np.sin(angle)
    cx, cy, a, b = np.broadcast_arrays(cx, cy, a, b)
    out[:, j, P0:P0 + 6] = np.stack(np.broadcast_arrays(cx, cy, a, b, c, s), axis=-1)
    r = np.maximum(a, b) + 1.0
    _box(out, j, cx - r, cy - r, cx + r, cy + r, on)


def segment(out, j, on, tag, inten, alpha, x0, y0, x1, y1, hw):
    """Fills row ``j`` with capsules of half-width ``hw`` px from (x0, y0) to (x1, y1)."""
    on = np.broadcast_to(on, (out.shape[0],))
    out[:, j, KIND] = np.where(on, SEGMENT, NONE)
    out[:, j, TAG] = tag
    out[:, j, INT] = inten
    out[:, j, ALPHA] = alpha
    x0, y0, x1, y1, hw = np.broadcast_arrays(x0, y0, x1, y1, hw)
    out[:, j, P0:P0 + 5] = np.stack((x0, y0, x1, y1, hw), axis=-1)
    e = hw + 1.0
    _box(out, j, np.minimum(x0, x1) - e, np.minimum(y0, y1) - e, np.maximum(x0, x1) + e, np.maximum(y0, y1) + e, on)


def rect(out, j, on, tag, inten, alpha, x0, y0, x1, y1):
    """Fills row ``j`` with axis-aligned rectangles [x0, x1] x [y0, y1] (continuous px)."""
    on = np.broadcast_to(on, (out.shape[0],))
    out[:, j, KIND] = np.where(on, RECT, NONE)
    out[:, j, TAG] = tag
    out[:, j, INT] = inten
    out[:, j, ALPHA] = alpha
    x0, y0, x1, y1 = np.broadcast_arrays(x0, y0, x1, y1)
    out[:, j, P0:P0 + 4] = np.stack((x0, y0, x1, y1), axis=-1)
    _box(out, j, x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5, on)


def texture(out, j, on, tag, alpha, x0, y0, tw, th, offset, dx_top, dx_bottom, dy):
    """Fills row ``j`` with a shifted texture (intensity and alpha planes at ``offset`` in the texture buffer)."""
    on = np.broadcast_to(on, (out.shape[0],))
    out[:, j, KIND] = np.where(on, TEXTURE, NONE)
    out[:, j, TAG] = tag
    out[:, j, INT] = 0.0
    out[:, j, ALPHA] = alpha
    dx_top, dx_bottom, dy = np.broadcast_arrays(dx_top, dx_bottom, dy)
    out[:, j, P0:P0 + 8] = np.stack(np.broadcast_arrays(x0, y0, tw, th, offset, dx_top, dx_bottom, dy), axis=-1)
    m = np.maximum(np.abs(dx_top), np.abs(dx_bottom))
    _box(out, j, x0 - m - 1.0, y0 - np.abs(dy) - 1.0, x0 + tw + m, y0 + th + np.abs(dy), on)


def object_boxes(rows: np.ndarray) -> np.ndarray:
    """Union box ``(S, 4)`` int64 (x0, y0, x1, y1 inclusive; x1 < x0 when empty) of an object's rows (S, n, K)."""
    on = rows[..., KIND] != NONE
    big = 1e9
    x0 = np.where(on, rows[..., BX0], big).min(axis=1)
    y0 = np.where(on, rows[..., BY0], big).min(axis=1)
    x1 = np.where(on, rows[..., BX1], -big).max(axis=1)
    y1 = np.where(on, rows[..., BY1], -big).max(axis=1)
    out = np.stack((x0, y0, x1, y1), axis=-1)
    out[~on.any(axis=1)] = (1, 1, 0, 0)
    return out.astype(np.int64)
