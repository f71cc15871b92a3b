"""How long the UAV identities of predictions last, split into identities on drones and on clutter.

    python benchmarks/track_spans.py --pairs SCENE.h5 PRED.h5 [SCENE.h5 PRED.h5 ...] [--near-px 30]

For each pair (a synthetic scene with its ``/tracks/gt_drones`` truth, a prediction of ``esuav detect`` with its
``/tracks/uav_tracks``), every predicted identity is "on a drone" when more than half of its rows lie within
``--near-px`` px of a true drone's centre in the same millisecond (2 ms tolerance), else "on clutter". Prints
the counts and, for spans of 0, 50, 100, 200 and 400 ms, how many identities of each kind last longer (span: the
last row's time minus the first's). docs/detector.md ("Track confirmation") runs it on the validation scenes
with ``track_min_span_us=0`` predictions.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path[:] = [q for q in sys.path if os.path.abspath(q or ".") != os.path.dirname(os.path.abspath(__file__))]


def identity_spans(scene: str, pred: str, near_px: float) -> list[tuple[float, bool]]:
    """[(span ms, on a drone)] of the prediction's identities."""
    from dataset.eventfile import EventFile

    with EventFile(scene) as ef:
        gt = ef.tables["gt_drones"]
    with EventFile(pred) as ef:
        tr = ef.tables["uav_tracks"]
    drones = []
    for k in np.unique(gt["target"]):
        m = gt["target"] == k
        drones.append((gt["t_us"][m], gt["cx"][m], gt["cy"][m]))
    out = []
    for u in np.unique(tr["target"]):
        m = tr["target"] == u
        t, x, y = tr["t_us"][m], tr["cx"][m], tr["cy"][m]
        near = np.zeros(t.size, np.bool_)
        for gt_t, gx, gy in drones:
            j = np.clip(np.searchsorted(gt_t, t), 0, gt_t.size - 1)
            near |= (np.abs(gt_t[j] - t) < 2000) & (np.hypot(gx[j] - x, gy[j] - y) < near_px)
        out.append(((int(t.max()) - int(t.min())) / 1e3, bool(near.mean() > 0.5)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", nargs="+", required=True, help="SCENE.h5 PRED.h5, repeated")
    ap.add_argument("--near-px", type=float, default=30.0)
    args = ap.parse_args()
    if len(args.pairs) % 2:
        ap.error("--pairs takes SCENE PRED pairs")
    spans = []
    for scene, pred in zip(args.pairs[::2], args.pairs[1::2]):
        spans += identity_spans(scene, pred, args.near_px)
    s = np.array([d for d, _ in spans])
    on = np.array([o for _, o in spans], np.bool_)
    print(f"{len(spans)} identities: {int(on.sum())} on drones, {int((~on).sum())} on clutter")
    for lim in (0, 50, 100, 200, 400):
        print(f"  lasting longer than {lim:3d} ms: on drones {int((on & (s > lim)).sum()):3d}, "
              f"on clutter {int((~on & (s > lim)).sum()):3d}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
