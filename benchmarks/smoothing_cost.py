"""What fixed-lag smoothing (``DetectorConfig.lag_us``, tracker/detector/smoothing.py) costs ``esuav detect``:
CPU time and peak memory of :func:`tracker.detector.api.detect_file` with and without a lag, on the same scene.

    python benchmarks/smoothing_cost.py [--scene SCENE.h5] [--lag-ms 300] [--repeats 3] [--tiny] [--slice-ms MS]

The default scene is the 0.6 Mev/s cluttered scene of ``benchmarks/detect_rtf.py`` (seed 501), 3 s long (made if
missing).
Runs alternate (causal, lagged, causal, ...) in one process on one thread, after one untimed run of each; printed
per variant: median CPU s (``time.process_time``) and its range, RTF (seconds of recording per CPU second) and
Mev/s, the smoother's counters, and the peak traced Python allocation (``tracemalloc``) of one more run of each.
With ``--slice-ms`` the scene is read once and fed as a live caller feeds it, in slices of that many ms, to a
:class:`tracker.detector.smoothing.LaggedDetector` (nothing written; the UAV tracks and rows of its table).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import tracemalloc

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]
for _v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=None)
    ap.add_argument("--lag-ms", type=float, default=300.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--slice-ms", type=float, default=None, help="feed slices of this many ms (live), not a file")
    args = ap.parse_args()
    if args.slice_ms is not None and not args.slice_ms > 0:
        ap.error("--slice-ms must be > 0")
    from dataset.eventfile import EventFile
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig

    scene = args.scene
    if scene is None:
        from dataset.synth import write_scene

        scene = os.path.join(tempfile.gettempdir(), "esuav_bench_smooth_501_1.45_3.0.h5")
        if not os.path.exists(scene):
            write_scene(scene, seed=501, duration_s=3.0, drones=3, event_rate_scale=1.45)
    with EventFile(scene) as ef:
        ev = ef.read()
        width, height = ef.info.width, ef.info.height
    t = ev.t
    secs = (int(t[-1]) - int(t[0])) * 1e-6
    cfgs = {"causal": DetectorConfig(tiny=args.tiny),
            f"lag {args.lag_ms:g} ms": DetectorConfig(tiny=args.tiny, lag_us=int(round(args.lag_ms * 1000)))}
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "pred.h5")

        def run(cfg):
            if args.slice_ms is None:
                return detect_file(scene, out, cfg)
            return feed_live(ev, width, height, cfg, slice_us=args.slice_ms * 1000.0)

        res = {}
        for cfg in cfgs.values():
            run(cfg)
        times = {k: [] for k in cfgs}
        for _ in range(args.repeats):
            for k, cfg in cfgs.items():
                c0 = time.process_time()
                res[k] = run(cfg)
                times[k].append(time.process_time() - c0)
        peak = {}
        for k, cfg in cfgs.items():
            tracemalloc.start()
            run(cfg)
            peak[k] = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
    feed = "file" if args.slice_ms is None else f"live, {args.slice_ms:g} ms slices"
    print(f"{scene}: {t.size / secs / 1e6:.2f} Mev/s, {secs:.2f} s; {'tiny' if args.tiny else 'full'}, "
          f"{feed}, {args.repeats} repeats")
    print("| variant | CPU s (median, range) | RTF | Mev/s | peak traced MiB | UAV tracks | rows |")
    print("|---|---|---|---|---|---|---|")
    for k, ts in times.items():
        m = statistics.median(ts)
        print(f"| {k} | {m:.3f} ({min(ts):.3f}-{max(ts):.3f}) | {secs / m:.2f} | {t.size / m / 1e6:.2f} | "
              f"{peak[k]:.1f} | {res[k]['uav_tracks']} | {res[k]['rows']} |")
    return 0


def feed_live(ev, width: int, height: int, cfg, *, slice_us: float) -> dict:
    """Feeds ``ev`` to a :class:`LaggedDetector` in slices of ``slice_us`` us; {"uav_tracks", "rows"} of its table."""
    import numpy as np

    from tracker.detector.pipeline import Detector
    from tracker.detector.smoothing import LaggedDetector

    run = LaggedDetector(Detector(width=width, height=height, config=cfg), lag_us=cfg.lag_us)
    edges = np.arange(float(ev.t[0]), float(ev.t[-1]) + slice_us, slice_us)
    idx = np.searchsorted(ev.t, edges)
    for a, b in zip(idx[:-1].tolist(), idx[1:].tolist()):
        if b > a:
            run.process(ev.slice(a, b))
    run.flush()
    table = run.finish()
    return {"uav_tracks": int(np.unique(table["target"]).size), "rows": int(table["t_us"].size)}


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
