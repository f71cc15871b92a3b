"""Where the ASUMOT detector's CPU time goes, per role, on one scene: the per-event kernel, MCE (SAE patch, blur,
ORB, C_k), the rest of initiation, verification (patch rendering + network), the UAV layer (MCC + GM-PHD),
lifecycle and reporting; CPU seconds of this process (``time.process_time``, one thread) around each call.

    python benchmarks/detect_profile.py [--scene S.h5] [--tiny] [--mce-backend opencv|numba] [--set FIELD=VALUE ...]

Default scene: ``esuav synth`` seed 401, 1 s, 3 drones, event_rate_scale 1.5 (about 0.6 Mev/s with clutter),
fed in 1 ms slices after a warm-up detector on the first 200 k events. The timers add a few us per call.
``--set`` changes fields of ``DetectorConfig`` (numbers or true/false), e.g. ``--set mce_blob_skip_px=24``.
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
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--mce-backend", default="opencv", choices=["opencv", "numba"])
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="DetectorConfig fields to change")
    args = ap.parse_args()
    from tracker.detector.config import config_changes

    try:
        changes = config_changes(args.set)
    except ValueError as e:
        ap.error(str(e))
    import numpy as np

    import tracker.detector.pipeline as pl
    from dataset.eventfile import EventFile
    from tracker.detector.config import DetectorConfig
    from tracker.detector.mce import MotionConsistencyEstimator

    if args.scene is None:
        from dataset.synth import write_scene

        args.scene = "/tmp/esuav_bench_mce_401.h5"
        if not os.path.exists(args.scene):
            write_scene(args.scene, seed=401, duration_s=1.0, drones=3, event_rate_scale=1.5)
    ef = EventFile(args.scene)
    ev = ef.read()
    W, H = ef.info.width, ef.info.height
    cfg = DetectorConfig(tiny=args.tiny, **changes)
    spent: dict[str, float] = {}

    def timed(name, f):
        def g(*a, **k):
            c0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.process_time() - c0
        return g

    def make():
        det = pl.Detector(width=W, height=H, config=cfg)
        det._detect_events = timed("per-event kernel", det._detect_events)
        det.mce = MotionConsistencyEstimator(cfg, backend=args.mce_backend)
        det.mce.evaluate = timed("MCE evaluations", det.mce.evaluate)
        if det.verifier is not None:
            det.render = timed("verifier patches (render)", det.render)
            det.verifier = timed("verifier network", det.verifier)
        det.uav.step = timed("UAV layer (MCC + GM-PHD)", det.uav.step)
        det._lifecycle = timed("lifecycle", det._lifecycle)
        det.tracks.emit_until = timed("reporting", det.tracks.emit_until)
        return det

    pl.spawn_candidates = timed("initiation (incl. MCE)", pl.spawn_candidates)
    make().process(ev.slice(0, 200_000))
    spent.clear()
    det = make()
    det._control = timed("control step (all)", det._control)
    edges = np.arange(int(ev.t[0]) // 1000 * 1000, int(ev.t[-1]) + 1001, 1000)
    idx = np.searchsorted(ev.t, edges)
    c0 = time.process_time()
    for k in range(edges.size - 1):
        a, b = int(idx[k]), int(idx[k + 1])
        if b > a:
            det.process(ev.slice(a, b))
    total = time.process_time() - c0
    dur = (int(ev.t[-1]) - int(ev.t[0])) * 1e-6
    print(f"{args.scene}: {ev.size / dur / 1e6:.2f} Mev/s input, {dur:.2f} s; {'tiny' if args.tiny else 'full'}, "
          f"MCE backend {args.mce_backend}{''.join(f', {k}={v}' for k, v in changes.items())}: {total:.3f} CPU s (RTF {dur / total:.2f}); {det.stats.mce_calls} MCE "
          f"evaluations, {det.stats.patches} verifier patches, {det.stats.steps} control steps")
    for name, s in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {name:>28}: {s:6.3f} s  {100 * s / total:5.1f} %")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
