"""Hand-made event inputs of the SAE / MCE tests, on a 256 x 256 px sensor: a straight moving edge, uniform noise,
and the SAE (with its throttling grid of 32 px cells) that a set of unassociated events leaves."""

from __future__ import annotations

import numpy as np

from tracker.detector.sae import new_sae, sae_add

W = H = 256


def edge_events(seed, *, length=48, speed=600.0, angle=0.4, n=6000, dur=30_000):
    """(x, y, t) of a straight edge of ``length`` px sweeping at ``speed`` px/s along ``angle`` rad for ``dur`` us,
    ending at (128, 128) px, with 0.7 px of position noise."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, dur, n))
    d = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    s = rng.uniform(-length / 2, length / 2, n)
    pos = (128.0 + (speed * (t - dur) * 1e-6)[:, None] * d[None] + s[:, None] * nrm[None]
           + rng.normal(0, 0.7, (n, 2)))
    return np.clip(pos[:, 0], 0, W - 1).astype(np.uint16), np.clip(pos[:, 1], 0, H - 1).astype(np.uint16), \
        t.astype(np.int64)


def noise_events(seed, n=4000, dur=30_000):
    """(x, y, t) of ``n`` events uniform over the sensor and over ``dur`` us."""
    rng = np.random.default_rng(seed)
    return (rng.integers(0, W, n).astype(np.uint16), rng.integers(0, H, n).astype(np.uint16),
            np.sort(rng.integers(0, dur, n)).astype(np.int64))


def sae_of(x, y, t, take=None):
    """The :class:`tracker.detector.sae.Sae` after events (x, y, t) (those with ``take`` 1; default all)."""
    s = new_sae(W, H, cell=32)
    sae_add(*s, 32, x, y, t, np.ones(t.size, np.uint8) if take is None else take)
    return s
