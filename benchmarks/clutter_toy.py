"""The clutter map on the detector's toy scenes: MCE evaluations, candidates, clutter events labelled UAV and
drone recall with the map off and on.

    python benchmarks/clutter_toy.py [--seeds 1 2 3 4 5 6]

Scenes: :func:`tracker.detector.toyscene.toy_scene` (1.5 s, two drones, four edges oscillating in place at 60 k
events/s, the scene of ``tests/test_detector_clutter.py``), fed in 50 k-event chunks to
:class:`tracker.detector.pipeline.Detector` with the defaults and with ``clutter_cooldown_us=0``. Counts only.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    args = ap.parse_args()
    import numpy as np

    from tracker.detector.config import DetectorConfig
    from tracker.detector.pipeline import Detector
    from tracker.detector.toyscene import toy_scene

    print("| seed | map | MCE evaluations | candidates | failed | clutter events labelled UAV | drone recall |")
    print("|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        sc = toy_scene(seed=seed, duration_s=1.5, drones=2, clutter=4, clutter_rate=60_000.0)
        drone = sc.label == 1
        for name, cfg in (("off", DetectorConfig(clutter_cooldown_us=0)), ("on", DetectorConfig())):
            det = Detector(width=sc.width, height=sc.height, config=cfg)
            ev = sc.events
            lab = np.concatenate([det.process(ev.slice(s, min(s + 50_000, ev.size)))[0]
                                  for s in range(0, ev.size, 50_000)])
            det.finish()
            st = det.stats
            print(f"| {seed} | {name} | {st.mce_calls} | {st.candidates} | {st.failed} | "
                  f"{int(np.count_nonzero(lab[~drone]))} | {np.mean(lab[drone] == 1):.3f} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
