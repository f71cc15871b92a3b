"""The multi-task verifier (MT): a compact residual CNN on a 128x128 decayed event patch (seed paper §Learning-Based
Verification and Dynamic Initialization).

Patch. Each blob keeps a ring of the last ``ring_len`` events it took (x, y px; t us; signed polarity s = +-1).
The patch is accumulated in the blob's local frame, centred on its current centre c at the render time t_now::

    I(u, v) = sum_j s_j exp(-(t_now - t_j) / tau)   over events j with round(x_j - c_x) + 64 = u, ... = v
    I <- I / max|I|                                  (so I lies in [-1, 1])

so the decayed trail behind a moving blob shows where it came from (the direction head learns from it).

Network ``f_phi`` (about 26 k parameters, ~15 MFLOPs per patch, see :func:`flops_per_patch`)::

    stem  conv3x3/2 (1->8) BN ReLU                   128 -> 64
    res   [conv3x3/2 BN ReLU conv3x3 BN] + conv1x1/2  8 -> 16, 64 -> 32
    res   16 -> 32, 32 -> 16
    res   32 -> 32, 16 -> 8
    global average pool, linear 32 -> 3: (logit, a, b);  y_hat = sigmoid(logit), phi_hat = atan2(b, a)

Loss (the paper's)::

    L = BCE(y_hat, y) + lambda_dir * y * (1 - cos(phi_hat - phi)),   cos(phi_hat - phi) = (a cos phi + b sin phi)/|(a,b)|

averaged over the batch; the direction term counts only for UAV samples (y = 1).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from numba import njit
from torch import nn
from torch.nn import functional as F

from dataset.atomic import atomic_path
from dataset.errors import EsuavError

PATCH = 128
DEFAULT_WEIGHTS = Path(__file__).with_name("weights") / "verifier.pt"


class _Res(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.short = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.b1(self.c1(x)))
        return F.relu(self.b2(self.c2(h)) + self.short(x))


class VerifierNet(nn.Module):
    """Compact residual CNN; ``forward(x: float[B,1,128,128]) -> float[B,3]`` = (logit, a, b)."""

    def __init__(self, width: int = 8) -> None:
        super().__init__()
        w = int(width)
        self.width = w
        self.stem = nn.Sequential(nn.Conv2d(1, w, 3, 2, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU())
        self.layers = nn.Sequential(_Res(w, 2 * w, 2), _Res(2 * w, 4 * w, 2), _Res(4 * w, 4 * w, 2))
        self.head = nn.Linear(4 * w, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.layers(self.stem(x))
        return self.head(h.mean(dim=(2, 3)))


def verifier_loss(out: torch.Tensor, y: torch.Tensor, phi: torch.Tensor, *, lambda_dir: float = 1.0,
                  eps: float = 1e-6) -> torch.Tensor:
    """The paper's loss: BCE + lambda_dir * y * (1 - cos(phi_hat - phi)), batch mean.

    Args:
        out: network output ``[B, 3]`` (logit, a, b).
        y: labels in {0, 1}, ``[B]``.
        phi: ground-truth motion direction, rad, ``[B]`` (ignored where y = 0).
    """
    y = y.to(out.dtype)
    bce = F.binary_cross_entropy_with_logits(out[:, 0], y)
    a, b = out[:, 1], out[:, 2]
    cos = (a * torch.cos(phi) + b * torch.sin(phi)) / torch.sqrt(a * a + b * b + eps)
    return bce + lambda_dir * (y * (1.0 - cos)).mean()


@njit(cache=True, nogil=True)
def render_patch(ring_x, ring_y, ring_t, ring_s, n, cx, cy, t_now, tau_us, out):
    """Accumulates ``n`` ring events into ``out`` (float32[128,128], zeroed here) around (cx, cy) px at ``t_now``
    us with decay time ``tau_us``; normalises by max|I|. Returns the number of events inside the patch."""
    size = out.shape[0]
    half = size // 2
    for r in range(size):
        for c in range(size):
            out[r, c] = 0.0
    inside = 0
    for j in range(n):
        dt = t_now - ring_t[j]
        if dt < 0:
            dt = 0
        u = int(np.floor(ring_x[j] - cx + 0.5)) + half
        v = int(np.floor(ring_y[j] - cy + 0.5)) + half
        if 0 <= u < size and 0 <= v < size:
            out[v, u] += ring_s[j] * np.exp(-dt / tau_us)
            inside += 1
    m = 0.0
    for r in range(size):
        for c in range(size):
            a = abs(out[r, c])
            if a > m:
                m = a
    if m > 0:
        for r in range(size):
            for c in range(size):
                out[r, c] /= m
    return inside


@njit(cache=True, nogil=True)
def render_slots(ring_x, ring_y, ring_t, ring_s, ring_n, slots, cx, cy, t_now, tau_us, out):
    """Renders the patches of blob ``slots`` (ring arrays ``[C, R]``, ring_n ``[C]``) into ``out[B,128,128]``.

    The ring is read in storage order; the patch is a sum so order does not matter."""
    for b in range(slots.shape[0]):
        k = slots[b]
        render_patch(ring_x[k], ring_y[k], ring_t[k], ring_s[k], ring_n[k], cx[b], cy[b], t_now, tau_us, out[b])


@njit(cache=True, nogil=True)
def stem_sparse(patches, w, b, relu_b_tiled, stamp, out):
    """The stem (3x3 stride-2 pad-1 convolution 1 -> C with folded batch norm, then ReLU) of ``patches``
    float32[B,128,128] into ``out`` float32[B,64,64,C] (channels last), by scattering each non-zero input pixel
    into the at most 2x2 outputs it reaches (an event patch has at most ``ring_len`` non-zero pixels, in few rows).

    ``w`` float32[3,3,C] (ky, kx, c); ``b`` float32[C]; ``relu_b_tiled`` float32[64*64*C], max(b, 0) repeated for
    every output pixel (the value of an output no input reaches); ``stamp`` int32[64*64] scratch."""
    nb, hin, win = patches.shape
    ho, wo, nc = out.shape[1], out.shape[2], out.shape[3]
    bits = patches.reshape(nb * hin * win).view(np.uint32)
    wflat = w.reshape(9 * nc)
    for n in range(nb):
        o = out[n]
        flat = o.reshape(ho * wo * nc)
        for k in range(flat.shape[0]):     # (explicit loops: faster than slice assignment in Numba)
            flat[k] = relu_b_tiled[k]
        for k in range(stamp.shape[0]):
            stamp[k] = 0
        img = patches[n]
        for y in range(hin):
            base = (n * hin + y) * win
            anyv = np.uint32(0)
            for x in range(win):
                anyv |= bits[base + x] & np.uint32(0x7FFFFFFF)   # +-0 are zero
            if anyv == 0:
                continue
            row = img[y]
            for x in range(win):
                v = row[x]
                if v == 0.0:
                    continue
                # output i reads input rows 2i - 1 .. 2i + 1, so ky = y + 1 - 2i (the same for x)
                i_lo = y >> 1                  # the outputs reached: i in {y // 2, (y + 1) // 2}
                i_hi = (y + 1) >> 1
                j_lo = x >> 1
                j_hi = (x + 1) >> 1
                for i in range(i_lo, min(i_hi, ho - 1) + 1):
                    ky = y + 1 - 2 * i
                    for j in range(j_lo, min(j_hi, wo - 1) + 1):
                        kx = x + 1 - 2 * j
                        q = i * wo + j
                        if stamp[q] == 0:
                            stamp[q] = 1
                            for c in range(nc):
                                flat[q * nc + c] = b[c]
                        wq = (ky * 3 + kx) * nc
                        for c in range(nc):
                            flat[q * nc + c] += v * wflat[wq + c]
        for q in range(ho * wo):
            if stamp[q] != 0:
                for c in range(nc):
                    if flat[q * nc + c] < 0.0:
                        flat[q * nc + c] = 0.0


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight, bias) of ``bn(conv(x))`` as one convolution (eval-mode batch norm folded into the weights)."""
    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    w = (conv.weight * s[:, None, None, None]).detach()
    b = (bn.bias - bn.running_mean * s).detach()
    return w.contiguous(memory_format=torch.channels_last), b.contiguous()


