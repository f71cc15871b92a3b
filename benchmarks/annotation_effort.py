"""Annotation effort with and without UAV-level propagation: a simulated careful annotator (``annotator.effort``,
the policy in its docstring) on synthetic scenes with ground truth (``dataset.synth``), both modes in one run.

Scenes: 1280x720, ``--duration`` s (default 10), ``--drones`` drones, clutter on. Two kinds:

* ``capped``: drone flight speeds uniform in 40-1500 px/s (image speed never above 1,500 px/s);
* ``dash``: the same, and a quarter of the flights between waypoints are dashes at 2,000-20,000 px/s
  (log-uniform).

Parameters were tuned on the ``--set tune`` seeds; the figures to report are those of the ``--set report`` seeds
and of the ``--set fresh`` seeds (a second held-out set), used for nothing else. Scenes are generated once and cached (``--cache``).

    python benchmarks/annotation_effort.py                 # report seeds
    python benchmarks/annotation_effort.py --set tune      # tuning seeds

Prints per scene and pooled: corrections per visible drone-second, final event IoU, Pd, per-event false
positive rate, clicks, rounds, for plain blob trackers and the UAV layer, and the replay time of each.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from dataset.events import Events  # noqa: E402
from annotator.effort import EffortPolicy, SimulatedAnnotator  # noqa: E402
from tracker.params import BlobParams  # noqa: E402
from tracker.uav.options import UavOptions  # noqa: E402
from tracker.uav.tracker import make_tracker  # noqa: E402

KINDS = {
    "capped": {"drone_speed_px_s": (40.0, 1500.0), "dash_prob": 0.0},
    "dash": {"drone_speed_px_s": (40.0, 1500.0), "dash_prob": 0.25, "dash_speed_px_s": (2000.0, 20000.0)},
}
SETS = {"tune": [("capped", 11), ("capped", 12), ("dash", 21), ("dash", 22)],
        "report": [("capped", 31), ("capped", 32), ("capped", 33), ("dash", 41), ("dash", 42), ("dash", 43)],
        "fresh": [("capped", 51), ("capped", 52), ("capped", 53), ("dash", 61), ("dash", 62), ("dash", 63)]}


def scene(kind: str, seed: int, duration_s: float, drones: int, cache: str):
    os.makedirs(cache, exist_ok=True)
    path = os.path.join(cache, f"effort-{kind}-{seed}-{duration_s:g}s-{drones}d.npz")
    if not os.path.exists(path):
        from dataset.synth import generate_scene

        sc = generate_scene(seed=seed, duration_s=duration_s, drones=drones, **KINDS[kind])
        g = sc.tables["gt_drones"]
        tmp = path + ".tmp.npz"
        np.savez(tmp, x=sc.events.x, y=sc.events.y, t=sc.events.t, p=sc.events.p, target=sc.target,
                 **{f"gd_{k}": v for k, v in g.items()}, wh=np.array([sc.width, sc.height]))
        os.replace(tmp, path)
    z = np.load(path)
    ev = Events(z["x"], z["y"], z["t"], z["p"])
    gd = {k[3:]: z[k] for k in z.files if k.startswith("gd_")}
    w, h = (int(v) for v in z["wh"])
    return ev, z["target"], gd, w, h


def run_mode(ev, gt, gd, w, h, mode: str, policy: EffortPolicy, rng_seed: int, overrides: dict | None = None):
    prm = BlobParams()
    drones = [int(d) for d in np.unique(gt[gt > 0])]
    uavs = {d: UavOptions(enabled=(mode == "uav"), **(overrides or {})) for d in drones}

    def make(direction: int):
        return make_tracker(width=w, height=h, params=prm, direction=direction, uavs=uavs)

    t0 = time.perf_counter()
    res = SimulatedAnnotator(ev, gt, gd, width=w, height=h, make_tracker=make, policy=policy,
                             rng_seed=rng_seed).run()
    return res, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", choices=sorted(SETS), default="report")
    ap.add_argument("--scenes", help="kind:seed,... instead of a set (e.g. dash:21,capped:11)")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--drones", type=int, default=2)
    ap.add_argument("--modes", default="plain,uav")
    ap.add_argument("--cache", default=os.path.join(os.environ.get("ESUAV_CACHE", os.path.expanduser("~/.cache/esuav")),
                                                    "effort"))
    ap.add_argument("-v", "--verbose", action="store_true", help="print every click")
    ap.add_argument("--uav-options", default="", help="UavOptions overrides for tuning, e.g. gate_px=16,max_blobs=4")
    args = ap.parse_args()
    scenes = ([(k, int(s)) for k, s in (p.split(":") for p in args.scenes.split(","))] if args.scenes
              else SETS[args.set])
    modes = args.modes.split(",")
    overrides = {}
    for kv in filter(None, args.uav_options.split(",")):
        k, v = kv.split("=")
        overrides[k] = type(getattr(UavOptions(), k))(float(v)) if k != "enabled" else v == "true"
    policy = EffortPolicy()
    print(f"simulated annotator (annotator.effort), {args.duration:g} s scenes, {args.drones} drones, 1280x720, "
          f"set {args.scenes or args.set}" + (f", UAV options {overrides}" if overrides else ""))
    print(f"{'scene':>12} {'mode':>6} {'drone-s':>8} {'corr':>5} {'corr/s':>7} {'IoU':>6} {'Pd':>6} "
          f"{'FP rate':>9} {'rounds':>6} {'time s':>7}  clicks by kind")
    keys = ("corrections", "visible_s", "inter", "union", "n_gt", "n_fp", "n_neg")
    pooled = {m: {k: dict.fromkeys(keys, 0) for k in KINDS} for m in modes}
    for kind, seed in scenes:
        ev, gt, gd, w, h = scene(kind, seed, args.duration, args.drones, args.cache)
        for mode in modes:
            res, dt = run_mode(ev, gt, gd, w, h, mode, policy, rng_seed=seed, overrides=overrides)
            kinds = {}
            for c in res.clicks:
                kinds[c.kind] = kinds.get(c.kind, 0) + 1
            print(f"{kind + ':' + str(seed):>12} {mode:>6} {res.visible_s:>8.2f} {res.corrections:>5} "
                  f"{res.per_drone_second:>7.3f} {res.iou:>6.3f} {res.pd:>6.3f} {res.fp_rate:>9.2e} "
                  f"{res.rounds:>6} {dt:>7.1f}  {kinds}", flush=True)
            if args.verbose:
                for c in res.clicks:
                    print(f"      drone {c.drone} {c.kind:>6} at {c.t_us / 1e3:9.1f} ms"
                          + (f" ({c.x:.0f}, {c.y:.0f})" if c.x is not None else ""))
            for key in keys:
                pooled[mode][kind][key] += getattr(res, key)
    print("pooled (sums over the scenes of a kind):")
    for mode in modes:
        for kind in KINDS:
            q = pooled[mode][kind]
            if q["visible_s"] == 0:
                continue
            print(f"{kind:>12} {mode:>6} {q['visible_s']:>8.2f} {q['corrections']:>5} "
                  f"{q['corrections'] / q['visible_s']:>7.3f} {q['inter'] / max(q['union'], 1):>6.3f} "
                  f"{q['inter'] / max(q['n_gt'], 1):>6.3f} {q['n_fp'] / max(q['n_neg'], 1):>9.2e}")


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
