"""Inference of the verifier network without PyTorch: folded weights as plain arrays, a Numba forward pass.

The network (:class:`tracker.detector.verifier_net.VerifierNet`) is, with eval-mode batch norm folded into each
convolution (w' = w * g / sqrt(var + eps), b' = beta - mean * g / sqrt(var + eps))::

    h0 = relu(conv3x3/2(I; w0, b0))                                   stem, 128 -> 64 px
    a  = relu(conv3x3/s(h; w1, b1));  h' = relu(conv3x3/1(a; w2, b2) + conv1x1/s(h; ws, bs))   three times
    out = W_head . mean_xy(h3) + b_head                               (logit, a, b)

Activations are channels-last float32 ``[H, W, C]``. An event patch is almost all zero, so most of every
feature map equals the map the network gives for the *empty* patch (all zeros), computed once per network
(:func:`dense_maps`): it is relu(b0) everywhere for the stem and, deeper, a fixed map whose border differs from
its interior through the zero padding. Each layer keeps a mask of the pixels that differ from the empty
patch's map (those whose receptive field reaches a pixel the input's mask marks) and computes only those; the
rest are read from the empty patch's map and never written. Masks are cleared, and every loop runs, only over
the bounding box of the marked pixels (grown by the receptive field), so a patch costs about what its non-zero
pixels reach, wherever it lies. The result is the dense network's up to float rounding (summation order),
which :func:`forward_dense` checks in the tests.

Weights on disk: an ``.npz`` of the folded arrays (:func:`save_arrays` / :func:`load_arrays`), written by
``esuav train-verifier`` beside the ``.pt`` it trains, so the detector never imports torch.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import NamedTuple, Sequence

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


MAX_MEMBERS = 16   # networks in one verifier file at most (a bound on what a file may make the loader build)


def _member_arrays(arrays: VerifierArrays, prefix: str) -> dict[str, np.ndarray]:
    d = {f"{prefix}stem_w": arrays.stem_w, f"{prefix}stem_b": arrays.stem_b, f"{prefix}head_w": arrays.head_w,
         f"{prefix}head_b": arrays.head_b, f"{prefix}n_blocks": np.array(len(arrays.blocks))}
    for i, blk in enumerate(arrays.blocks):
        for name in ("w1", "b1", "w2", "b2", "ws", "bs"):
            d[f"{prefix}block{i}_{name}"] = getattr(blk, name)
        d[f"{prefix}block{i}_stride"] = np.array(blk.stride)
    return d


def save_arrays(arrays: VerifierArrays | Sequence[VerifierArrays], path: str | os.PathLike, **meta) -> None:
    """Writes the folded arrays of one network, or of the members of an ensemble (a sequence; their mean logits
    are the verifier's output, :class:`EnsembleNet`), as an uncompressed ``.npz`` (atomic: complete or
    absent). One network is stored under plain names, member k of an ensemble under ``m{k}_`` names."""
    members = [arrays] if isinstance(arrays, VerifierArrays) else list(arrays)
    if not 1 <= len(members) <= MAX_MEMBERS:
        raise EsuavError(f"a verifier ensemble has 1 to {MAX_MEMBERS} members, got {len(members)}")
    d = {"format": np.array(ARRAYS_FORMAT), "version": np.array(ARRAYS_VERSION)}
    if len(members) == 1:
        d.update(_member_arrays(members[0], ""))
    else:
        d["n_members"] = np.array(len(members))
        for k, m in enumerate(members):
            d.update(_member_arrays(m, f"m{k}_"))
    d["meta"] = np.array(json.dumps(meta))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **d)


def load_members(path: str | os.PathLike) -> tuple[tuple[VerifierArrays, ...], dict]:
    """Reads an ``.npz`` written by :func:`save_arrays` (no pickles): the members' arrays (one for a single
    network), every shape checked, and the metadata."""
    path = Path(path)
    if not path.exists():
        raise EsuavError("no such verifier weights file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != ARRAYS_FORMAT or int(z["version"]) != ARRAYS_VERSION:
                raise ValueError("format")
            f32 = lambda k: np.ascontiguousarray(z[k], np.float32)  # noqa: E731
            n_members = int(z["n_members"]) if "n_members" in z.files else 0
            if not 0 <= n_members <= MAX_MEMBERS:
                raise ValueError("members")
            members = []
            for prefix in [f"m{k}_" for k in range(n_members)] or [""]:
                n_blocks = int(z[f"{prefix}n_blocks"])
                if n_blocks != 3:
                    raise ValueError("blocks")
                blocks = []
                for i in range(n_blocks):
                    blocks.append(ResBlockArrays(*(f32(f"{prefix}block{i}_{n}")
                                                   for n in ("w1", "b1", "w2", "b2", "ws", "bs")),
                                                 int(z[f"{prefix}block{i}_stride"])))
                members.append(VerifierArrays(f32(f"{prefix}stem_w"), f32(f"{prefix}stem_b"), tuple(blocks),
                                              f32(f"{prefix}head_w"), f32(f"{prefix}head_b")))
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except (KeyError, ValueError, TypeError, OSError, zipfile.BadZipFile, EOFError):
        raise EsuavError("not a verifier arrays file (.npz from esuav train-verifier)", path=path) from None
    for m in members:
        _check_shapes(m, path)
    return tuple(members), meta


def load_arrays(path: str | os.PathLike) -> tuple[VerifierArrays, dict]:
    """The arrays of a file that holds one network (:func:`load_members` for an ensemble)."""
    members, meta = load_members(path)
    if len(members) != 1:
        raise EsuavError(f"verifier arrays file holds an ensemble of {len(members)} networks", path=path)
    return members[0], meta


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
    """Clears ``mask`` (every marked pixel lies in ``box``, so only the box is cleared) and empties ``box``."""
    for i in range(max(box[0], 0), min(box[1], mask.shape[0] - 1) + 1):
        for j in range(max(box[2], 0), min(box[3], mask.shape[1] - 1) + 1):
            mask[i, j] = 0
    box[0] = mask.shape[0]
    box[1] = -1
    box[2] = mask.shape[1]
    box[3] = -1


@njit(cache=True, nogil=True)
def _stem(img, w, b, out, mask, box):
    """Stem on one patch: conv3x3 stride 2 pad 1 (1 -> C) + ReLU into ``out`` [64,64,C], scattering each
    non-zero input pixel into the at most 2x2 outputs it reaches; ``mask`` marks the outputs reached (``box``
    their bounding box); an unmarked output is the empty patch's, relu(b) (not written into ``out``)."""
    hin, win = img.shape
    ho, wo, nc = out.shape
    _reset(mask, box)
    bits = img.view(np.uint32)
    for y in range(hin):
        row = img[y]
        any_bits = np.uint32(0)
        for x in range(win):              # a branch-free test of the row first: most rows are empty
            any_bits |= bits[y, x]
        if (any_bits & np.uint32(0x7FFFFFFF)) == 0:
            continue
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