class FoldedVerifierNet:
    """Inference-only copy of an eval-mode :class:`VerifierNet` (the same function, up to float rounding).

    Speed on one CPU thread (about 2x the eager module at 1-16 patches): batch norm folded into the convolution
    weights; the stem as a sparse scatter (:func:`stem_sparse`, event patches are mostly zero); activations in
    channels-last layout (oneDNN's faster kernels for these few channels); in-place ReLU and residual add; each
    strided 1x1 shortcut as a subsampled matrix product (oneDNN's strided 1x1 kernel is slow here).
    ``forward_numpy(patches float32[B,128,128]) -> float[B,3]`` = (logit, a, b); ``__call__`` takes
    ``VerifierNet``'s input ``[B,1,128,128]``.
    """

    def __init__(self, net: VerifierNet) -> None:
        if net.training:
            raise ValueError("FoldedVerifierNet needs an eval-mode network (batch norm running statistics)")
        with torch.no_grad():
            w, b = _fold(net.stem[0], net.stem[1])
            self.stem_w = np.ascontiguousarray(w[:, 0].permute(1, 2, 0).numpy(), np.float32)  # [3, 3, C]
            self.stem_b = np.ascontiguousarray(b.numpy(), np.float32)
            self.blocks = []
            for r in net.layers:
                ws, bs = _fold(r.short[0], r.short[1])
                self.blocks.append((_fold(r.c1, r.b1), _fold(r.c2, r.b2), ws[:, :, 0, 0].t().contiguous(), bs,
                                    int(r.c1.stride[0])))
            self.head_w = net.head.weight.detach().clone()
            self.head_b = net.head.bias.detach().clone()
        self._stem_out = np.zeros((0, PATCH // 2, PATCH // 2, self.stem_b.size), np.float32)
        self._stem_relu_b = np.tile(np.maximum(self.stem_b, 0), (PATCH // 2) ** 2)
        self._stamp = np.zeros((PATCH // 2) ** 2, np.int32)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_numpy(np.ascontiguousarray(x.detach().numpy()[:, 0], np.float32))

    def forward_numpy(self, patches: np.ndarray) -> torch.Tensor:
        n = patches.shape[0]
        if self._stem_out.shape[0] < n:
            self._stem_out = np.zeros((n,) + self._stem_out.shape[1:], np.float32)
        out = self._stem_out[:n]
        stem_sparse(patches, self.stem_w, self.stem_b, self._stem_relu_b, self._stamp, out)
        h = torch.from_numpy(out).permute(0, 3, 1, 2)    # [B, C, 64, 64], channels-last strides
        for (w1, b1), (w2, b2), ws, bs, st in self.blocks:
            a = F.relu_(F.conv2d(h, w1, b1, st, 1))
            o = F.conv2d(a, w2, b2, 1, 1)
            xs = h[:, :, ::st, ::st]                     # the 1x1 stride-st shortcut: subsample, then a matmul
            nn_, c, hh, ww = xs.shape
            r = torch.addmm(bs, xs.permute(0, 2, 3, 1).reshape(-1, c), ws).view(nn_, hh, ww, -1).permute(0, 3, 1, 2)
            h = F.relu_(o.add_(r))
        return F.linear(h.mean(dim=(2, 3)), self.head_w, self.head_b)


class Verifier:
    """Inference wrapper: loads weights, scores patches in batches on the CPU (with :class:`FoldedVerifierNet`).

    Args:
        weights: path of a ``.pt`` written by :func:`save_weights`; ``None`` = the packaged default.
    """

    def __init__(self, weights: str | os.PathLike | None = None) -> None:
        path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        self.net, self.meta = load_weights(path)
        self.net.eval()
        self.fast = FoldedVerifierNet(self.net)
        self.n_patches = 0

    @torch.inference_mode()
    def __call__(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y_hat float[B] in [0,1], phi_hat float[B] rad) of ``patches`` float32[B,128,128]."""
        if patches.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        out = self.fast.forward_numpy(np.ascontiguousarray(patches, np.float32))
        self.n_patches += patches.shape[0]
        y = torch.sigmoid(out[:, 0]).numpy().astype(np.float64)
        phi = torch.atan2(out[:, 2], out[:, 1]).numpy().astype(np.float64)
        return y, phi


def save_weights(net: VerifierNet, path: str | os.PathLike, **meta) -> None:
    """Writes ``{"state_dict", "width", "meta"}`` atomically (:func:`dataset.atomic.atomic_path`: a temporary
    beside ``path``, renamed when complete; nothing is left behind on failure)."""
    with atomic_path(path) as tmp:
        torch.save({"state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
                    "width": net.width, "meta": dict(meta)}, tmp)


def load_weights(path: str | os.PathLike) -> tuple[VerifierNet, dict]:
    """Reads weights written by :func:`save_weights` (``weights_only`` loading: no code runs)."""
    path = Path(path)
    if not path.exists():
        raise EsuavError("no such verifier weights file", path=path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        net = VerifierNet(width=int(blob.get("width", 8)))
        net.load_state_dict(blob["state_dict"])
    except Exception as e:  # noqa: BLE001 - any failure is a bad file for the user
        raise EsuavError(f"not a verifier weights file ({e.__class__.__name__})", path=path) from None
    return net, dict(blob.get("meta", {}))


def flops_per_patch(net: VerifierNet | None = None) -> int:
    """FLOPs of one forward pass on one 128x128 patch (torch.utils.flop_counter; a multiply-add = 2 FLOPs)."""
    from torch.utils.flop_counter import FlopCounterMode

    net = net or VerifierNet()
    net.eval()
    with FlopCounterMode(display=False) as fc, torch.inference_mode():
        net(torch.zeros(1, 1, PATCH, PATCH))
    return int(fc.get_total_flops())

