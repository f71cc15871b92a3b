"""The multi-task verifier (MT): a compact residual CNN on a 128x128 decayed event patch (seed paper §Learning-Based
Verification and Dynamic Initialization).

Patch. Each blob keeps a ring of the last ``ring_len`` events it took (x, y px; t us; signed polarity s = +-1).
The patch is accumulated in the blob's local frame, centred on its current centre c at the render time t_now::

    I(u, v) = sum_j s_j exp(-(t_now - t_j) / tau)   over events j with round(x_j - c_x) + 64 = u, ... = v
    I <- I / max|I|                                  (so I lies in [-1, 1])

so the decayed trail behind a moving blob shows where it came from (the direction head learns from it).

Network ``f_phi`` of width w (the stem's channels; the packaged weights have w = 4: 9.7 k parameters, 4.6 MFLOPs
per patch, see :func:`tracker.detector.verifier_net.flops_per_patch`; ``esuav train-verifier --width``)::

    stem  conv3x3/2 (1->w) BN ReLU                   128 -> 64
    res   [conv3x3/2 BN ReLU conv3x3 BN] + conv1x1/2  w -> 2w, 64 -> 32
    res   2w -> 4w, 32 -> 16
    res   4w -> 4w, 16 -> 8
    global average pool, linear 4w -> 3: (logit, a, b);  y_hat = sigmoid(logit), phi_hat = atan2(b, a)

Loss (the paper's)::

    L = BCE(y_hat, y) + lambda_dir * y * (1 - cos(phi_hat - phi)),   cos(phi_hat - phi) = (a cos phi + b sin phi)/|(a,b)|

averaged over the batch; the direction term counts only for UAV samples (y = 1).

Training and the network in PyTorch: :mod:`tracker.detector.verifier_net`. Inference here loads the folded
weights (``.npz``) and runs the Numba forward pass of :mod:`tracker.detector.verifier_forward`, so the
detector never imports torch.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numba import njit

from dataset.errors import EsuavError

PATCH = 128
DEFAULT_WEIGHTS = Path(__file__).with_name("weights") / "verifier.npz"


@njit(cache=True, nogil=True)
def render_patch(ring_x, ring_y, ring_t, ring_s, n, cx, cy, t_now, tau_us, out):
    """Accumulates ``n`` ring events into ``out`` (float32[128,128], zeroed here) around (cx, cy) px at ``t_now``
    us with decay time ``tau_us``; normalises by max|I|. Returns the number of events inside the patch.

    The maximum and the division run over the bounding box of the pixels written (every other pixel is 0, which
    neither raises the maximum nor changes under the division)."""
    size = out.shape[0]
    half = size // 2
    out[:, :] = 0.0
    inside = 0
    r0 = size
    r1 = -1
    c0 = size
    c1 = -1
    for j in range(n):
        dt = t_now - ring_t[j]
        if dt < 0:
            dt = 0
        u = int(np.floor(ring_x[j] - cx + 0.5)) + half
        v = int(np.floor(ring_y[j] - cy + 0.5)) + half
        if 0 <= u < size and 0 <= v < size:
            out[v, u] += ring_s[j] * np.exp(-dt / tau_us)
            inside += 1
            r0 = min(r0, v)
            r1 = max(r1, v)
            c0 = min(c0, u)
            c1 = max(c1, u)
    m = 0.0
    for r in range(r0, r1 + 1):
        row = out[r]
        for c in range(c0, c1 + 1):
            a = abs(row[c])
            if a > m:
                m = a
    if m > 0:
        for r in range(r0, r1 + 1):
            row = out[r]
            for c in range(c0, c1 + 1):
                row[c] /= m
    return inside


@njit(cache=True, nogil=True)
def render_slots(ring_x, ring_y, ring_t, ring_s, ring_n, slots, cx, cy, t_now, tau_us, out):
    """Renders the patches of blob ``slots`` (ring arrays ``[C, R]``, ring_n ``[C]``) into ``out[B,128,128]``.

    The ring is read in storage order; the patch is a sum so order does not matter."""
    for b in range(slots.shape[0]):
        k = slots[b]
        render_patch(ring_x[k], ring_y[k], ring_t[k], ring_s[k], ring_n[k], cx[b], cy[b], t_now, tau_us, out[b])


class Verifier:
    """Inference wrapper: loads the folded weights and scores patches with the Numba forward pass
    (:class:`tracker.detector.verifier_forward.EnsembleNet`: the mean logits of the file's networks, one or
    several; PyTorch is not imported).

    Args:
        weights: an ``.npz`` written by ``esuav train-verifier`` (or :func:`verifier_forward.save_arrays`), or a
            ``.pt`` from :func:`verifier_net.save_weights` (converted on load, which imports torch); ``None`` =
            the packaged default.
        threads: BLAS threads while scoring (the convolutions are matrix products; 1 = one core, the
            detector's real-time budget; the limit holds only inside each call).

    Attributes:
        members: the folded arrays of each network (:class:`tracker.detector.verifier_forward.VerifierArrays`).
    """

    def __init__(self, weights: str | os.PathLike | None = None, *, threads: int = 1) -> None:
        from scipy.linalg import cython_blas  # noqa: F401  (the BLAS that Numba's np.dot calls, loaded first)
        from threadpoolctl import ThreadpoolController

        from tracker.detector.verifier_forward import EnsembleNet, load_members

        if int(threads) < 1:
            raise EsuavError("verifier threads must be at least 1")
        self.threads = int(threads)
        self._pool = ThreadpoolController()

        path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
        if path.suffix == ".pt":
            from tracker.detector.verifier_net import export_arrays, load_weight_members

            nets, self.meta = load_weight_members(path)
            self.members = tuple(export_arrays(n) for n in nets)
        else:
            self.members, self.meta = load_members(path)
        self.net = EnsembleNet(self.members)
        self.n_patches = 0

    def __call__(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y_hat float[B] in [0,1], phi_hat float[B] rad) of ``patches`` float32[B,128,128]."""
        if patches.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        with self._pool.limit(limits=self.threads, user_api="blas"):
            out = self.net(patches)
        self.n_patches += patches.shape[0]
        return 1.0 / (1.0 + np.exp(-out[:, 0])), np.arctan2(out[:, 2], out[:, 1])

