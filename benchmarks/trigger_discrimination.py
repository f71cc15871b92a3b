"""How well the candidate triggers tell drones from the rest: every MCE evaluation of a run, on a drone or not,
with its C_k, |K_k| and compactness kappa_k, and what each trigger rule would spawn from them.

    python benchmarks/trigger_discrimination.py SCENE.h5 [SCENE.h5 ...] [--set FIELD=VALUE ...]

Each scene runs through :class:`tracker.detector.pipeline.Detector` in 1 ms slices (``DetectorConfig`` with the
compactness trigger off, ``compact_tau=0 compact_gate=0``, so that every evaluation computes C_k: the run whose
evaluations are scored; ``--set`` changes it further). Every evaluation at an unassociated event (x, y, t) is
*on a drone* when (x, y) lies in a true drone's box at t padded by 4 px (``tracks/gt_drones``, rows within 40 ms),
as ``benchmarks/drone_latency.py`` matches. kappa_k (:meth:`tracker.detector.mce.MotionConsistencyEstimator.compactness`
with the defaults' ``compact_radius``) is computed beside it. Printed: the counts, the area under the ROC curve of each
score (the probability that an on-drone evaluation scores above an off-drone one, ties half), and per rule the
fraction of on-drone evaluations that trigger and the number of off-drone triggers: C_k > tau_c and |K_k| > n_min
(the seed paper's rule), then the compactness rule (C_k rule with kappa_k >= gate, or kappa_k > tau) for the
defaults' gate and tau and a few others.
"""

from __future__ import annotations

import os
import sys

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [_HERE, os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def auc(score: np.ndarray, pos: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for the positives ``pos`` (Mann-Whitney, ties counted half)."""
    from scipy.stats import rankdata

    r = rankdata(score)
    n1 = int(pos.sum())
    n0 = pos.size - n1
    return float((r[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)) if n1 and n0 else float("nan")


def evaluations(scene: str, cfg, radius: int) -> np.ndarray:
    """[N, 4] float: (C_k, |K_k|, kappa_k, on a drone) of every MCE evaluation of ``scene``."""
    from dataset.eventfile import EventFile
    from drone_latency import drone_boxes, feed_ms, on_a_drone
    from tracker.detector.pipeline import Detector

    with EventFile(scene) as ef:
        ev = ef.read()
        boxes = drone_boxes(ef.tables["gt_drones"])
        W, H = ef.info.width, ef.info.height
    det = Detector(width=W, height=H, config=cfg)
    evaluate = det.mce.evaluate
    rows: list[tuple[float, float, float, float]] = []

    def recorded(T, x, y, t_us, **kw):
        r = evaluate(T, x, y, t_us, **kw)
        kappa, _ = det.mce.compactness(T, x, y, t_us, radius=radius)
        rows.append((r.consistency, r.n_keypoints, kappa, float(on_a_drone(boxes, x, y, int(t_us)))))
        return r

    det.mce.evaluate = recorded
    feed_ms(det, ev)
    return np.asarray(rows, np.float64).reshape(-1, 4)


def main() -> int:
    from drone_latency import parse_scene_args
    from tracker.detector.config import DetectorConfig

    defaults = DetectorConfig()
    args, cfg = parse_scene_args(__doc__, tiny=False, compact_tau=0.0, compact_gate=0.0)
    a = np.concatenate([evaluations(s, cfg, int(defaults.compact_radius)) for s in args.scenes])
    c, nk, kappa, on = a[:, 0], a[:, 1], a[:, 2], a[:, 3] == 1
    print(f"{on.sum()} evaluations on drones, {(~on).sum()} elsewhere, {len(args.scenes)} scenes")
    print("| score | AUC on-drone vs elsewhere |\n|---|---|")
    for name, s in (("C_k", c), ("K_k count", nk), (f"kappa_k (radius {defaults.compact_radius} px)", kappa)):
        print(f"| {name} | {auc(s, on):.3f} |")
    c_rule = (c > cfg.tau_c) & (nk > cfg.n_min)
    print("\n| rule | on-drone evaluations that trigger | off-drone triggers |\n|---|---|---|")
    print(f"| C_k > {cfg.tau_c} and K_k count > {cfg.n_min} | {c_rule[on].mean():.3f} | {int(c_rule[~on].sum())} |")
    rules = [(defaults.compact_gate, defaults.compact_tau), (0.0, 0.25), (0.1, 0.35), (0.15, 0.35), (0.15, 0.5)]
    for gate, tau in dict.fromkeys(rules):
        t = (c_rule & (kappa >= gate)) | (kappa > tau)
        print(f"| C_k rule with kappa_k >= {gate}, or kappa_k > {tau} | {t[on].mean():.3f} | {int(t[~on].sum())} |")
    print(f"\nkappa_k below the gate {defaults.compact_gate} (ORB not run): {np.mean(kappa < defaults.compact_gate):.3f}"
          f" of all evaluations, {np.mean(kappa[on] < defaults.compact_gate):.3f} of those on drones")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
