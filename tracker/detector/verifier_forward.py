"""Inference of the verifier network without PyTorch: folded weights as plain arrays, a Numba forward pass.

The network (:class:`tracker.detector.verifier_net.VerifierNet`) is, with eval-mode batch norm folded into each
convolution (w' = w * g / sqrt(var + eps), b' = beta - mean * g / sqrt(var + eps))::

    h0 = relu(conv3x3/2(I; w0, b0))                                   stem, 128 -> 64 px
    a  = relu(conv3x3/s(h; w1, b1));  h' = relu(conv3x3/1(a; w2, b2) + conv1x1/s(h; ws, bs))   three times
    out = W_head . mean_xy(h3) + b_head                               (logit, a, b)

Activations are channels-last float32 ``[H, W, C]``. An event patch is almost all zero, so most of every
feature map equals one *background* vector: the value the layer gives where its whole receptive field is
background (for the stem relu(b0); for a 3x3 convolution relu(b + sum_{ky,kx} w[ky,kx]^T bg_in)). Each layer
keeps a mask of the pixels that differ from its background (those whose receptive field reaches a pixel the
mask marks, or the zero padding) and computes only those; the rest are the background vector, which is never
written into the map: every reader takes the background where the mask is 0, and each layer's loops over a
map test only the pixels near the bounding box of its marked input, so a nearly empty patch costs little more
than its non-zero pixels. The result is the dense network's up to float rounding (summation order), which
:func:`forward_dense` checks in the tests.

Weights on disk: an ``.npz`` of the folded arrays (:func:`save_arrays` / :func:`load_arrays`), written by
``esuav train-verifier`` beside the ``.pt`` it trains, so the detector never imports torch.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from dataset.atomic import atomic_path
from dataset.errors import EsuavError

PATCH = 128
ARRAYS_FORMAT = "esuav-verifier-arrays"
ARRAYS_VERSION = 1


class ResBlockArrays(NamedTuple):
    """One folded residual block: 3x3 convs ``w1`` [3,3,Cin,Cout] / ``w2`` [3,3,Cout,Cout], 1x1 shortcut ``ws``
    [Cin,Cout], biases [Cout], stride of ``w1`` and the shortcut."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    ws: np.ndarray
    bs: np.ndarray
    stride: int


class VerifierArrays(NamedTuple):
    """The folded network: stem ``stem_w`` [3,3,C] / ``stem_b`` [C], three blocks, ``head_w`` [3,C4],
    ``head_b`` [3]."""

    stem_w: np.ndarray
    stem_b: np.ndarray
    blocks: tuple
    head_w: np.ndarray
    head_b: np.ndarray


def save_arrays(arrays: VerifierArrays, path: str | os.PathLike, **meta) -> None:
    """Writes the folded arrays as an uncompressed ``.npz`` (atomic: complete or absent)."""
    d = {"format": np.array(ARRAYS_FORMAT), "version": np.array(ARRAYS_VERSION),
         "stem_w": arrays.stem_w, "stem_b": arrays.stem_b, "head_w": arrays.head_w, "head_b": arrays.head_b,
         "n_blocks": np.array(len(arrays.blocks))}
    for i, blk in enumerate(arrays.blocks):
        for name in ("w1", "b1", "w2", "b2", "ws", "bs"):
            d[f"block{i}_{name}"] = getattr(blk, name)
        d[f"block{i}_stride"] = np.array(blk.stride)
    d["meta"] = np.array(json.dumps(meta))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **d)


