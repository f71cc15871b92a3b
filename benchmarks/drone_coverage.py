"""Where a detector's missed drone bins lie in time: before each drone's first detection (latency), after it
(drop-outs), or on drones never found; per scene family, from prediction files already written.

    python benchmarks/drone_coverage.py --dir DIR [--variant full_new_w] [--bin-ms 50]

``DIR`` holds scenes ``FAMILY_SEED_*.h5`` and the predictions ``benchmarks/heldout.py`` writes beside them
(``pred_FAMILY_SEED_VARIANT.h5``). Per true drone, the (drone, bin) pairs of Pd's denominator (bins of
``--bin-ms`` from the scene's first event that hold events of the drone) split into: detected (one predicted
UAV event of the drone in the bin, Pd's rule with ``min_fraction`` 1e-4), missed before the drone's first
detected bin, missed after it, and missed on a drone with no detected bin. Printed per family and pooled:
the four fractions of all pairs (the first is Pd), the median delay from a drone's first event to its
first detected event, ms, and Acc within the detected bins (the drones' events in those bins that are labelled
UAV): what the blobs' support leaves out once a drone is found.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import sys
from collections import defaultdict

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

from dataset.eventfile import EventFile  # noqa: E402

BANDS = (1, 5, 20, 80)   # lower ends of the bands of a drone's events in one bin


def coverage(scene: str, pred: str, bin_us: int) -> list[tuple]:
    """Per true drone of ``scene``: (detected, missed before, missed after, missed never, delay ms, its events in
    detected bins, how many of them are labelled, [(events in the bin, 0 detected / 1 missed before / 2 missed after /
    3 never) per bin of the drone])."""
    with EventFile(scene) as ef:
        t = ef.read().t
        target = ef.read_labels("target")
    with EventFile(pred) as pf:
        hit = pf.read_labels("label") == 1
    b = (t - t[0]) // bin_us
    rows = []
    for d in np.unique(target[target > 0]):
        m = target == d
        bins, n_in_bin = np.unique(b[m], return_counts=True)
        det_bins = np.unique(b[m & hit])
        hit_bin = np.isin(bins, det_bins)
        # per bin: 0 detected, 1 missed before the first detection, 2 missed after it, 3 on a drone never detected
        kind = np.where(hit_bin, 0, np.where(bins < det_bins[0], 1, 2)) if det_bins.size else np.full(bins.size, 3)
        pairs = list(zip(n_in_bin.tolist(), kind.tolist()))
        if det_bins.size == 0:
            rows.append((0, 0, 0, int(bins.size), float("nan"), 0, 0, pairs))
            continue
        first = det_bins[0]
        before = int(np.count_nonzero(bins < first))
        after = int(bins.size - before - det_bins.size)
        delay = (int(t[m & hit][0]) - int(t[m][0])) / 1000
        in_det = m & np.isin(b, det_bins)
        rows.append((int(det_bins.size), before, after, 0, delay, int(in_det.sum()), int((in_det & hit).sum()),
                     pairs))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", required=True)
    ap.add_argument("--variant", default="full_new_w", help="the prediction files' suffix (heldout.py's slug)")
    ap.add_argument("--bin-ms", type=float, default=50.0)
    args = ap.parse_args()
    per: dict[str, list] = defaultdict(list)
    mot: dict[str, int] = defaultdict(int)
    for pred in sorted(glob.glob(os.path.join(args.dir, f"pred_*_{args.variant}.h5"))):
        m = re.match(rf"pred_(.+)_(\d+)_{re.escape(args.variant)}\.h5$", os.path.basename(pred))
        scenes = glob.glob(os.path.join(args.dir, f"{m.group(1)}_{m.group(2)}_*.h5")) if m else []
        if len(scenes) != 1:
            print(f"{pred}: no single scene file beside it; skipped")
            continue
        per[m.group(1)] += coverage(scenes[0], pred, int(args.bin_ms * 1000))
        for k, v in mot_counts(scenes[0], pred).items():
            mot[k] += v
    if not per:
        print(f"no prediction files pred_*_{args.variant}.h5 in {args.dir}")
        return 1
    print(f"{'family':>22} {'drones':>6} {'detected':>8} {'before':>7} {'after':>7} {'never':>7} {'delay ms':>8} "
          f"{'Acc in detected bins':>20}")
    for name, rows in [*sorted(per.items()), ("pooled", [r for v in per.values() for r in v])]:
        a = np.array([r[:4] for r in rows], float)
        tot = a.sum()
        delays = [r[4] for r in rows if r[4] == r[4]]
        med = f"{np.median(delays):8.0f}" if delays else f"{'-':>8}"
        n_in, n_hit = sum(r[5] for r in rows), sum(r[6] for r in rows)
        acc_in = f"{n_hit / n_in:20.3f}" if n_in else f"{'-':>20}"
        print(f"{name:>22} {len(rows):6d} " + " ".join(f"{v / tot:7.3f} " for v in a.sum(axis=0)) + med + " "
              + acc_in)
    pairs = np.array([q for v in per.values() for r in v for q in r[7]], float).reshape(-1, 2)
    print(f"pooled Pd by the drone's events in a {args.bin_ms:g} ms bin:")
    for lo, hi in zip(BANDS, (*BANDS[1:], None)):
        m = (pairs[:, 0] >= lo) & ((pairs[:, 0] < hi) if hi else True)
        name = f"{lo}-{hi - 1}" if hi else f">= {lo}"
        if not m.any():
            print(f"  {name:>8} events: none")
            continue
        f = [float(np.mean(pairs[m, 1] == k)) for k in range(4)]
        print(f"  {name:>8} events: {m.mean():.3f} of the pairs, Pd {f[0]:.3f}; missed before {f[1]:.3f}, "
              f"after {f[2]:.3f}, never {f[3]:.3f}")
    n = mot["num_objects"]
    parts = [mot[k] / n for k in ("num_misses", "num_false_positives", "num_switches")]
    print(f"pooled MOTA {1 - sum(parts):.3f} = 1 - misses {parts[0]:.3f} - false positives {parts[1]:.3f} - "
          f"switches {parts[2]:.3f} ({n} ground-truth objects)")
    return 0


def mot_counts(scene: str, pred: str) -> dict[str, int]:
    """The MOT counts of ``pred`` against ``scene`` (objects, misses, false positives, switches)."""
    from eval.bench.evaluate import evaluate_pair

    t = evaluate_pair(scene, pred)["tracking"]
    return {k: int(t[k]) for k in ("num_objects", "num_misses", "num_false_positives", "num_switches")}


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
