"""Real-time factor of the ASUMOT detector (full and --tiny) on cluttered synthetic scenes of about 0.3, 0.6 and
1.0 million events/s, in this source tree and a baseline tree (e.g. a ``git archive`` copy of main), runs
alternating so that both see the same machine load.

    python benchmarks/detect_rtf.py --baseline /tmp/main_tree [--seed 501] [--duration 1.0] [--repeats 1]
                                    [--set FIELD=VALUE ...]

Scenes: ``esuav synth`` (``dataset.synth.write_scene``) 1280x720, 3 drones, clutter on, ``--seed``,
event_rate_scale 0.75 / 1.45 / 2.5 (about 0.3 / 0.6 / 1.0 Mev/s). Each run is a fresh process on one thread
(numba, OpenMP, BLAS) with ``PYTHONPATH`` set to its tree and the tree's own Numba cache (warmed by one untimed
run first). Printed per scene, variant and tree:

* RTF: seconds of recording per CPU second of the detector (``time.process_time`` over the whole recording fed in
  1 ms slices, after the first slice), and the same as Mev/s;
* steady RTF: the same (median, and the range over the repeats) for a second, fresh detector on the same recording in the same process, once every kernel
  has been loaded from the Numba cache (the first run pays those loads: kernels that the first 1 ms slice does not
  reach, such as MCE, verifier and UAV layer, load when first called);
* start-up: wall seconds from the process start (before any import) to the labels of the first 1 ms slice
  (imports, weights, Numba cache, first control step);
* peak RSS of the process (MiB).

``--warm-up``: this tree's runs first call :func:`tracker.detector.warmup.warm_up` (the weights loaded once and
shared, as a live user would), inside the start-up time; "RTF" is then what a live stream sees from its first
slice on. The baseline's runs do not warm up.

``--set`` changes fields of ``DetectorConfig`` (numbers or true/false) in this tree's runs only, e.g. ``--set
mce_cooldown_us=50000``: the baseline tree runs its defaults, so the rows compare an option with the baseline.
``--weights W.npz``: this tree's runs load these verifier weights (inside the start-up time); the baseline's its
packaged ones.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CHILD = r"""
import sys, time
t_spawn = float(sys.argv[3])
import json, resource
import numpy as np
from dataset.eventfile import EventFile
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
ef = EventFile(sys.argv[1]); ev = ef.read(); W, H = ef.info.width, ef.info.height
cfg = DetectorConfig(tiny=sys.argv[2] == "tiny", **json.loads(sys.argv[4]))
verifier = None
if cfg.use_mt and (sys.argv[6] or sys.argv[5] == "warm"):
    # weights given, or a warm-up: loaded once here (cold runs otherwise load the packaged ones in Detector)
    from tracker.detector.verifier import Verifier
    verifier = Verifier(sys.argv[6] or None)
if sys.argv[5] == "warm":
    # what a live user does before the stream: load the weights once, then every kernel (tracker.detector.warmup)
    from tracker.detector.warmup import warm_up
    warm_up(cfg, verifier=verifier)
edges = np.arange(int(ev.t[0]) // 1000 * 1000, int(ev.t[-1]) + 1001, 1000)
idx = np.searchsorted(ev.t, edges)

def run():
    # a fresh detector: the first 1 ms slice untimed, then CPU seconds for the rest of the recording
    det = Detector(width=W, height=H, config=cfg, verifier=verifier)
    det.process(ev.slice(int(idx[0]), int(idx[1])))
    t_first = time.time()
    c0 = time.process_time()
    for k in range(1, edges.size - 1):
        a, b = int(idx[k]), int(idx[k + 1])
        if b > a:
            det.process(ev.slice(a, b))
    det.finish()
    return time.process_time() - c0, t_first

cpu, t_first = run()
cpu_steady, _ = run()   # every kernel is loaded now (steady state)
dur = (int(ev.t[-1]) - int(ev.t[0])) * 1e-6
n = int(ev.size - idx[1])
print(json.dumps({"events": n, "dur": dur, "cpu": cpu, "cpu_steady": cpu_steady, "startup": t_first - t_spawn,
                  "input": ev.size / dur, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

RATES = ((0.75, "0.3"), (1.45, "0.6"), (2.5, "1.0"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="root of the baseline source tree")
    ap.add_argument("--seed", type=int, default=501)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="DetectorConfig fields to change in this tree's runs (not the baseline's)")
    ap.add_argument("--weights", default=None,
                    help="verifier weights of this tree's runs (default: the packaged ones; the baseline's always)")
    ap.add_argument("--warm-up", action="store_true",
                    help="this tree's runs call tracker.detector.warmup.warm_up before the first detector (start-up "
                         "includes it); the baseline's do not")
    args = ap.parse_args()
    from tracker.detector.config import config_changes

    try:
        changes = config_changes(args.set)
    except ValueError as e:
        ap.error(str(e))
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"baseline": os.path.abspath(args.baseline), "this tree": here}
    from dataset.synth import write_scene

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; CPU-time RTF (one thread)"
          + ("; this tree warms up first" if args.warm_up else "") + "".join(f"; this tree with {k}={v}" for k, v in changes.items())
          + (f"; this tree's weights {args.weights}" if args.weights else ""))

    def run(root, scene, v):
        env = dict(os.environ, PYTHONPATH=root, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
                   OPENBLAS_NUM_THREADS="1", NUMBA_CACHE_DIR="/tmp/numba_rtf" + root.replace("/", "_"))
        ch = json.dumps(changes if root == here else {})
        warm = "warm" if args.warm_up and root == here else "cold"
        weights = os.path.abspath(args.weights) if args.weights and root == here else ""
        out = subprocess.run([sys.executable, "-c", CHILD, scene, v, repr(time.time()), ch, warm, weights],
                             capture_output=True, text=True, env=env, cwd=root)
        if out.returncode:
            print(out.stderr, file=sys.stderr)
            raise SystemExit(1)
        return json.loads(out.stdout.strip().splitlines()[-1])

    for scale, name in RATES:
        scene = f"/tmp/esuav_bench_rtf_{args.seed}_{scale}_{args.duration}.h5"
        if not os.path.exists(scene):
            write_scene(scene, seed=args.seed, duration_s=args.duration, drones=3, event_rate_scale=scale)
        for v in ("full", "tiny"):
            res: dict[str, list[dict]] = {}
            for root in trees.values():
                run(root, scene, v)  # warm the tree's Numba cache
            for _ in range(args.repeats):
                for tn, root in trees.items():
                    res.setdefault(tn, []).append(run(root, scene, v))
            for tn, ds in res.items():
                cpu = statistics.median(d["cpu"] for d in ds)
                cpu_s = statistics.median(d["cpu_steady"] for d in ds)
                d = ds[0]
                print(f"~{name} Mev/s (input {d['input'] / 1e6:.2f}) {v:>4} {tn:>9}: RTF {d['dur'] / cpu:5.2f}, "
                      f"{d['events'] / cpu / 1e6:.3f} Mev/s, steady RTF {d['dur'] / cpu_s:5.2f} "
                      f"({min(d['dur'] / x['cpu_steady'] for x in ds):.2f}-"
                      f"{max(d['dur'] / x['cpu_steady'] for x in ds):.2f}), "
                      f"{d['events'] / cpu_s / 1e6:.3f} Mev/s, "
                      f"start-up {statistics.median(x['startup'] for x in ds):.2f} s, "
                      f"peak RSS {max(x['rss'] for x in ds):.0f} MiB; load {os.getloadavg()[0]:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
