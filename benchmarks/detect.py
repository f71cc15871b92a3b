"""Speed of the ASUMOT detector (full and --tiny) on a 1280x720 synthetic scene of about 1 million events/s.

    python benchmarks/detect.py [--scene SCENE.h5] [--duration 2] [--rate-scale 6] [--weights W.pt]

Prints, per variant: events/s, median and 99th-percentile per-event latency, peak memory; next to two
baselines measured in the same run on the same events: reading the file (h5py) and the bare tracker core with
no blobs (every event unassociated: the floor of any per-event pass over this stream). Each variant runs in
its own subprocess on one core (torch and numba threads = 1) so that peak RSS belongs to it alone.

Per-event latency: the stream is fed as the sensor would deliver it, in slices of ``--slice-us`` (1 ms) of event
time; an event's latency is the time it waits for its slice to close (slice end - t_event) plus the wall time
the detector took for that slice (its label is known when the call returns). GFLOPs: the verifier's FLOPs per
patch (torch.utils.flop_counter) times the patches the run scored, per second of input.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def one(args) -> dict:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from dataset.eventfile import EventFile
    from tracker.detector.config import DetectorConfig

    ef = EventFile(args.scene)
    ev = ef.read()
    W, H = ef.info.width, ef.info.height
    dur_s = (int(ev.t[-1]) - int(ev.t[0])) * 1e-6
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if args.one == "read":
        t0 = time.perf_counter()
        n = sum(c.size for c in ef.chunks())
        secs = time.perf_counter() - t0
        return {"variant": "read (h5py)", "events": n, "seconds": secs, "ev_per_s": n / secs}
    if args.one == "core":
        from tracker.blobs import BlobTracker
        from tracker.detector.pipeline import detector_blob_params

        trk = BlobTracker(width=W, height=H, params=detector_blob_params(), capacity=256)
        trk.step(ev.slice(0, 1000))
        t0 = time.perf_counter()
        for s in range(1000, ev.size, 1 << 20):
            trk.step(ev.slice(s, s + (1 << 20)))
        secs = time.perf_counter() - t0
        return {"variant": "core, no blobs", "events": ev.size - 1000, "seconds": secs,
                "ev_per_s": (ev.size - 1000) / secs}
    from tracker.detector.pipeline import Detector
    from tracker.detector.verifier_net import flops_per_patch

    cfg = DetectorConfig(tiny=(args.one == "tiny"))
    warm = Detector(width=W, height=H, config=cfg, verifier=args.weights)
    warm.process(ev.slice(0, 200_000))  # compile / warm every kernel once
    det = Detector(width=W, height=H, config=cfg, verifier=args.weights)
    slice_us = int(args.slice_us)
    edges = np.arange(int(ev.t[0]) // slice_us * slice_us, int(ev.t[-1]) + slice_us + 1, slice_us)
    idx = np.searchsorted(ev.t, edges)
    lat = np.empty(ev.size, np.float64)
    t_all = time.perf_counter()
    for k in range(edges.size - 1):
        a, b = int(idx[k]), int(idx[k + 1])
        if a == b:
            continue
        t0 = time.perf_counter()
        det.process(ev.slice(a, b))
        wall = time.perf_counter() - t0
        lat[a:b] = (edges[k + 1] - ev.t[a:b]) * 1e-6 + wall
    secs = time.perf_counter() - t_all
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    fl = flops_per_patch() if det.verifier is not None else 0
    return {"variant": "detect --tiny" if args.one == "tiny" else "detect (full)", "events": int(ev.size),
            "seconds": secs, "ev_per_s": ev.size / secs, "lat_median_ms": float(np.median(lat) * 1e3),
            "lat_p99_ms": float(np.percentile(lat, 99) * 1e3), "peak_rss_mib": rss / 1024,
            "rss_growth_mib": (rss - rss0) / 1024, "patches": det.stats.patches, "mce_calls": det.stats.mce_calls,
            "gflops_per_patch": fl / 1e9, "gflops_per_s_input": fl * det.stats.patches / dur_s / 1e9,
            "input_rate_ev_s": ev.size / dur_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=None, help="1280x720 event file (default: synthesise one)")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rate-scale", type=float, default=6.0, help="synth event_rate_scale (6: ~1e6 ev/s)")
    ap.add_argument("--seed", type=int, default=300)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--slice-us", type=int, default=1000)
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args)))
        return 0
    if args.scene is None:
        from dataset.synth import write_scene

        args.scene = f"/tmp/esuav_bench_detect_{args.seed}.h5"
        if not os.path.exists(args.scene):
            write_scene(args.scene, seed=args.seed, duration_s=args.duration, drones=3,
                        event_rate_scale=args.rate_scale)
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--scene", args.scene, "--slice-us", str(args.slice_us)]
    if args.weights:
        cmd += ["--weights", args.weights]
    print(f"scene {args.scene}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for v in ("read", "core", "full", "tiny"):
        out = subprocess.run(cmd + ["--one", v], capture_output=True, text=True, env=env)
        if out.returncode:
            print(out.stderr, file=sys.stderr)
            return 1
        r = json.loads(out.stdout.strip().splitlines()[-1])
        line = f"{r['variant']:>16}: {r['ev_per_s'] / 1e6:7.3f} Mev/s"
        if "lat_median_ms" in r:
            line += (f", latency median {r['lat_median_ms']:.2f} ms p99 {r['lat_p99_ms']:.2f} ms, peak RSS "
                     f"{r['peak_rss_mib']:.0f} MiB, input {r['input_rate_ev_s'] / 1e6:.2f} Mev/s, "
                     f"{r['patches']} patches, {r['mce_calls']} MCE calls, verifier "
                     f"{r['gflops_per_patch'] * 1e3:.2f} MFLOP/patch = {r['gflops_per_s_input']:.3f} GFLOP/s of input")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
