"""Every MCE evaluation that falls on one true drone of a scene: when, whether it triggered, and what it saw.

    python benchmarks/drone_evaluations.py SCENE.h5 DRONE [--tiny] [--set FIELD=VALUE ...]

The scene runs through :class:`tracker.detector.pipeline.Detector` (defaults, or ``--set`` changes) in 1 ms
slices. Each evaluation whose event lies in the drone's ground-truth box padded by 4 px (``tracks/gt_drones``, as
``benchmarks/drone_latency.py`` matches) is printed: ms after the drone's first event, the trigger, the
compactness kappa_k, the active SAE pixels of the patch, C_k and |K_k| (NaN / 0 where not computed). First, the
drone's events per second: median and range over the 50 ms bins from its first event to its first blob (the
first evaluation that triggered on it), or to its last event.
"""

from __future__ import annotations

import os
import sys

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [_HERE, os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def main() -> int:
    from drone_latency import drone_boxes, feed_ms, in_drone_box, parse_scene_args

    from dataset.eventfile import EventFile
    from tracker.detector.pipeline import Detector

    args, cfg = parse_scene_args(__doc__)   # positional: the scene and the drone
    if len(args.scenes) != 2 or not args.scenes[1].isdigit():
        print("usage: drone_evaluations.py SCENE.h5 DRONE [--tiny] [--set FIELD=VALUE ...]", file=sys.stderr)
        return 2
    scene, want = args.scenes[0], int(args.scenes[1])
    with EventFile(scene) as ef:
        ev = ef.read()
        target = ef.read_labels("target")
        boxes = drone_boxes(ef.tables["gt_drones"])
        width, height = ef.info.width, ef.info.height
    if want not in boxes or not np.any(target == want):
        print(f"drone {want} has no events in {scene}", file=sys.stderr)
        return 2
    t_d = ev.t[target == want]
    t0 = int(t_d[0])
    det = Detector(width=width, height=height, config=cfg)
    evaluate = det.mce.evaluate
    rows: list[tuple] = []

    def on_drone(T, x, y, t_us, **kw):
        r = evaluate(T, x, y, t_us, **kw)
        if in_drone_box(*boxes[want], x, y, int(t_us))[0]:
            rows.append(((int(t_us) - t0) / 1000, r))
        return r

    det.mce.evaluate = on_drone
    feed_ms(det, ev)
    first = next((t for t, r in rows if r.trigger), None)
    t_end = t0 + first * 1000 if first is not None else int(t_d[-1])
    counts = np.bincount(((t_d[t_d <= t_end] - t0) // 50_000).astype(np.int64)) * 20.0
    print(f"drone {want}: {np.median(counts):.0f} events/s (range {counts.min():.0f}-{counts.max():.0f}) over the "
          f"{counts.size} bins of 50 ms before its first blob ({'none' if first is None else f'{first:.0f} ms'})")
    print(f"{'ms':>7} {'trigger':>7} {'kappa':>6} {'active':>6} {'C_k':>5} {'|K|':>4}")
    for t, r in rows:
        print(f"{t:7.0f} {str(r.trigger):>7} {r.compactness:6.3f} {r.n_active:6d} {r.consistency:5.2f} "
              f"{r.n_keypoints:4d}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
