"""Cost of one MCE evaluation (SAE patch, blur, ORB keypoints, C_k) with the two keypoint backends of
:class:`tracker.detector.mce.MotionConsistencyEstimator` (``opencv``: ``cv2.ORB``; ``numba``:
``tracker.detector.orb``), on the same SAE and the same events, CPU time of this process on one thread.

    python benchmarks/mce_backends.py [--scene S.h5] [--calls 2000]

The SAE holds the last 40,000 events before t = 0.5 s of the scene (all unassociated); each call evaluates at
one of them. Also printed: how often the two backends disagree on the keypoint count or the trigger, and the
largest C_k difference. Default scene: ``esuav synth`` seed 401, 1 s, 3 drones, event_rate_scale 1.5
(about 0.6 Mev/s with clutter).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=None)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from dataset.eventfile import EventFile
    from tracker.detector.config import DetectorConfig
    from tracker.detector.mce import MotionConsistencyEstimator
    from tracker.detector.sae import new_sae, sae_add

    if args.scene is None:
        from dataset.synth import write_scene

        args.scene = "/tmp/esuav_bench_mce_401.h5"
        if not os.path.exists(args.scene):
            write_scene(args.scene, seed=401, duration_s=1.0, drones=3, event_rate_scale=1.5)
    ef = EventFile(args.scene)
    ev = ef.read()
    k = int(np.searchsorted(ev.t, int(ev.t[0]) + 500_000))
    a = max(0, k - 40_000)
    sae = new_sae(ef.info.width, ef.info.height, cell=32)
    sae_add(*sae, 32, ev.x[a:k], ev.y[a:k], ev.t[a:k], np.ones(k - a, np.uint8))
    t = int(ev.t[k - 1])
    q = np.random.default_rng(0).integers(a, k, args.calls)
    pts = [(int(ev.x[i]), int(ev.y[i])) for i in q]
    res = {}
    for be in ("opencv", "numba"):
        m = MotionConsistencyEstimator(DetectorConfig(), backend=be)
        for x, y in pts[:20]:
            m.evaluate(sae.T, x, y, t)  # compile / warm
        c0 = time.process_time()
        res[be] = [m.evaluate(sae.T, x, y, t) for x, y in pts]
        us = (time.process_time() - c0) / len(pts) * 1e6
        print(f"{be:>6}: {us:7.1f} us CPU per evaluation", flush=True)
    o, n = res["opencv"], res["numba"]
    print(f"disagree: keypoint count {sum(a.n_keypoints != b.n_keypoints for a, b in zip(o, n))}, trigger "
          f"{sum(a.trigger != b.trigger for a, b in zip(o, n))} of {len(pts)}; max |dC_k| "
          f"{max(abs(a.consistency - b.consistency) for a, b in zip(o, n)):.2e}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
