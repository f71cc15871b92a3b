"""The verifier network in PyTorch, for training, the FLOP count and weight conversion.

The architecture and the loss are described in :mod:`tracker.detector.verifier`. Inference in the detector
does not use this module: :func:`export_arrays` folds an eval-mode network into plain arrays
(:mod:`tracker.detector.verifier_forward`), which ``esuav train-verifier`` stores as ``.npz`` beside the ``.pt``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from dataset.atomic import atomic_path
from dataset.errors import EsuavError
from tracker.detector.verifier import PATCH
from tracker.detector.verifier_forward import MAX_MEMBERS, ResBlockArrays, VerifierArrays

DEFAULT_TORCH_WEIGHTS = Path(__file__).with_name("weights") / "verifier.pt"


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
                  eps: float = 1e-6, soft: torch.Tensor | None = None) -> torch.Tensor:
    """The paper's loss: BCE + lambda_dir * y * (1 - cos(phi_hat - phi)), batch mean.

    Args:
        out: network output ``[B, 3]`` (logit, a, b).
        y: labels in {0, 1}, ``[B]``.
        phi: ground-truth motion direction, rad, ``[B]`` (ignored where y = 0).
        soft: the BCE's targets in [0, 1] instead of ``y`` (distillation: a teacher's probabilities); the
            direction term keeps ``y``.
    """
    y = y.to(out.dtype)
    bce = F.binary_cross_entropy_with_logits(out[:, 0], y if soft is None else soft.to(out.dtype))
    a, b = out[:, 1], out[:, 2]
    cos = (a * torch.cos(phi) + b * torch.sin(phi)) / torch.sqrt(a * a + b * b + eps)
    return bce + lambda_dir * (y * (1.0 - cos)).mean()


def _fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight, bias) of ``bn(conv(x))`` as one convolution (eval-mode batch norm folded into the weights)."""
    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    w = (conv.weight * s[:, None, None, None]).detach()
    b = (bn.bias - bn.running_mean * s).detach()
    return w.contiguous(memory_format=torch.channels_last), b.contiguous()


def save_weights(net: VerifierNet | Sequence[VerifierNet], path: str | os.PathLike, **meta) -> None:
    """Writes ``{"state_dict", "width", "meta"}`` for one network, ``{"members": [{"state_dict", "width"}, ...],
    "meta"}`` for the members of an ensemble (a sequence of two or more), atomically (:func:`dataset.atomic.atomic_path`: a
    temporary beside ``path``, renamed when complete; nothing is left behind on failure)."""
    def entry(n: VerifierNet) -> dict:
        return {"state_dict": {k: v.detach().cpu() for k, v in n.state_dict().items()}, "width": n.width}

    nets = [net] if isinstance(net, VerifierNet) else list(net)
    blob = ({**entry(nets[0]), "meta": dict(meta)} if len(nets) == 1
            else {"members": [entry(n) for n in nets], "meta": dict(meta)})
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)


def load_weight_members(path: str | os.PathLike) -> tuple[list[VerifierNet], dict]:
    """Reads weights written by :func:`save_weights` (``weights_only`` loading: no code runs): the members'
    networks (one for a single network, in eval mode) and the metadata."""
    path = Path(path)
    if not path.exists():
        raise EsuavError("no such verifier weights file", path=path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        entries = blob["members"] if "members" in blob else [blob]
        if not 1 <= len(entries) <= MAX_MEMBERS:
            raise ValueError("members")
        nets = []
        for e in entries:
            net = VerifierNet(width=int(e.get("width", 8)))
            net.load_state_dict(e["state_dict"])
            nets.append(net.eval())
    except Exception as e:  # noqa: BLE001 - any failure is a bad file for the user
        raise EsuavError(f"not a verifier weights file ({e.__class__.__name__})", path=path) from None
    return nets, dict(blob.get("meta", {}))


def load_weights(path: str | os.PathLike) -> tuple[VerifierNet, dict]:
    """The network of a file that holds one (:func:`load_weight_members` for an ensemble)."""
    nets, meta = load_weight_members(path)
    if len(nets) != 1:
        raise EsuavError(f"verifier weights file holds an ensemble of {len(nets)} networks", path=path)
    return nets[0], meta


def flops_per_patch(net: VerifierNet | None = None) -> int:
    """FLOPs of one forward pass on one 128x128 patch (torch.utils.flop_counter; a multiply-add = 2 FLOPs) of
    ``net``, by default of the packaged verifier (:data:`DEFAULT_TORCH_WEIGHTS`: the sum over its members)."""
    from torch.utils.flop_counter import FlopCounterMode

    nets = [net] if net is not None else load_weight_members(DEFAULT_TORCH_WEIGHTS)[0]
    total = 0
    for n in nets:
        n.eval()
        with FlopCounterMode(display=False) as fc, torch.inference_mode():
            n(torch.zeros(1, 1, PATCH, PATCH))
        total += int(fc.get_total_flops())
    return total


def export_arrays(net: VerifierNet) -> VerifierArrays:
    """The eval-mode ``net`` with batch norm folded into its convolutions, as channels-last float32 arrays."""
    if net.training:
        raise ValueError("export_arrays needs an eval-mode network (batch norm running statistics)")
    f32 = lambda t: np.ascontiguousarray(t.detach().cpu().numpy(), np.float32)  # noqa: E731
    with torch.no_grad():
        w, b = _fold(net.stem[0], net.stem[1])
        stem_w = f32(w.contiguous()[:, 0].permute(1, 2, 0))                    # [3, 3, C]
        blocks = []
        for r in net.layers:
            w1, b1 = _fold(r.c1, r.b1)
            w2, b2 = _fold(r.c2, r.b2)
            ws, bs = _fold(r.short[0], r.short[1])
            blocks.append(ResBlockArrays(f32(w1.contiguous().permute(2, 3, 1, 0)), f32(b1),
                                         f32(w2.contiguous().permute(2, 3, 1, 0)), f32(b2),
                                         f32(ws.contiguous()[:, :, 0, 0].t()), f32(bs), int(r.c1.stride[0])))
        return VerifierArrays(stem_w, f32(b), tuple(blocks), f32(net.head.weight), f32(net.head.bias))