def load_arrays(path: str | os.PathLike) -> tuple[VerifierArrays, dict]:
    """Reads an ``.npz`` written by :func:`save_arrays` (no pickles) and checks every shape."""
    path = Path(path)
    if not path.exists():
        raise EsuavError("no such verifier weights file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != ARRAYS_FORMAT or int(z["version"]) != ARRAYS_VERSION:
                raise ValueError("format")
            f32 = lambda k: np.ascontiguousarray(z[k], np.float32)  # noqa: E731
            blocks = []
            for i in range(int(z["n_blocks"])):
                blocks.append(ResBlockArrays(*(f32(f"block{i}_{n}") for n in ("w1", "b1", "w2", "b2", "ws", "bs")),
                                             int(z[f"block{i}_stride"])))
            arrays = VerifierArrays(f32("stem_w"), f32("stem_b"), tuple(blocks), f32("head_w"), f32("head_b"))
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except (KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile, EOFError):
        raise EsuavError("not a verifier arrays file (.npz from esuav train-verifier)", path=path) from None
    _check_shapes(arrays, path)
    return arrays, meta


def _check_shapes(a: VerifierArrays, path) -> None:
    c = a.stem_b.size
    ok = a.stem_w.shape == (3, 3, c) and len(a.blocks) == 3
    for blk in a.blocks:
        co = blk.b1.size
        ok = ok and blk.w1.shape == (3, 3, c, co) and blk.w2.shape == (3, 3, co, co) and blk.b2.shape == (co,)
        ok = ok and blk.ws.shape == (c, co) and blk.bs.shape == (co,) and blk.stride in (1, 2)
        c = co
    ok = ok and a.head_w.shape == (3, c) and a.head_b.shape == (3,)
    if not ok:
        raise EsuavError("verifier arrays file has inconsistent shapes", path=path)


# ----------------------------------------------------------------------------------------------------------
# kernels


@njit(cache=True, nogil=True, inline="always")
def _grow(box, i, j):
    """Grows the bounding box ``box`` = [i0, i1, j0, j1] (inclusive; empty when i1 < i0) by pixel (i, j)."""
    if i < box[0]:
        box[0] = i
    if i > box[1]:
        box[1] = i
    if j < box[2]:
        box[2] = j
    if j > box[3]:
        box[3] = j


@njit(cache=True, nogil=True, inline="always")
def _reset(mask, box):
    """Clears ``mask`` and empties ``box``."""
    mask[:, :] = 0
    box[0] = mask.shape[0]
    box[1] = -1
    box[2] = mask.shape[1]
    box[3] = -1


@njit(cache=True, nogil=True)
def _stem(img, w, b, out, mask, box, bg):
    """Stem on one patch: conv3x3 stride 2 pad 1 (1 -> C) + ReLU into ``out`` [64,64,C], scattering each
    non-zero input pixel into the at most 2x2 outputs it reaches; ``mask`` marks the outputs reached (``box``
    their bounding box); an unmarked output is the background relu(b), ``bg`` (its entries in ``out`` are not
    written)."""
    hin, win = img.shape
    ho, wo, nc = out.shape
    for c in range(nc):
        bg[c] = b[c] if b[c] > 0.0 else 0.0
    _reset(mask, box)
    for y in range(hin):
        row = img[y]
        for x in range(win):
            v = row[x]
            if v == 0.0:
                continue
            for i in range(y >> 1, min((y + 1) >> 1, ho - 1) + 1):     # output i reads rows 2i-1 .. 2i+1
                ky = y + 1 - 2 * i
                for j in range(x >> 1, min((x + 1) >> 1, wo - 1) + 1):
                    kx = x + 1 - 2 * j
                    if mask[i, j] == 0:
                        mask[i, j] = 1
                        _grow(box, i, j)
                        for c in range(nc):
                            out[i, j, c] = b[c]
                    for c in range(nc):
                        out[i, j, c] += v * w[ky, kx, c]
    for i in range(box[0], box[1] + 1):
        for j in range(box[2], box[3] + 1):
            if mask[i, j] != 0:
                for c in range(nc):
                    if out[i, j, c] < 0.0:
                        out[i, j, c] = 0.0


@njit(cache=True, nogil=True)
def _conv3x3(h, hmask, hbox, hbg, w, b, st, relu, out, omask, obox, obg, cols, res, pix):
    """3x3 convolution, pad 1, stride ``st`` (+ ReLU) of a map ``h`` [H,W,Ci] whose unmarked pixels (``hmask``
    0; all of them outside the bounding box ``hbox``) are ``hbg``; ``w`` [9*Ci, Co] (rows ordered ky, kx, ci).
    ``obg`` = the output where the receptive field is all background; only outputs whose receptive field
    touches a marked input or the padding are computed (and marked in ``omask``, bounding box ``obox``), as one
    matrix product of their gathered receptive fields (``cols``) with ``w``, in row-major order; the others are
    ``obg`` (not written). ``cols`` [>=Ho*Wo*9*Ci], ``res`` [>=Ho*Wo*Co] and ``pix`` [>=Ho*Wo] are flat
    scratch."""
    H, W, ci = h.shape
    Ho, Wo, co = out.shape
    k9 = 9 * ci
    m_max = Ho * Wo
    cm = cols[:m_max * k9].reshape(m_max, k9)
    for c in range(co):
        s = b[c]
        for k in range(k9):
            s += hbg[k % ci] * w[k, c]
        obg[c] = s if (s > 0.0 or not relu) else 0.0
    _reset(omask, obox)
    n = 0
    for i in range(Ho):
        y0 = i * st - 1
        pad_row = y0 < 0 or y0 + 2 >= H
        rows_hit = y0 <= hbox[1] and y0 + 2 >= hbox[0]
        for j in range(Wo):
            x0 = j * st - 1
            need = pad_row or x0 < 0 or x0 + 2 >= W
            if not need and rows_hit and x0 <= hbox[3] and x0 + 2 >= hbox[2]:
                for y in range(y0, y0 + 3):
                    for x in range(x0, x0 + 3):
                        if hmask[y, x] != 0:
                            need = True
            if not need:
                continue
            omask[i, j] = 1
            _grow(obox, i, j)
            pix[n] = i * Wo + j
            k = 0
            for y in range(y0, y0 + 3):
                for x in range(x0, x0 + 3):
                    if 0 <= y < H and 0 <= x < W:
                        if hmask[y, x] != 0:
                            for q in range(ci):
                                cm[n, k + q] = h[y, x, q]
                        else:
                            for q in range(ci):
                                cm[n, k + q] = hbg[q]
                    else:
                        for q in range(ci):
                            cm[n, k + q] = 0.0
                    k += ci
            n += 1
    if n == 0:
        return
    r = res[:n * co].reshape(n, co)
    np.dot(cols[:n * k9].reshape(n, k9), w, r)
    for m in range(n):
        i = pix[m] // Wo
        j = pix[m] - i * Wo
        for c in range(co):
            v = r[m, c] + b[c]
            if relu and v < 0.0:
                v = 0.0
            out[i, j, c] = v


@njit(cache=True, nogil=True, fastmath=True)
def _shortcut_add_relu(h, hmask, hbg, wst, bs, st, o, omask, obox, obg):
    """o <- relu(o + ws h[::st, ::st] + bs) in place (``wst`` [Co,Ci]; unmarked pixels of ``h`` are ``hbg``, of
    ``o`` ``obg``); ``omask`` and ``obox`` grow by the shortcut's marked pixels and ``obg`` becomes the
    background of the sum."""
    Ho, Wo, co = o.shape
    ci = h.shape[2]
    for i in range(Ho):
        for j in range(Wo):
            hm = hmask[i * st, j * st] != 0
            om = omask[i, j] != 0
            if not om and not hm:
                continue
            for c in range(co):
                s = bs[c]
                if hm:
                    for q in range(ci):
                        s += h[i * st, j * st, q] * wst[c, q]
                else:
                    for q in range(ci):
                        s += hbg[q] * wst[c, q]
                v = (o[i, j, c] if om else obg[c]) + s
                o[i, j, c] = v if v > 0.0 else 0.0
            if not om:
                omask[i, j] = 1
                _grow(obox, i, j)
    for c in range(co):
        s = bs[c]
        for q in range(ci):
            s += hbg[q] * wst[c, q]
        v = obg[c] + s
        obg[c] = v if v > 0.0 else 0.0


@njit(cache=True, nogil=True)
def forward_kernel(patches, stem_w, stem_b,
                   w1a, b1a, w2a, b2a, wsa, bsa, sa,
                   w1b, b1b, w2b, b2b, wsb, bsb, sb,
                   w1c, b1c, w2c, b2c, wsc, bsc, sc,
                   head_w, head_b,
                   h0, m0, g0, a1, am1, ag1, h1, m1, g1, a2, am2, ag2, h2, m2, g2, a3, am3, ag3, h3, m3, g3,
                   boxes, cols, res, pix, out):
    """(logit, a, b) of each patch ``patches`` float32[B,128,128] into ``out`` float64[B,3]; the other arrays
    are the folded weights and preallocated scratch maps, with one bounding box per map in ``boxes`` int64[7, 4]
    (:class:`ArrayVerifierNet` owns them)."""
    H3, W3, C3 = h3.shape
    x0, x1, x2, x3, x4, x5, x6 = boxes[0], boxes[1], boxes[2], boxes[3], boxes[4], boxes[5], boxes[6]
    for n in range(patches.shape[0]):
        _stem(patches[n], stem_w, stem_b, h0, m0, x0, g0)
        _conv3x3(h0, m0, x0, g0, w1a, b1a, sa, True, a1, am1, x1, ag1, cols, res, pix)
        _conv3x3(a1, am1, x1, ag1, w2a, b2a, 1, False, h1, m1, x2, g1, cols, res, pix)
        _shortcut_add_relu(h0, m0, g0, wsa, bsa, sa, h1, m1, x2, g1)
        _conv3x3(h1, m1, x2, g1, w1b, b1b, sb, True, a2, am2, x3, ag2, cols, res, pix)
        _conv3x3(a2, am2, x3, ag2, w2b, b2b, 1, False, h2, m2, x4, g2, cols, res, pix)
        _shortcut_add_relu(h1, m1, g1, wsb, bsb, sb, h2, m2, x4, g2)
        _conv3x3(h2, m2, x4, g2, w1c, b1c, sc, True, a3, am3, x5, ag3, cols, res, pix)
        _conv3x3(a3, am3, x5, ag3, w2c, b2c, 1, False, h3, m3, x6, g3, cols, res, pix)
        _shortcut_add_relu(h2, m2, g2, wsc, bsc, sc, h3, m3, x6, g3)
        for r in range(head_w.shape[0]):
            s = np.float64(head_b[r])
            for k in range(C3):
                m = 0.0
                for i in range(H3):
                    for j in range(W3):
                        m += np.float64(h3[i, j, k] if m3[i, j] != 0 else g3[k])
                s += np.float64(head_w[r, k]) * (m / (H3 * W3))
            out[n, r] = s


def _as_matrix(w: np.ndarray) -> np.ndarray:
    """[3,3,Ci,Co] -> [9*Ci, Co] (rows ky, kx, ci), the layout :func:`_conv3x3` multiplies by."""
    return np.ascontiguousarray(w.reshape(-1, w.shape[-1]))


class ArrayVerifierNet:
    """The verifier network from :class:`VerifierArrays`: ``__call__(patches float32[B,128,128]) -> float64[B,3]``
    (logit, a, b), one patch at a time in Numba (scratch maps allocated once here)."""

    def __init__(self, arrays: VerifierArrays) -> None:
        self.arrays = arrays
        c0 = arrays.stem_b.size
        side = PATCH // 2
        maps = [(np.zeros((side, side, c0), np.float32), np.zeros((side, side), np.uint8), np.zeros(c0, np.float32))]
        for blk in arrays.blocks:
            side //= blk.stride
            co = blk.b1.size
            for _ in range(2):   # a (after conv1) and h (block output)
                maps.append((np.zeros((side, side, co), np.float32), np.zeros((side, side), np.uint8),
                             np.zeros(co, np.float32)))
        self._maps = [m for trio in maps for m in trio]
        n_out = max(m[0].shape[0] * m[0].shape[1] for m in maps[1:])
        k_max = 9 * max(max(blk.w1.shape[2], blk.w2.shape[2]) for blk in arrays.blocks)
        c_max = max(blk.b1.size for blk in arrays.blocks)
        self._scratch = [np.zeros((7, 4), np.int64), np.zeros(n_out * k_max, np.float32),
                         np.zeros(n_out * c_max, np.float32), np.zeros(n_out, np.int64)]
        self._wargs = [arrays.stem_w, arrays.stem_b]
        for blk in arrays.blocks:
            self._wargs += [_as_matrix(blk.w1), blk.b1, _as_matrix(blk.w2), blk.b2,
                            np.ascontiguousarray(blk.ws.T), blk.bs, blk.stride]
        self._wargs += [arrays.head_w, arrays.head_b]

    def __call__(self, patches: np.ndarray) -> np.ndarray:
        p = np.ascontiguousarray(patches, np.float32)
        out = np.zeros((p.shape[0], 3), np.float64)
        if p.shape[0]:
            forward_kernel(p, *self._wargs, *self._maps, *self._scratch, out)
        return out


def forward_dense(arrays: VerifierArrays, patches: np.ndarray) -> np.ndarray:
    """The same function as :class:`ArrayVerifierNet`, dense and in plain NumPy (an independent reference for
    the tests): every pixel of every map computed, float64."""
    x = np.asarray(patches, np.float64)[..., None]                        # [B,128,128,1]

    def conv(h, w, b, st):
        bsz, hh, ww, ci = h.shape
        hp = np.zeros((bsz, hh + 2, ww + 2, ci))
        hp[:, 1:-1, 1:-1] = h
        ho = (hh - 1) // st + 1
        acc = np.zeros((bsz, ho, ho, w.shape[-1])) + b
        for ky in range(3):
            for kx in range(3):
                acc += hp[:, ky:ky + st * (ho - 1) + 1:st, kx:kx + st * (ho - 1) + 1:st] @ w[ky, kx]
        return acc

    h = np.maximum(conv(x, arrays.stem_w.astype(np.float64)[:, :, None, :], arrays.stem_b, 2), 0)
    for blk in arrays.blocks:
        a = np.maximum(conv(h, blk.w1.astype(np.float64), blk.b1, blk.stride), 0)
        o = conv(a, blk.w2.astype(np.float64), blk.b2, 1)
        h = np.maximum(o + h[:, ::blk.stride, ::blk.stride] @ blk.ws.astype(np.float64) + blk.bs, 0)
    return h.mean(axis=(1, 2)) @ arrays.head_w.T.astype(np.float64) + arrays.head_b
