"""Can a motion-compensated compactness find faint drones? Scores at drone events and at other events of the
raw Surface of Active Events, by the drone's events in the last 50 ms.

    python benchmarks/faint_discrimination.py SCENE.h5 [SCENE.h5 ...] [--window-ms W] [--radius R]

Every 5 ms of a scene, the SAE T (latest event time per pixel, every event: no blob takes any) is sampled at the
latest event of each true drone in the step (*positives*, banded by the drone's events in the 50 ms before)
and at up to 20 random other events of the step (*negatives*). Scores at a sample e_k = (x, y, t):

    kappa     active pixels (t - T <= 30 ms) within 6 px of e_k over those of the 64 px patch, +1 (the
              detector's compactness kappa_k)
    kappa_v   max over velocity hypotheses v of: active pixels p (t - T(p) <= W) of the 128 px patch with
              |p + v (t - T(p)) - e_k|_inf <= R, over the patch's active pixels, +1

(v: 0 and 12 directions x speeds 100, 200, 400, 800 px/s). For noise uniform in the patch and in time, each
hypothesis expects the same fraction (2R + 1)^2 / 128^2 of the active pixels, so the scores of different v
compare. Printed per band: the positives, the AUC of each score against all negatives, and the share of
positives above the negatives' 99th and 99.9th percentiles.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
from numba import njit

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [_HERE, os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

BANDS = ((1, 4), (5, 19), (20, 79), (80, 10 ** 9))


@njit(cache=True)
def sae_fill(T, x, y, t, i0, i1):
    for k in range(i0, i1):
        T[y[k], x[k]] = t[k]


@njit(cache=True)
def tube_score(T, cx, cy, t_now, window_us, size, radius, hx, hy):
    """max_h count_h / (n + 1) and count_0 / (n + 1) (hx, hy in px/us)."""
    h, w = T.shape
    half = size // 2
    nh = hx.shape[0]
    counts = np.zeros(nh, np.int64)
    n = 0
    for yy in range(max(cy - half, 0), min(cy + half, h)):
        for xx in range(max(cx - half, 0), min(cx + half, w)):
            dt = t_now - T[yy, xx]
            if 0 <= dt <= window_us:
                n += 1
                for j in range(nh):
                    if abs(xx + hx[j] * dt - cx) <= radius and abs(yy + hy[j] * dt - cy) <= radius:
                        counts[j] += 1
    best = 0
    for j in range(nh):
        if counts[j] > best:
            best = counts[j]
    return best / (n + 1.0), counts[0] / (n + 1.0)


def hypotheses():
    hx, hy = [0.0], [0.0]
    for s in (100.0, 200.0, 400.0, 800.0):
        for a in np.arange(12) * (2 * np.pi / 12):
            hx.append(s * np.cos(a) * 1e-6)
            hy.append(s * np.sin(a) * 1e-6)
    return np.array(hx), np.array(hy)


def samples(scene: str, window_us: int, radius: int, rng) -> np.ndarray:
    """[N, 4]: kappa, kappa_v, the drone's events in the last 50 ms (0: a negative), positive."""
    from dataset.eventfile import EventFile
    from tracker.detector.sae import sae_patch_activity

    with EventFile(scene) as ef:
        ev = ef.read()
        target = ef.read_labels("target")
        W, H = ef.info.width, ef.info.height
    x, y, t = (np.ascontiguousarray(a, np.int64) for a in (ev.x, ev.y, ev.t))
    T = np.full((H, W), -10 ** 12, np.int64)
    hx, hy = hypotheses()
    drone_t = {int(d): t[target == d] for d in np.unique(target[target > 0])}
    edges = np.arange(t[0], t[-1] + 5000, 5000)
    idx = np.searchsorted(t, edges)
    rows = []
    for k in range(edges.size - 1):
        a, b = int(idx[k]), int(idx[k + 1])
        if b <= a:
            continue
        sae_fill(T, x, y, t, a, b)
        tb = int(t[b - 1])
        picks = []
        seg = target[a:b]
        for d, dt in drone_t.items():
            j = np.flatnonzero(seg == d)
            if j.size:
                n50 = int(np.searchsorted(dt, tb, "right") - np.searchsorted(dt, tb - 50_000, "left"))
                picks.append((a + int(j[-1]), n50))
        neg = np.flatnonzero(seg == 0)
        if neg.size:
            for j in rng.choice(neg, size=min(20, neg.size), replace=False):
                picks.append((a + int(j), 0))
        for e, n50 in picks:
            n, near = sae_patch_activity(T, int(x[e]), int(y[e]), tb, 30_000, 64, 6)
            kap = near / (n + 1.0) if n >= 3 else 0.0
            kv, _ = tube_score(T, int(x[e]), int(y[e]), tb, window_us, 128, radius, hx, hy)
            rows.append((kap, kv, n50, float(n50 > 0)))
    return np.asarray(rows, np.float64)


def main() -> int:
    from trigger_discrimination import auc

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--window-ms", type=float, default=60.0)
    ap.add_argument("--radius", type=int, default=4)
    args = ap.parse_args()
    if not 0 < args.window_ms <= 1000:
        ap.error(f"--window-ms must lie in (0, 1000], got {args.window_ms}")
    if not 0 <= args.radius <= 32:
        ap.error(f"--radius must lie in [0, 32] px, got {args.radius}")
    rng = np.random.default_rng(0)
    a = np.concatenate([samples(s, int(args.window_ms * 1000), args.radius, rng) for s in args.scenes])
    neg = a[a[:, 3] == 0]
    print(f"{int(a[:, 3].sum())} drone samples, {neg.shape[0]} others, {len(args.scenes)} scenes; window "
          f"{args.window_ms} ms, radius {args.radius} px")
    print("| drone events in 50 ms | samples | AUC kappa | AUC kappa_v | kappa > p99 / p99.9 | kappa_v > p99 / p99.9 |")
    print("|---|---|---|---|---|---|")
    q = {c: np.quantile(neg[:, c], [0.99, 0.999]) for c in (0, 1)}
    for lo, hi in BANDS:
        m = (a[:, 3] == 1) & (a[:, 2] >= lo) & (a[:, 2] <= hi)
        if not m.any():
            continue
        sub = np.concatenate([a[m], neg])
        pos = sub[:, 3] == 1
        cells = [f"{auc(sub[:, c], pos):.3f}" for c in (0, 1)]
        rates = [f"{np.mean(a[m, c] > q[c][0]):.3f} / {np.mean(a[m, c] > q[c][1]):.3f}" for c in (0, 1)]
        print(f"| {lo}-{hi if hi < 10 ** 9 else ''} | {int(m.sum())} | {cells[0]} | {cells[1]} | {rates[0]} | {rates[1]} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
