"""Surface of Active Events (SAE) fed by unassociated events, with the throttling grid of the MCE.

The SAE holds, per pixel xi, the timestamp T(xi) of the latest event there that no blob took (Benosman et al.
2013; AEMOT feeds it only unassociated events, ``angus-apps/AEMOT`` ``main.cpp``). Beside it a coarse grid of
``cell x cell`` px counts the unassociated events of the current control step and remembers the latest one per
cell: the MCE runs at most once per cell and step, on that latest event ("run on unassociated events only,
throttled").

State: :class:`Sae`, a NamedTuple of preallocated arrays (like :class:`tracker.state.BlobState`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

NEVER = -(2 ** 62)


class Sae(NamedTuple):
    """The SAE and its throttling grid (``GH x GW`` cells of ``cell`` px).

    Fields:
        T       int64[H, W]    latest unassociated timestamp, us; ``NEVER`` = -2**62 where none yet
        cell_n  int32[GH, GW]  unassociated events in the current control step
        cell_x  int32[GH, GW]  x of the cell's latest unassociated event, px
        cell_y  int32[GH, GW]  y of it, px
        cell_t  int64[GH, GW]  t of it, us
    """

    T: np.ndarray
    cell_n: np.ndarray
    cell_x: np.ndarray
    cell_y: np.ndarray
    cell_t: np.ndarray


def new_sae(width: int, height: int, *, cell: int = 32) -> Sae:
    """Fresh SAE state for a ``width x height`` px sensor and a throttling grid of ``cell`` px."""
    gw, gh = (width + cell - 1) // cell, (height + cell - 1) // cell
    return Sae(
        T=np.full((height, width), NEVER, np.int64),
        cell_n=np.zeros((gh, gw), np.int32),
        cell_x=np.zeros((gh, gw), np.int32),
        cell_y=np.zeros((gh, gw), np.int32),
        cell_t=np.zeros((gh, gw), np.int64),
    )


@njit(cache=True, nogil=True)
def sae_add(T, cell_n, cell_x, cell_y, cell_t, cell, x, y, t, take):
    """Writes the events with ``take[i] != 0`` into the SAE and the cell counters (no allocation)."""
    for i in range(t.shape[0]):
        if take[i] == 0:
            continue
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        T[yi, xi] = t[i]
        gy = yi // cell
        gx = xi // cell
        cell_n[gy, gx] += 1
        cell_x[gy, gx] = xi
        cell_y[gy, gx] = yi
        cell_t[gy, gx] = t[i]


@njit(cache=True, nogil=True)
def sae_image(T, cx, cy, t_now, rho_per_us, window_us, size, out):
    """Renders the decayed SAE patch of ``size x size`` px centred on (cx, cy) into ``out`` (uint8).

    out[r, c] = 255 exp(-rho (t_now - T)) for pixels active within ``window_us``, else 0; pixels outside the
    sensor are 0. Returns the number of active pixels.
    """
    h, w = T.shape
    half = size // 2
    n = 0
    for r in range(size):
        yy = cy - half + r
        for c in range(size):
            xx = cx - half + c
            v = 0
            if 0 <= yy < h and 0 <= xx < w:
                dt = t_now - T[yy, xx]
                if 0 <= dt <= window_us:
                    v = int(255.0 * np.exp(-rho_per_us * dt) + 0.5)
                    if v < 1:
                        v = 1
                    n += 1
            out[r, c] = v
    return n


@njit(cache=True, nogil=True)
def decay_lut(rho_per_us, window_us):
    """uint8[window_us + 2]: entry dt (0..window_us) is the value :func:`sae_image` gives a pixel of age dt us
    (the same expression, at least 1); the last entry, 0, is the value of an inactive pixel."""
    lut = np.zeros(window_us + 2, np.uint8)
    for dt in range(window_us + 1):
        v = int(255.0 * np.exp(-rho_per_us * dt) + 0.5)
        if v < 1:
            v = 1
        lut[dt] = v
    return lut


@njit(cache=True, nogil=True, inline="always")
def _render_lut(T, cx, cy, t_now, lut, size, dst, off):
    """:func:`sae_image_lut` into ``dst[off:off + size, off:off + size]`` (``dst`` C-contiguous, any integer
    type). Branch-free per pixel (in clutter the active test is unpredictable): the age taken as unsigned makes
    ``0 <= dt <= window`` one comparison and the index is clamped onto the table's final 0; a patch inside the
    sensor skips the border tests."""
    h, w = T.shape
    half = size // 2
    zero = np.uint64(lut.shape[0] - 1)   # the index of the inactive value 0
    n = 0
    x0 = cx - half
    y0 = cy - half
    if x0 >= 0 and y0 >= 0 and x0 + size <= w and y0 + size <= h:
        for r in range(size):
            src = T[y0 + r]
            o = dst[off + r]
            for c in range(size):
                u = min(np.uint64(t_now - src[x0 + c]), zero)
                n += u != zero
                o[off + c] = lut[u]
        return n
    for r in range(size):
        yy = y0 + r
        inside_y = 0 <= yy < h
        o = dst[off + r]
        for c in range(size):
            xx = x0 + c
            u = zero
            if inside_y and 0 <= xx < w:
                u = min(np.uint64(t_now - T[yy, xx]), zero)
            n += u != zero
            o[off + c] = lut[u]
    return n


@njit(cache=True, nogil=True)
def sae_image_lut(T, cx, cy, t_now, lut, size, out):
    """:func:`sae_image` with the decay read from ``lut`` (:func:`decay_lut`; window = lut size - 2): the same
    image, without an exponential per pixel. Returns the number of active pixels."""
    return _render_lut(T, cx, cy, t_now, lut, size, out, 0)


@njit(cache=True, nogil=True)
def sae_patch_activity(T, cx, cy, t_now, window_us, size, radius):
    """(n_patch, n_near): the active SAE pixels (``0 <= t_now - T <= window_us`` us) of the ``size`` px patch
    centred on (cx, cy) px (the pixels :func:`sae_image_lut` renders, so n_patch is its count), and those of them
    within ``radius`` px of (cx, cy) in both axes (a (2 radius + 1) px square)."""
    h, w = T.shape
    half = size // 2
    x0 = cx - half
    y0 = cy - half
    n = 0
    near = 0
    for yy in range(max(y0, 0), min(y0 + size, h)):
        row = T[yy]
        ny = abs(yy - cy) <= radius
        for xx in range(max(x0, 0), min(x0 + size, w)):
            dt = t_now - row[xx]
            if 0 <= dt <= window_us:
                n += 1
                if ny and abs(xx - cx) <= radius:
                    near += 1
    return n, near


@njit(cache=True, nogil=True)
def sae_plane_fit(T, cx, cy, t_now, window_us, size):
    """Least-squares plane t = a x + b y + c through the active SAE pixels of the patch (the linear-regression
    motion estimate of the --no-mce ablation, and the MCE's speed estimate).

    Returns (n_points, r2, vx, vy): active pixels, coefficient of determination, and the normal flow
    velocity in px/s (grad t / |grad t|^2, converted from us); vx = vy = 0 when the plane is degenerate.
    """
    h, w = T.shape
    half = size // 2
    sx = sy = st = sxx = syy = sxy = sxt = syt = stt = 0.0
    n = 0
    for r in range(size):
        yy = cy - half + r
        if yy < 0 or yy >= h:
            continue
        for c in range(size):
            xx = cx - half + c
            if xx < 0 or xx >= w:
                continue
            dt = t_now - T[yy, xx]
            if dt < 0 or dt > window_us:
                continue
            fx = float(c - half)
            fy = float(r - half)
            ft = -float(dt)
            n += 1
            sx += fx; sy += fy; st += ft
            sxx += fx * fx; syy += fy * fy; sxy += fx * fy
            sxt += fx * ft; syt += fy * ft; stt += ft * ft
    if n < 3:
        return n, 0.0, 0.0, 0.0
    # centred normal equations
    mx = sx / n; my = sy / n; mt = st / n
    cxx = sxx / n - mx * mx; cyy = syy / n - my * my; cxy = sxy / n - mx * my
    cxt = sxt / n - mx * mt; cyt = syt / n - my * mt; ctt = stt / n - mt * mt
    det = cxx * cyy - cxy * cxy
    if det <= 1e-9 or ctt <= 1e-9:
        return n, 0.0, 0.0, 0.0
    a = (cyy * cxt - cxy * cyt) / det   # us per px
    b = (cxx * cyt - cxy * cxt) / det
    r2 = (a * cxt + b * cyt) / ctt
    g2 = a * a + b * b
    if g2 <= 1e-12:
        return n, r2, 0.0, 0.0
    # t increases along the motion: velocity = grad / |grad|^2 px/us -> px/s
    return n, r2, a / g2 * 1e6, b / g2 * 1e6


def gaussian_kernel_q8(sigma: float) -> np.ndarray:
    """int32[k]: OpenCV's fixed-point Gaussian kernel of ``cv2.GaussianBlur(img_uint8, (0, 0), sigma)``.

    k = round(6 sigma + 1) | 1 (OpenCV's size for 8-bit images); the sampled Gaussian, normalised, is quantised
    to 8 fractional bits by OpenCV's error diffusion from the outside in, and the centre tap takes what makes the
    sum exactly 256 (``getGaussianKernelFixedPoint_ED``). With :func:`sae_image_blur` this reproduces OpenCV's
    bit-exact 8-bit blur (test against ``cv2.GaussianBlur``)."""
    sigma = float(sigma)
    if not sigma > 0:
        raise ValueError("sigma must be > 0 px")
    n = int(np.floor(sigma * 6.0 + 1.0 + 0.5)) | 1
    x = np.arange(n) - (n - 1) / 2.0
    v = np.exp(-x * x / (2.0 * sigma * sigma))
    v /= v.sum()
    k = np.zeros(n, np.int64)
    err = 0.0
    for i in range(n // 2):
        adj = v[i] * 256.0 + err
        q = int(np.round(adj))
        err = adj - q
        k[i] = k[n - 1 - i] = q
    k[n // 2] = 256 - 2 * int(k[: n // 2].sum())
    return k.astype(np.int32)


@njit(cache=True, nogil=True)
def sae_image_blur(T, cx, cy, t_now, lut, size, kq, pad, hbuf, acc, out, min_active):
    """:func:`sae_image_lut` followed by OpenCV's 8-bit fixed-point Gaussian blur (kernel ``kq`` from
    :func:`gaussian_kernel_q8`, border reflect-101), in one call on preallocated buffers.

    Scratch: ``pad`` int32[size + 2r, size + 2r], ``hbuf`` int32[size + 2r, size], ``acc`` int32[size]
    (r = len(kq) // 2 < size). ``out`` uint8[size, size] receives (sum_ij kq_i kq_j img + 2^15) >> 16, the same
    integers as ``cv2.GaussianBlur(img, (0, 0), sigma)`` (integer arithmetic: the pass order does not matter).
    Returns the number of active pixels of the unblurred image; below ``min_active`` ``out`` is left as it was
    (the caller has no use for the blur)."""
    r = kq.shape[0] // 2
    n = _render_lut(T, cx, cy, t_now, lut, size, pad, r)
    if n < min_active:
        return n
    # reflect-101 border (OpenCV's BORDER_DEFAULT): the columns of the image rows, then whole rows
    last = r + size - 1
    for i in range(r, r + size):
        row = pad[i]
        for j in range(1, r + 1):
            row[r - j] = row[r + j]
            row[last + j] = row[last - j]
    for j in range(1, r + 1):
        pad[r - j, :] = pad[r + j, :]
        pad[last + j, :] = pad[last - j, :]
    # horizontal pass (exact, 8 fractional bits), symmetric taps paired; row views keep the loops vectorisable
    k0 = kq[r]
    for i in range(size + 2 * r):
        src = pad[i]
        dst = hbuf[i]
        for c in range(size):
            dst[c] = k0 * src[c + r]
        for k in range(r):
            kk = kq[k]
            a = src[k:k + size]
            b = src[2 * r - k:2 * r - k + size]
            for c in range(size):
                dst[c] += kk * (a[c] + b[c])
    # vertical pass (16 fractional bits), rounded to uint8 as OpenCV's ufixedpoint32 -> uint8
    for i in range(size):
        mid = hbuf[i + r]
        for c in range(size):
            acc[c] = k0 * mid[c]
        for k in range(r):
            kk = kq[k]
            a = hbuf[i + k]
            b = hbuf[i + 2 * r - k]
            for c in range(size):
                acc[c] += kk * (a[c] + b[c])
        o = out[i]
        for c in range(size):
            o[c] = (acc[c] + 32768) >> 16
    return n
