"""Paired speed comparison of the ASUMOT detector in two source trees (this one and a baseline copy, e.g. from
``git archive``) on the same scene, runs alternating so that both see the same machine load.

    python benchmarks/detect_ab.py --baseline /tmp/base_tree [--scene S.h5] [--repeats 3] [--variants full tiny]

Each run is its own subprocess on one thread (torch, numba, OpenMP) with ``PYTHONPATH`` set to its tree: a
warm-up detector compiles / loads every kernel on the first 200 k events, then a fresh ``Detector`` processes the
whole scene in 1 ms slices (as ``benchmarks/detect.py``). Printed per run: wall seconds, CPU seconds of the
process (``time.process_time``, less sensitive to other jobs on a shared machine than the wall time) and
events/s of each; then the medians per tree and variant. Default scene: the one ``benchmarks/detect.py
--rate-scale 2.5 --seed 301`` makes (2 s, 3 drones, about 1 Mev/s).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = r"""
import json, sys, time
import numpy as np
import torch
torch.set_num_threads(1)
from dataset.eventfile import EventFile
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
ef = EventFile(sys.argv[1]); ev = ef.read(); W, H = ef.info.width, ef.info.height
cfg = DetectorConfig(tiny=sys.argv[2] == "tiny")
Detector(width=W, height=H, config=cfg).process(ev.slice(0, 200_000))
det = Detector(width=W, height=H, config=cfg)
edges = np.arange(int(ev.t[0]) // 1000 * 1000, int(ev.t[-1]) + 1001, 1000)
idx = np.searchsorted(ev.t, edges)
w0, c0 = time.perf_counter(), time.process_time()
for k in range(edges.size - 1):
    a, b = int(idx[k]), int(idx[k + 1])
    if b > a:
        det.process(ev.slice(a, b))
det.finish()
print(json.dumps({"events": int(ev.size), "wall": time.perf_counter() - w0, "cpu": time.process_time() - c0}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="root of the baseline source tree")
    ap.add_argument("--scene", default=None, help="event file (default: benchmarks/detect.py's seed-301 scene)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=["full", "tiny"], choices=["full", "tiny"])
    args = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if args.scene is None:
        from dataset.synth import write_scene

        args.scene = "/tmp/esuav_bench_detect_301.h5"
        if not os.path.exists(args.scene):
            write_scene(args.scene, seed=301, duration_s=2.0, drones=3, event_rate_scale=2.5)
    trees = {"baseline": os.path.abspath(args.baseline), "this tree": here}
    print(f"scene {args.scene}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    res: dict[tuple[str, str], list[dict]] = {}
    for r in range(args.repeats):
        for v in args.variants:
            for name, root in trees.items():
                env = dict(os.environ, PYTHONPATH=root, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
                           MKL_NUM_THREADS="1", NUMBA_CACHE_DIR="/tmp/numba_ab" + root.replace("/", "_"))
                out = subprocess.run([sys.executable, "-c", CHILD, args.scene, v], capture_output=True, text=True,
                                     env=env, cwd=root)
                if out.returncode:
                    print(out.stderr, file=sys.stderr)
                    return 1
                d = json.loads(out.stdout.strip().splitlines()[-1])
                res.setdefault((v, name), []).append(d)
                print(f"run {r + 1} {v:>4} {name:>9}: wall {d['wall']:6.2f} s ({d['events'] / d['wall'] / 1e6:.3f} "
                      f"Mev/s), cpu {d['cpu']:6.2f} s ({d['events'] / d['cpu'] / 1e6:.3f} Mev/s); load "
                      f"{os.getloadavg()[0]:.1f}", flush=True)
    for (v, name), ds in res.items():
        w = statistics.median(d["wall"] for d in ds)
        c = statistics.median(d["cpu"] for d in ds)
        n = ds[0]["events"]
        print(f"median {v:>4} {name:>9}: wall {n / w / 1e6:.3f} Mev/s, cpu {n / c / 1e6:.3f} Mev/s")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
