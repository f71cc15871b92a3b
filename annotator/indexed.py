"""The view as an indexed-colour image: one byte per pixel into a fixed palette, sent as a palette PNG.

The events are painted by :func:`annotator.render.render_indexed` (the kernel the RGB view shares: background, ON
light grey, OFF blue, labelled events in their UAV's colour painted last; every sensor pixel a ``zoom x scale``
block, so single-pixel events stay sharp), with the tracker overlay drawn in palette colours without
anti-aliasing. A 1280x720 frame is 0.9 MB of indices instead
of 2.7 MB of RGB, and a PNG of colour type 3 (palette) at zlib level 1 encodes in a few milliseconds: the
encoder is :func:`encode_png_indexed` (PNG 1.2: IHDR, PLTE, one IDAT of filter-0 rows, IEND).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from annotator.render import (I_BG, I_OFF, I_ON, I_TRAIL, I_UAV, PALETTE, UAV_PALETTE,  # noqa: F401 (re-exported)
                              TrackerMark, Viewport, draw_marks, render_indexed, splat_indexed)


def uav_index(target: int) -> int:
    return I_UAV + (int(target) - 1) % len(UAV_PALETTE)


def draw_trackers_indexed(img: np.ndarray, marks: list[TrackerMark], *, viewport: Viewport, gate: float = 9.21,
                          selected: int | None = None) -> np.ndarray:
    """The overlay of :func:`annotator.render.draw_marks` in palette colours (8-connected lines, no
    anti-aliasing) onto the index image ``img`` in place."""
    import cv2

    return draw_marks(img, marks, viewport=viewport, gate=gate, selected=selected, colour=uav_index,
                      trail_colour=lambda t: uav_index(t) - I_UAV + I_TRAIL, line=cv2.LINE_8)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


_PLTE = _chunk(b"PLTE", PALETTE.tobytes())
_ROWS: dict[tuple, np.ndarray] = {}


def encode_png_indexed(idx: np.ndarray, *, level: int = 1) -> bytes:
    """PNG bytes (colour type 3, 8 bit, :data:`PALETTE`) of an index image (H x W uint8)."""
    h, w = idx.shape
    buf = _ROWS.get((h, w))
    if buf is None:
        buf = np.zeros((h, w + 1), np.uint8)  # column 0: filter type 0 (none) of every row
        _ROWS.clear()
        _ROWS[(h, w)] = buf
    buf[:, 1:] = idx
    ihdr = _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
    return b"\x89PNG\r\n\x1a\n" + ihdr + _PLTE + _chunk(b"IDAT", zlib.compress(buf.data, level)) + \
        _chunk(b"IEND", b"")


def to_rgb(idx: np.ndarray) -> np.ndarray:
    """The RGB image an index image shows."""
    return PALETTE[idx]
