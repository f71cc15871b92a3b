"""sha256 of the per-event outputs of ``UavTracker`` (the UAV layer on) on fixed scenes: the check that a change
of the chunk kernels leaves the UAV mode's results byte-identical (``benchmarks/label_digests.py`` checks the
``esuav label`` files).

Scenes: the speed scenes of ``benchmarks/track.py`` (1280x720, ~1e6 ev/s, K = 1, 4, 16, 64 blobs seeded at
t = 0, targets 1-4 as four UAVs, ``--duration`` s) in chunks of 65536 events, and the 16-blob one again in
chunks of 7919 events, and its first 200k events in chunks of 16 from a tracker started with one blob slot; the
``capped`` and ``dash`` synthetic drone scenes of ``benchmarks/annotation_effort.py`` (``dataset.synth``, seeds
11 and 21, 3 drones, clutter on) with one seed per visible part at its first appearance
(``tracker.testing.seeds_from_parts``), forward, and backward from the scene's end (the seeds then track from
their seed times back to the start). Per scene it prints the sha256 (16 hex digits) of ``assign``, ``label`` and
``target`` over all events, of the trajectory samples and of the UAV rows, and the
number of automatic blobs spawned. Compare two trees::

    PYTHONPATH=/path/to/tree_a python benchmarks/uav_digests.py > a.txt
    PYTHONPATH=/path/to/tree_b python benchmarks/uav_digests.py > b.txt
    diff a.txt b.txt
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # track.py, annotation_effort.py

from dataset.events import Events  # noqa: E402
from tracker.params import BlobParams  # noqa: E402
from tracker.testing import seeds_from_parts  # noqa: E402
from tracker.uav.options import UavOptions  # noqa: E402
from tracker.uav.tracker import UavTracker  # noqa: E402


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _run(trk: UavTracker, ev: Events, chunk: int) -> str:
    outs = [trk.step(ev.slice(s, s + chunk)) for s in range(0, ev.size, chunk)]
    a, lab, tg = (np.concatenate([o[i] for o in outs]) for i in range(3))
    smp = trk.samples()
    u = trk.uavs()
    return (f"assign {_digest(a)} label {_digest(lab)} target {_digest(tg)} "
            f"samples {_digest(*smp.values())} ({smp['t_us'].size}) "
            f"uavs {_digest(u['target'], u['x'], u['y'], u['vx'], u['vy'], u['n_alive'], u['n_spawned'])} "
            f"auto {int(u['n_spawned'].sum())} updated {int(np.count_nonzero(a >= 0))}")


def track_scenes(duration_s: float) -> None:
    import track

    for k, chunk, cap in ((1, 1 << 16, None), (4, 1 << 16, None), (16, 1 << 16, None), (64, 1 << 16, None),
                          (16, 7919, None), (16, 16, 1)):
        ev, _, blobs = track._scene(k, duration_s, seed=k)
        if chunk == 16:
            ev = ev.slice(0, 200_000)
        opts = {t: UavOptions() for t in (1, 2, 3, 4)}
        trk = UavTracker(width=track.W, height=track.H, params=BlobParams(), capacity=cap or len(blobs), uavs=opts)
        for i, b in enumerate(blobs):
            trk.seed(blob_id=i + 1, target=b.target, t_us=0, x=b.x0, y=b.y0, l1=3.0, l2=3.0)
        print(f"track K={k} chunk={chunk}: {_run(trk, ev, chunk)}", flush=True)


def synth_scenes(duration_s: float) -> None:
    import annotation_effort
    from dataset.synth import generate_scene

    for kind, seed in (("capped", 11), ("dash", 21)):
        sc = generate_scene(seed=seed, duration_s=duration_s, drones=3, **annotation_effort.KINDS[kind])
        ev = sc.events
        seeds = seeds_from_parts(sc.tables["gt_parts"], width=sc.width, height=sc.height)
        for d in (1, -1):
            trk = UavTracker(width=sc.width, height=sc.height, params=BlobParams(), direction=d, uavs={})
            for s in sorted(seeds, key=lambda s: s["seed"]["t_us"]):
                trk.seed(blob_id=s["id"], target=s["target"], t_us=s["seed"]["t_us"], x=s["seed"]["x"],
                         y=s["seed"]["y"], l1=s["l1"], l2=s["l2"])
            e = ev if d == 1 else ev.take(slice(None, None, -1))
            print(f"synth {kind} {seed} direction {d:+d} ({ev.size} ev, {len(seeds)} seeds): "
                  f"{_run(trk, e, 1 << 16)}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=1.0, help="length of the track.py scenes, s")
    ap.add_argument("--synth-duration", type=float, default=3.0, help="length of the synthetic drone scenes, s")
    args = ap.parse_args()
    track_scenes(args.duration)
    synth_scenes(args.synth_duration)


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