@njit(cache=True, nogil=True, inline="always")
def _first_reaching(lo, st):
    """The first output index (stride ``st``, pad 1, 3 taps) whose receptive field reaches input index ``lo``."""
    return max(0, (lo - 1 + st - 1) // st)


@njit(cache=True, nogil=True)
def _conv3x3(h, hmask, hbox, hbg, w, b, st, relu, out, omask, obox, cols, res, pix):
    """3x3 convolution, pad 1, stride ``st`` (+ ReLU) of a map ``h`` [H,W,Ci] whose unmarked pixels (``hmask``
    0; all of them outside the bounding box ``hbox``) equal the empty patch's map ``hbg`` [H,W,Ci]; ``w``
    [9*Ci, Co] (rows ordered ky, kx, ci). Only outputs whose receptive field reaches a marked input differ from
    the empty patch's output (the caller's background map of ``out``); they alone are computed (and marked in
    ``omask``, bounding box ``obox``), as one matrix product of their gathered receptive fields (``cols``) with
    ``w``, in row-major order. ``cols`` [>=Ho*Wo*9*Ci], ``res`` [>=Ho*Wo*Co] and ``pix`` [>=Ho*Wo] are flat
    scratch."""
    H, W, ci = h.shape
    Ho, Wo, co = out.shape
    k9 = 9 * ci
    _reset(omask, obox)
    if hbox[1] < hbox[0]:
        return
    cm = cols[:Ho * Wo * k9].reshape(Ho * Wo, k9)
    n = 0
    for i in range(_first_reaching(hbox[0], st), min(Ho - 1, (hbox[1] + 1) // st) + 1):
        y0 = i * st - 1
        for j in range(_first_reaching(hbox[2], st), min(Wo - 1, (hbox[3] + 1) // st) + 1):
            x0 = j * st - 1
            need = False
            for y in range(max(y0, hbox[0]), min(y0 + 2, hbox[1]) + 1):
                for x in range(max(x0, hbox[2]), min(x0 + 2, hbox[3]) + 1):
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
                                cm[n, k + q] = hbg[y, x, q]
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
def _shortcut_add_relu(h, hmask, hbox, hbg, wst, bs, st, o, omask, obox, opre):
    """o <- relu(o + ws h[::st, ::st] + bs) in place (``wst`` [Co,Ci]; unmarked pixels of ``h`` are the empty
    patch's ``hbg``, of ``o`` its pre-activation map ``opre``); ``omask`` and ``obox`` grow by the shortcut's
    marked pixels; the pixels marked by neither equal the empty patch's block output and are not written."""
    Ho, Wo, co = o.shape
    ci = h.shape[2]
    i_lo, i_hi, j_lo, j_hi = Ho, -1, Wo, -1
    if hbox[1] >= hbox[0]:
        i_lo, i_hi = (hbox[0] + st - 1) // st, hbox[1] // st
        j_lo, j_hi = (hbox[2] + st - 1) // st, hbox[3] // st
    if obox[1] >= obox[0]:
        i_lo, i_hi = min(i_lo, obox[0]), max(i_hi, obox[1])
        j_lo, j_hi = min(j_lo, obox[2]), max(j_hi, obox[3])
    for i in range(i_lo, min(i_hi, Ho - 1) + 1):
        for j in range(j_lo, min(j_hi, Wo - 1) + 1):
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
                        s += hbg[i * st, j * st, q] * wst[c, q]
                v = (o[i, j, c] if om else opre[i, j, c]) + s
                o[i, j, c] = v if v > 0.0 else 0.0
            if not om:
                omask[i, j] = 1
                _grow(obox, i, j)


@njit(cache=True, nogil=True)
def forward_kernel(patches, stem_w, stem_b,
                   w1a, b1a, w2a, b2a, wsa, bsa, sa,
                   w1b, b1b, w2b, b2b, wsb, bsb, sb,
                   w1c, b1c, w2c, b2c, wsc, bsc, sc,
                   head_w, head_b,
                   h0, m0, g0, a1, am1, ag1, h1, m1, p1, g1, a2, am2, ag2, h2, m2, p2, g2,
                   a3, am3, ag3, h3, m3, p3, g3, head_bg,
                   boxes, cols, res, pix, out):
    """(logit, a, b) of each patch ``patches`` float32[B,128,128] into ``out`` float64[B,3]; the other arrays
    are the folded weights, preallocated maps with their masks, the empty patch's maps (``g*``; ``p*`` a
    block's output before the shortcut and ReLU; ``head_bg`` [C] the sum over pixels of ``g3``) and scratch,
    with one bounding box per map in ``boxes`` int64[7, 4] (:class:`ArrayVerifierNet` owns them)."""
    H3, W3, C3 = h3.shape
    x0, x1, x2, x3, x4, x5, x6 = boxes[0], boxes[1], boxes[2], boxes[3], boxes[4], boxes[5], boxes[6]
    for n in range(patches.shape[0]):
        _stem(patches[n], stem_w, stem_b, h0, m0, x0)
        _conv3x3(h0, m0, x0, g0, w1a, b1a, sa, True, a1, am1, x1, cols, res, pix)
        _conv3x3(a1, am1, x1, ag1, w2a, b2a, 1, False, h1, m1, x2, cols, res, pix)
        _shortcut_add_relu(h0, m0, x0, g0, wsa, bsa, sa, h1, m1, x2, p1)
        _conv3x3(h1, m1, x2, g1, w1b, b1b, sb, True, a2, am2, x3, cols, res, pix)
        _conv3x3(a2, am2, x3, ag2, w2b, b2b, 1, False, h2, m2, x4, cols, res, pix)
        _shortcut_add_relu(h1, m1, x2, g1, wsb, bsb, sb, h2, m2, x4, p2)
        _conv3x3(h2, m2, x4, g2, w1c, b1c, sc, True, a3, am3, x5, cols, res, pix)
        _conv3x3(a3, am3, x5, ag3, w2c, b2c, 1, False, h3, m3, x6, cols, res, pix)
        _shortcut_add_relu(h2, m2, x4, g2, wsc, bsc, sc, h3, m3, x6, p3)
        for r in range(head_w.shape[0]):
            s = np.float64(head_b[r])
            for k in range(C3):
                m = np.float64(head_bg[k])
                for i in range(x6[0], x6[1] + 1):
                    for j in range(x6[2], x6[3] + 1):
                        if m3[i, j] != 0:
                            m += np.float64(h3[i, j, k]) - np.float64(g3[i, j, k])
                s += np.float64(head_w[r, k]) * (m / (H3 * W3))
            out[n, r] = s


def _as_matrix(w: np.ndarray) -> np.ndarray:
    """[3,3,Ci,Co] -> [9*Ci, Co] (rows ky, kx, ci), the layout :func:`_conv3x3` multiplies by."""
    return np.ascontiguousarray(w.reshape(-1, w.shape[-1]))


class ArrayVerifierNet:
    """The verifier network from :class:`VerifierArrays`: ``__call__(patches float32[B,128,128]) -> float64[B,3]``
    (logit, a, b), one patch at a time in Numba (scratch maps and the empty patch's maps made once here)."""

    def __init__(self, arrays: VerifierArrays) -> None:
        self.arrays = arrays
        dense = dense_maps(arrays, np.zeros((1, PATCH, PATCH), np.float32))
        empty = [np.ascontiguousarray(m[0], np.float32) for m in dense]

        def zeros(g):
            return np.zeros_like(g), np.zeros(g.shape[:2], np.uint8)

        h0 = empty[0]
        maps = [*zeros(h0), h0]
        for a, pre, h in zip(empty[1::3], empty[2::3], empty[3::3]):
            maps += [*zeros(a), a, *zeros(h), pre, h]
        maps.append(dense[-1][0].sum(axis=(0, 1)))      # head_bg, float64
        self._maps = maps
        shapes = [g.shape for g in empty[1:]]
        n_out = max(s[0] * s[1] for s in shapes)
        k_max = 9 * max(max(blk.w1.shape[2], blk.w2.shape[2]) for blk in arrays.blocks)
        c_max = max(blk.b1.size for blk in arrays.blocks)
        boxes = np.zeros((7, 4), np.int64)
        boxes[:, 1] = boxes[:, 3] = PATCH     # the first reset clears every mask
        self._scratch = [boxes, np.zeros(n_out * k_max, np.float32),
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


class EnsembleNet:
    """The verifier's output from several networks: ``__call__(patches float32[B,128,128]) -> float64[B,3]``, the
    mean over the members of (logit, a, b) (one member: that network's output unchanged)."""

    def __init__(self, members: Sequence[VerifierArrays]) -> None:
        self.members = tuple(members)
        self.nets = [ArrayVerifierNet(a) for a in self.members]

    def __call__(self, patches: np.ndarray) -> np.ndarray:
        out = self.nets[0](patches)
        for net in self.nets[1:]:
            out += net(patches)
        if len(self.nets) > 1:
            out /= len(self.nets)
        return out


def _conv_dense(h: np.ndarray, w: np.ndarray, b: np.ndarray, st: int) -> np.ndarray:
    """Dense 3x3 convolution, pad 1, stride ``st``, float64: ``h`` [B,H,W,Ci], ``w`` [3,3,Ci,Co]."""
    bsz, hh, ww, ci = h.shape
    hp = np.zeros((bsz, hh + 2, ww + 2, ci))
    hp[:, 1:-1, 1:-1] = h
    ho = (hh - 1) // st + 1
    acc = np.zeros((bsz, ho, ho, w.shape[-1])) + b
    for ky in range(3):
        for kx in range(3):
            acc += hp[:, ky:ky + st * (ho - 1) + 1:st, kx:kx + st * (ho - 1) + 1:st] @ w[ky, kx]
    return acc


def dense_maps(arrays: VerifierArrays, patches: np.ndarray) -> list[np.ndarray]:
    """Every feature map of the network, dense and float64 (``[B,H,W,C]`` each): the stem's output, then per
    block the first convolution's output, the second's before the shortcut, and the block's output."""
    x = np.asarray(patches, np.float64)[..., None]                        # [B,128,128,1]
    h = np.maximum(_conv_dense(x, arrays.stem_w.astype(np.float64)[:, :, None, :], arrays.stem_b, 2), 0)
    maps = [h]
    for blk in arrays.blocks:
        a = np.maximum(_conv_dense(h, blk.w1.astype(np.float64), blk.b1, blk.stride), 0)
        pre = _conv_dense(a, blk.w2.astype(np.float64), blk.b2, 1)
        h = np.maximum(pre + h[:, ::blk.stride, ::blk.stride] @ blk.ws.astype(np.float64) + blk.bs, 0)
        maps += [a, pre, h]
    return maps


def forward_dense(arrays: VerifierArrays, patches: np.ndarray) -> np.ndarray:
    """The same function as :class:`ArrayVerifierNet`, dense and in plain NumPy (an independent reference for
    the tests): every pixel of every map computed, float64."""
    return dense_maps(arrays, patches)[-1].mean(axis=(1, 2)) @ arrays.head_w.T.astype(np.float64) + arrays.head_b
