"""Speed of label propagation (the kernel behind ``esuav label`` and the annotator) and the support-gate sweep.

Speed: a 1280x720 scene of about 1e6 ev/s (uniform background plus K moving Gaussian blobs of 5000 ev/s, all
seeded), K = 1, 4, 16, 64. Reported: events/s of ``BlobTracker.step`` over 64k-event chunks (one core, after a
warm-up; process CPU time, so that other load on the machine counts less), ns per event, the fraction of events that updated a blob, and the peak of memory allocated during the
propagation (tracemalloc); next to two baselines measured in the same run: the memory-bound floor (a Numba pass
reading x, y, t, p) and the tracker with no blob seeded (the per-event grid look-up alone); and the same seeds
with the UAV layer on (``tracker.uav.tracker.UavTracker``, the blobs' targets 1-4 as four UAVs), its events/s and
the automatic blobs it spawned.

    python benchmarks/track.py                # speed table
    python benchmarks/track.py --uav-options fragment_min_speed_px_s=0   # UAV rows with other options
    python benchmarks/track.py --gate-sweep   # IoU/Pd vs support_gate on synthetic drone scenes (dataset.synth)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc

import numpy as np
from numba import njit

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from tracker.blobs import BlobTracker  # noqa: E402
from tracker.params import BlobParams  # noqa: E402
from tracker.uav.options import UavOptions  # noqa: E402
from tracker.uav.state import is_auto_id  # noqa: E402
from tracker.uav.tracker import UavTracker  # noqa: E402
from tracker.testing import GaussBlob, blob_scene, event_iou, seeds_from_parts  # noqa: E402

W, H = 1280, 720
CHUNK = 1 << 16


@njit(cache=True, nogil=True)
def _read_floor(x, y, t, p):
    acc = 0
    for k in range(t.shape[0]):
        acc += x[k] + y[k] + t[k] + p[k]
    return acc


def _scene(k: int, duration_s: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    blobs = []
    for i in range(k):
        x0, y0 = rng.uniform(100, W - 100), rng.uniform(100, H - 100)
        ang = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(20, 60)  # slow enough to stay in view for the whole run
        blobs.append(GaussBlob(x0=x0, y0=y0, vx=speed * np.cos(ang), vy=speed * np.sin(ang), s1=3.0, s2=2.0,
                               theta=ang, rate=5000.0, target=1 + i % 4))
    noise = max(0.0, 1e6 - 5000.0 * k)
    ev, src = blob_scene(blobs, width=W, height=H, duration_us=int(duration_s * 1e6), noise_rate=noise, seed=seed)
    return ev, src, blobs


def _propagate(ev, blobs, uav=False, uav_options=None):
    if uav:
        opts = {t: UavOptions(**(uav_options or {})) for t in (1, 2, 3, 4)}
        trk = UavTracker(width=W, height=H, params=BlobParams(), capacity=max(1, len(blobs)), uavs=opts)
    else:
        trk = BlobTracker(width=W, height=H, params=BlobParams(), capacity=max(1, len(blobs)))
    for i, b in enumerate(blobs):
        trk.seed(blob_id=i + 1, target=b.target, t_us=0, x=b.x0, y=b.y0, l1=3.0, l2=3.0)
    tracemalloc.start()
    t0 = time.process_time()
    n_upd = 0
    n_auto = 0
    for s in range(0, ev.size, CHUNK):
        r = trk.step(ev.slice(s, s + CHUNK))
        n_upd += int(np.count_nonzero(r.assign >= 0))
        n_auto += int(np.count_nonzero(is_auto_id(r.assign)))
    trk.n_auto_events = n_auto
    dt = time.process_time() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return dt, peak, n_upd, trk


def speed(duration_s: float, repeats: int, uav_options: dict | None = None) -> None:
    warm, _, wb = _scene(4, 0.05)
    _propagate(warm, wb)
    _propagate(warm, wb, uav=True, uav_options=uav_options)
    _read_floor(warm.x, warm.y, warm.t, warm.p)
    print(f"scene {W}x{H}, ~1e6 ev/s, {duration_s:g} s, chunks of {CHUNK} events, one core, best of {repeats}"
          + (f"; UAV options {uav_options}" if uav_options else ""))
    print(f"{'blobs':>6} {'events':>9} {'Mev/s':>8} {'ns/ev':>7} {'updates':>8} {'peak MiB':>9} "
          f"{'floor Mev/s':>12} {'0-blob Mev/s':>13} {'alive':>6} {'UAV Mev/s':>10} {'UAV peak':>9} "
          f"{'auto ev':>8} {'auto blobs':>10}")
    for k in (1, 4, 16, 64):
        ev, src, blobs = _scene(k, duration_s, seed=k)
        best = best_floor = best_zero = best_uav = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            _read_floor(ev.x, ev.y, ev.t, ev.p)
            best_floor = min(best_floor, time.process_time() - t0)
            dz, _, _, _ = _propagate(ev, [])
            best_zero = min(best_zero, dz)
            d, peak, n_upd, trk = _propagate(ev, blobs)
            best = min(best, d)
            du, peak_u, _, trk_u = _propagate(ev, blobs, uav=True, uav_options=uav_options)
            best_uav = min(best_uav, du)
        alive = len(trk.blobs()["blob_id"])
        n = ev.size
        print(f"{k:>6} {n:>9} {n / best / 1e6:>8.2f} {best / n * 1e9:>7.0f} {n_upd / n:>8.3f} "
              f"{peak / 2**20:>9.1f} {n / best_floor / 1e6:>12.0f} {n / best_zero / 1e6:>13.2f} {alive:>6} "
              f"{n / best_uav / 1e6:>10.2f} {peak_u / 2**20:>9.1f} {trk_u.n_auto_events:>8} "
              f"{int(trk_u.uav.n_spawned.sum()):>10}")


def gate_sweep(scene_seeds: list[int], gates: list[float], duration_s: float) -> None:
    import tempfile

    from dataset.eventfile import write_event_file
    from dataset.synth import generate_scene
    from tracker.label import replay_labels
    from tracker.project import project_from_json

    print("support_gate sweep on dataset.synth scenes (2 drones, one seed per visible blob at first appearance)")
    with tempfile.TemporaryDirectory() as d:
        for seed in scene_seeds:
            sc = generate_scene(seed=seed, duration_s=duration_s, drones=2)
            rec = os.path.join(d, f"s{seed}.h5")
            write_event_file(rec, sc.events, width=sc.width, height=sc.height)
            trs = seeds_from_parts(sc.tables["gt_parts"], width=sc.width, height=sc.height)
            row = []
            for g in gates:
                res = replay_labels(project_from_json({"recording": rec, "trackers": trs,
                                                       "params": {"support_gate": g}}))
                iou, pd = event_iou(res.label, sc.label)
                row.append(f"{g:g}: IoU {iou:.3f} Pd {pd:.3f}")
            print(f"scene seed {seed} ({sc.events.size} ev, {int(sc.label.sum())} drone ev, {len(trs)} seeds): "
                  + " | ".join(row))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=2.0, help="scene length, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gate-sweep", action="store_true")
    ap.add_argument("--scenes", default="1,2", help="synthetic scene seeds for --gate-sweep")
    ap.add_argument("--gates", default="4,6,9.21,11.83,13.82,18.4")
    ap.add_argument("--uav-options", default="", help="UavOptions of the UAV rows, e.g. fragment_min_speed_px_s=0")
    args = ap.parse_args()
    uav_options = {}
    for kv in filter(None, args.uav_options.split(",")):
        k, v = kv.split("=")
        uav_options[k] = type(getattr(UavOptions(), k))(float(v))
    if args.gate_sweep:
        gate_sweep([int(s) for s in args.scenes.split(",")], [float(g) for g in args.gates.split(",")],
                   args.duration)
    else:
        speed(args.duration, args.repeats, uav_options)


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
