"""The per-call cost of calling the detector's state-taking kernels through Numba's dispatcher and through their
bound specialisation (:mod:`tracker.specialisation`), on a detector that has run 200 k events of a scene.

    python benchmarks/detect_dispatch.py [--scene S.h5] [--calls 20000]

Each kernel is called with an empty event range (``detect_events``, i0 = i1) or at a time where nothing changes
(``lifecycle_kernel`` twice at the same step), so the figure is the call overhead; best of 5 rounds, us per call.
Default scene: ``esuav synth`` seed 501, 1 s, 3 drones, event_rate_scale 1.45 (``benchmarks/detect_rtf.py``'s
0.6 Mev/s scene).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _per_call(f, args, calls: int) -> float:
    best = float("inf")
    for _ in range(5):
        c0 = time.perf_counter()
        for _ in range(calls):
            f(*args)
        best = min(best, time.perf_counter() - c0)
    return best / calls * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=None)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    import numpy as np

    from dataset.eventfile import EventFile
    from tracker.detector.kernels import detect_events
    from tracker.detector.pipeline import Detector
    from tracker.detector.promotion import lifecycle_kernel

    if args.scene is None:
        from dataset.synth import write_scene

        args.scene = "/tmp/esuav_bench_rtf_501_1.45_1.0.h5"
        if not os.path.exists(args.scene):
            write_scene(args.scene, seed=501, duration_s=1.0, drones=3, event_rate_scale=1.45)
    ef = EventFile(args.scene)
    ev = ef.read(0, 200_000)
    det = Detector(width=ef.info.width, height=ef.info.height)
    det.process(ev)
    x, y, t, p = ev.slice(0, 10)
    out = np.zeros(10, np.uint8), np.zeros(10, np.int32), np.zeros(10, np.float32)
    ev_args = det._event_args(x, y, t, p, 0, 0, *out)
    lc_args = det._lifecycle_args(int(det._next_step) - det.cfg.step_us)
    print(f"{args.scene}: state of {det.trk.capacity} slots, {len(det.trk.state)} arrays; us per call, best of 5 x "
          f"{args.calls}")
    for name, disp, bound, a in (("detect_events", detect_events, det._detect_events, ev_args),
                                 ("lifecycle_kernel", lifecycle_kernel, det._lifecycle_kernel, lc_args)):
        d, b = _per_call(disp, a, args.calls), _per_call(bound, a, args.calls)
        print(f"{name:>17}: dispatcher {d:6.2f}  bound {b:6.2f}  saved {d - b:6.2f}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
