"""A small, fast, hand-made event scene for the detector's tests (independent of ``dataset.synth``).

Each drone is a few Gaussian event fragments (body and rotors, sigma 1-2.5 px, spread over ``size`` px) whose
common centre moves with a constant velocity plus a slow sinusoidal wobble; the background is uniform noise,
and "clutter" objects are long edges that oscillate in place (branches, wires: structured but not UAVs).
Labels: ``label = 1`` and ``target = k`` (k >= 1) for the events of drone k; a ``gt`` table has one row per
drone per millisecond (t_us, target, cx, cy, x0, y0, x1, y1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dataset.events import Events


class ToyScene(NamedTuple):
    events: Events
    label: np.ndarray
    target: np.ndarray
    gt: dict
    width: int
    height: int


def toy_scene(*, seed: int = 0, duration_s: float = 1.0, drones: int = 2, width: int = 640, height: int = 360,
              drone_rate: float = 40_000.0, noise_rate: float = 100_000.0, clutter: int = 2,
              clutter_rate: float = 30_000.0, size: float = 14.0, spread: bool = False,
              paths: tuple | None = None) -> ToyScene:
    """Generates the scene. Rates are events/s; ``size`` px is the drone's extent; ``spread=True`` puts 3
    fragments evenly on a circle of diameter ``size`` (well separated blobs of one drone); ``paths``
    ``((x0, y0, vx, vy), ...)`` (px at t = 0, px/s) sets the drones' straight lines (one per drone, ``drones``
    ignored) instead of random ones (the other draws are unchanged)."""
    rng = np.random.default_rng(seed)
    dur = int(duration_s * 1e6)
    xs, ys, ts, ps, tg = [], [], [], [], []
    gt = {k: [] for k in ("t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1")}
    ms = np.arange(0, dur, 1000)
    for k in range(1, (drones if paths is None else len(paths)) + 1):
        speed = rng.uniform(120, 450)
        ang = rng.uniform(0, 2 * np.pi)
        v = speed * np.array([np.cos(ang), np.sin(ang)])
        margin = 40
        # start so that the drone stays inside for most of the run
        end_guess = np.array([width / 2, height / 2]) + rng.uniform(-0.25, 0.25, 2) * [width, height]
        p0 = end_guess - v * duration_s / 2
        if paths is not None:
            p0, v = np.asarray(paths[k - 1][:2], np.float64), np.asarray(paths[k - 1][2:], np.float64)
        wob_a, wob_f = rng.uniform(2, 8), rng.uniform(0.5, 2.0)
        nfrag = 3 if spread else int(rng.integers(2, 5))
        off = rng.uniform(-size / 2, size / 2, (nfrag, 2))
        sig = rng.uniform(1.0, 2.5, nfrag)
        if spread:
            a0 = rng.uniform(0, 2 * np.pi)
            a = a0 + 2 * np.pi * np.arange(3) / 3
            off = size / 2 * np.stack([np.cos(a), np.sin(a)], 1)
            sig = rng.uniform(1.0, 1.6, nfrag)
        n = rng.poisson(drone_rate * duration_s)
        t = np.sort(rng.integers(0, dur, n))
        f = rng.integers(0, nfrag, n)

        def centre(tt):
            s = tt * 1e-6
            c = p0[None] + s[:, None] * v[None]
            c[:, 1] += wob_a * np.sin(2 * np.pi * wob_f * s)
            return c

        c = centre(t)
        pos = c + off[f] + rng.normal(0, 1, (n, 2)) * sig[f, None]
        inside = (pos[:, 0] >= 0) & (pos[:, 0] < width) & (pos[:, 1] >= 0) & (pos[:, 1] < height)
        xs.append(pos[inside, 0]); ys.append(pos[inside, 1]); ts.append(t[inside])
        ps.append(rng.integers(0, 2, inside.sum())); tg.append(np.full(inside.sum(), k))
        cm = centre(ms)
        lo = cm + off.min(0) - 2 * sig.max()
        hi = cm + off.max(0) + 2 * sig.max()
        ok = (cm[:, 0] > margin / 4) & (cm[:, 0] < width - margin / 4) & (cm[:, 1] > margin / 4) \
            & (cm[:, 1] < height - margin / 4)
        gt["t_us"].append(ms[ok]); gt["target"].append(np.full(ok.sum(), k))
        gt["cx"].append(cm[ok, 0]); gt["cy"].append(cm[ok, 1])
        gt["x0"].append(lo[ok, 0]); gt["y0"].append(lo[ok, 1]); gt["x1"].append(hi[ok, 0]); gt["y1"].append(hi[ok, 1])
    for _ in range(clutter):
        n = rng.poisson(clutter_rate * duration_s)
        t = np.sort(rng.integers(0, dur, n))
        cx, cy = rng.uniform(60, width - 60), rng.uniform(60, height - 60)
        L = rng.uniform(40, 90)
        ang = rng.uniform(0, np.pi)
        amp, fr = rng.uniform(3, 10), rng.uniform(1, 4)
        d = np.array([np.cos(ang), np.sin(ang)])
        nrm = np.array([-d[1], d[0]])
        sft = amp * np.sin(2 * np.pi * fr * t * 1e-6)
        u = rng.uniform(-L / 2, L / 2, n)
        pos = np.array([cx, cy])[None] + u[:, None] * d[None] + (sft + rng.normal(0, 0.8, n))[:, None] * nrm[None]
        inside = (pos[:, 0] >= 0) & (pos[:, 0] < width) & (pos[:, 1] >= 0) & (pos[:, 1] < height)
        xs.append(pos[inside, 0]); ys.append(pos[inside, 1]); ts.append(t[inside])
        ps.append(rng.integers(0, 2, inside.sum())); tg.append(np.zeros(inside.sum(), int))
    n = rng.poisson(noise_rate * duration_s)
    xs.append(rng.uniform(0, width, n)); ys.append(rng.uniform(0, height, n))
    ts.append(np.sort(rng.integers(0, dur, n))); ps.append(rng.integers(0, 2, n)); tg.append(np.zeros(n, int))
    x = np.concatenate(xs); y = np.concatenate(ys); t = np.concatenate(ts)
    p = np.concatenate(ps); target = np.concatenate(tg)
    order = np.argsort(t, kind="stable")
    ev = Events.from_arrays(np.clip(x[order], 0, width - 1), np.clip(y[order], 0, height - 1), t[order], p[order])
    target = target[order].astype(np.int32)
    gtab = {k: np.concatenate(v) if v else np.zeros(0) for k, v in gt.items()}
    o = np.lexsort((gtab["target"], gtab["t_us"]))
    gtab = {k: v[o] for k, v in gtab.items()}
    gtab["t_us"] = gtab["t_us"].astype(np.int64)
    gtab["target"] = gtab["target"].astype(np.int32)
    return ToyScene(ev, (target > 0).astype(np.uint8), target, gtab, width, height)
