"""Synthetic Gaussian-blob event streams with ground truth, for tests and benchmarks of the tracker.

Each blob emits events at ``rate`` ev/s whose positions follow the AEB likelihood: ON events around
``c(t) + delta``, OFF events around ``c(t) - delta``, spread ``Sigma = R(theta) diag(s1^2, s2^2) R(theta)^T``,
rounded to pixels; the centre moves as ``c(t) = c0 + v (t - t0)`` while ``t0 <= t < t1``. Background events are
uniform over the sensor. This is not the drone-scene simulator (``dataset.synth``): it exists so the tracker can
be checked against exactly known blob parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dataset.events import Events


@dataclass(frozen=True, kw_only=True)
class GaussBlob:
    """A moving Gaussian blob: centre px at ``t0_us``, velocity px/s, scales px, angle rad, rate ev/s,
    polarity offset px, life ``[t0_us, t1_us)``, and the target it belongs to (0 = none)."""

    x0: float
    y0: float
    vx: float = 0.0
    vy: float = 0.0
    s1: float = 3.0
    s2: float = 3.0
    theta: float = 0.0
    rate: float = 5000.0
    dx: float = 0.0
    dy: float = 0.0
    t0_us: int = 0
    t1_us: int | None = None
    target: int = 1

    def centre(self, t_us) -> tuple[np.ndarray, np.ndarray]:
        dt = (np.asarray(t_us, np.float64) - self.t0_us) * 1e-6
        return self.x0 + self.vx * dt, self.y0 + self.vy * dt


def blob_scene(blobs: list[GaussBlob], *, width: int = 1280, height: int = 720, duration_us: int = 1_000_000,
               noise_rate: float = 0.0, seed: int = 0) -> tuple[Events, np.ndarray]:
    """Events of the blobs plus uniform noise (``noise_rate`` ev/s over the sensor), sorted by time.

    Returns:
        ``(events, source)``: ``source[k]`` is the index of the blob that emitted event k, -1 for noise.
    """
    rng = np.random.default_rng(seed)
    xs, ys, ts, ps, src = [], [], [], [], []
    for b_i, b in enumerate(blobs):
        t1 = duration_us if b.t1_us is None else min(b.t1_us, duration_us)
        span = max(0, t1 - b.t0_us)
        n = rng.poisson(b.rate * span * 1e-6)
        t = np.sort(rng.integers(b.t0_us, b.t0_us + max(span, 1), n))
        cx, cy = b.centre(t)
        pol = rng.integers(0, 2, n)
        sg = np.where(pol > 0, 1.0, -1.0)
        g = rng.standard_normal((2, n))
        c, s = np.cos(b.theta), np.sin(b.theta)
        ox = c * b.s1 * g[0] - s * b.s2 * g[1]
        oy = s * b.s1 * g[0] + c * b.s2 * g[1]
        x = np.round(cx + sg * b.dx + ox)
        y = np.round(cy + sg * b.dy + oy)
        keep = (x >= 0) & (x <= width - 1) & (y >= 0) & (y <= height - 1)
        xs.append(x[keep]); ys.append(y[keep]); ts.append(t[keep]); ps.append(pol[keep])
        src.append(np.full(int(keep.sum()), b_i, np.int32))
    if noise_rate > 0:
        n = rng.poisson(noise_rate * duration_us * 1e-6)
        xs.append(rng.integers(0, width, n)); ys.append(rng.integers(0, height, n))
        ts.append(rng.integers(0, duration_us, n)); ps.append(rng.integers(0, 2, n))
        src.append(np.full(n, -1, np.int32))
    t = np.concatenate(ts) if ts else np.empty(0, np.int64)
    order = np.argsort(t, kind="stable")
    cat = lambda parts: np.concatenate(parts)[order]  # noqa: E731
    ev = Events.from_arrays(cat(xs), cat(ys), t[order], cat(ps))
    return ev, cat(src)


def drone_blobs(*, x0: float, y0: float, vx: float, vy: float, target: int, span_px: float = 12.0,
                s: float = 2.5, rate: float = 4000.0, t0_us: int = 0, t1_us: int | None = None) -> list[GaussBlob]:
    """Four rotor blobs on a square of side ``span_px`` moving together: a drone that breaks into blobs."""
    h = span_px / 2
    return [GaussBlob(x0=x0 + ox, y0=y0 + oy, vx=vx, vy=vy, s1=s, s2=s, rate=rate, target=target,
                      t0_us=t0_us, t1_us=t1_us) for ox, oy in ((-h, -h), (h, -h), (-h, h), (h, h))]


def event_iou(pred: np.ndarray, gt: np.ndarray) -> tuple[float, float]:
    """Per-event ``(IoU, Pd)`` of binary labels: |P & G| / |P | G| and |P & G| / |G|."""
    pred = np.asarray(pred).astype(bool)
    gt = np.asarray(gt).astype(bool)
    inter = int(np.count_nonzero(pred & gt))
    union = int(np.count_nonzero(pred | gt))
    n_gt = int(np.count_nonzero(gt))
    return (inter / union if union else 1.0), (inter / n_gt if n_gt else 1.0)


def seeds_from_parts(gt_parts: dict, *, width: int, height: int, min_events: int = 2, margin: float = 3.0,
                     parts: tuple[int, ...] = (0, 1, 2, 3, 4)) -> list[dict]:
    """One seed per visible blob of each drone at its first appearance, from a synthetic scene's ``gt_parts``
    table (columns ``t_us, target, part, cx, cy, radius_px, n_events``).

    The first millisecond at which a drone has a part of ``parts`` (body and rotors by default; arms overlap
    them) with ``>= min_events`` events inside the sensor (``margin`` px) gives one tracker per such part, seeded at
    its centre with scales ``radius_px / 2``. Returns project tracker dicts (the schema of :mod:`tracker.project`).
    """
    t = np.asarray(gt_parts["t_us"]); tg = np.asarray(gt_parts["target"]); pt = np.asarray(gt_parts["part"])
    cx = np.asarray(gt_parts["cx"], np.float64); cy = np.asarray(gt_parts["cy"], np.float64)
    rad = np.asarray(gt_parts["radius_px"], np.float64); ne = np.asarray(gt_parts["n_events"])
    ok = (np.isin(pt, parts) & (ne >= min_events) & (cx >= margin) & (cx <= width - 1 - margin)
          & (cy >= margin) & (cy <= height - 1 - margin))
    out = []
    for target in np.unique(tg[ok]):
        m = ok & (tg == target)
        t0 = t[m].min()
        for k in np.flatnonzero(m & (t == t0)):
            out.append({"id": len(out) + 1, "target": int(target),
                        "seed": {"t_us": int(t0) + 500, "x": float(cx[k]), "y": float(cy[k])}, "end_us": None,
                        "l1": max(1.0, float(rad[k]) / 2), "l2": max(1.0, float(rad[k]) / 2)})
    return out
