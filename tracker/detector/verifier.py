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


class Verifier:
    """Inference wrapper: loads weights, scores patches in batches on the CPU.

    Args:
        weights: path of a ``.pt`` written by :func:`save_weights`; ``None`` = the packaged default.
    """

    def __init__(self, weights: str | os.PathLike | None = None) -> None:
        path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        self.net, self.meta = load_weights(path)
        self.net.eval()
        self.n_patches = 0

    @torch.inference_mode()
    def __call__(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y_hat float[B] in [0,1], phi_hat float[B] rad) of ``patches`` float32[B,128,128]."""
        if patches.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        out = self.net(torch.from_numpy(np.ascontiguousarray(patches, np.float32))[:, None])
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
