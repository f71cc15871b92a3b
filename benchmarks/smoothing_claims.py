"""What fixed-lag smoothing (tracker/detector/smoothing.py) labels: the events it adds, split by the identity that
claims them (a true track or a false one) and by what they are (drone events or others).

    python benchmarks/smoothing_claims.py --scenes VAL/*_30[012]_2s_3d.h5 [--lag-ms 300] [--set FIELD=VALUE ...]

Each scene (with ground truth: ``labels/target``) runs through :func:`tracker.detector.api.detect_file` twice,
causal and with the lag (``--set`` changes both runs' ``DetectorConfig``). An added event is one labelled UAV with
the lag and not without. Its identity is a *true track* when most of that identity's causal events are drone
events (any drone), else a *false track*; *unconfirmed* when the identity is not in the lagged ``uav_tracks``
table. Printed per family and pooled: added drone and other events of true, false and unconfirmed tracks.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections import defaultdict

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def claims(gt: np.ndarray, causal_target: np.ndarray, lag_label: np.ndarray, lag_target: np.ndarray,
           kept: set[int]) -> np.ndarray:
    """[true-track drone, true-track other, false-track drone, false-track other, unconfirmed drone, unconfirmed
    other] counts of the events the lag adds."""
    added = (lag_label == 1) & (causal_target == 0)
    out = np.zeros(6, np.int64)
    for u in np.unique(lag_target[added]).tolist():
        m = added & (lag_target == u)
        drone = int(np.count_nonzero(gt[m] > 0))
        other = int(np.count_nonzero(m)) - drone
        own = causal_target == u
        true = own.any() and np.mean(gt[own] > 0) > 0.5
        k = 4 if u not in kept else (0 if true else 2)
        out[k] += drone
        out[k + 1] += other
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="+", required=True)
    ap.add_argument("--lag-ms", type=float, default=300.0)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    from dataset.eventfile import EventFile
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig, config_changes

    changes = config_changes(args.set)
    per = defaultdict(lambda: np.zeros(6, np.int64))
    with tempfile.TemporaryDirectory() as d:
        for sc in args.scenes:
            fam = os.path.basename(sc).split("_")[0]
            a, b = os.path.join(d, "causal.h5"), os.path.join(d, "lag.h5")
            detect_file(sc, a, DetectorConfig(**changes))
            detect_file(sc, b, DetectorConfig(**{**changes, "lag_us": int(round(args.lag_ms * 1000))}))
            with EventFile(sc) as ef:
                gt = ef.read_labels("target")
            with EventFile(a) as ef:
                causal_target = ef.read_labels("target")
            with EventFile(b) as ef:
                lag_label, lag_target = ef.read_labels("label"), ef.read_labels("target")
                kept = set(np.unique(ef.tables["uav_tracks"]["target"]).tolist())
            per[fam] += claims(gt, causal_target, lag_label, lag_target, kept)
    cols = ("true: drone", "true: other", "false: drone", "false: other", "unconfirmed: drone", "unconfirmed: other")
    print(f"events added by a {args.lag_ms:g} ms lag" + "".join(f", {c}" for c in args.set))
    print("| family | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols))
    for fam, v in sorted(per.items()):
        print(f"| {fam} | " + " | ".join(str(int(x)) for x in v) + " |")
    tot = sum(per.values())
    print("| pooled | " + " | ".join(str(int(x)) for x in tot) + " |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
