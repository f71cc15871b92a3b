"""UAV identities per true drone, with and without re-identification, on synthetic scenes.

    python benchmarks/identities.py [--seeds 10 11 12 13] [--duration 4] [--drones 3] [--dir /tmp/esuav_ids]
                                    [--configs off:reid_us=0 on] [--synth dash_prob=0.3 ...]

For every seed: ``dataset.synth.write_scene`` (reused when the file exists), then for every configuration
(``NAME[:FIELD=VALUE,...]``, fields of ``DetectorConfig``; ``on`` alone is the defaults) ``detect_file`` and
``eval.evaluate_pair(..., field="label")`` in this process (what ``esuav detect`` and ``esuav eval --field
label`` do). Prints per scene and configuration Pd, Acc, IoU, MOTA, IDF1, ``ids/drone`` (``ids_per_gt`` of
the evaluator: for each true drone matched at least once, the distinct predicted identities matched to it
over its life, averaged), its maximum, ``ids`` / ``gt`` (distinct identities in ``/tracks/uav_tracks`` /
true drones), then the mean over scenes; ``--json`` writes every number.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

# benchmarks/eval.py would shadow the project's eval package
sys.path[:] = [q for q in sys.path if os.path.abspath(q or ".") != os.path.dirname(os.path.abspath(__file__))]

METRICS = ("pd", "acc", "iou", "mota", "idf1", "ids_per_gt")


def parse_value(v: str):
    for f in (int, float):
        try:
            return f(v)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(v.lower(), v)


def parse_config(spec: str) -> tuple[str, dict]:
    name, _, rest = spec.partition(":")
    kv = dict(item.split("=", 1) for item in rest.split(",") if item)
    return name, {k: parse_value(v) for k, v in kv.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12, 13])
    ap.add_argument("--duration", type=float, default=4.0, help="scene length, s")
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_ids")
    ap.add_argument("--configs", nargs="+", default=["off:reid_us=0", "on"])
    ap.add_argument("--synth", nargs="*", default=[], help="extra write_scene keywords KEY=VALUE or KEY=A,B")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from dataset.eventfile import EventFile
    from dataset.synth import write_scene
    from eval import evaluate_pair
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig

    synth_kw = {}
    for item in args.synth:  # KEY=VALUE or KEY=A,B (a tuple)
        k, _, v = item.partition("=")
        vals = [parse_value(x) for x in v.split(",")]
        synth_kw[k] = tuple(vals) if len(vals) > 1 else vals[0]
    tag = "".join(f"_{k}{v}" for k, v in sorted(synth_kw.items())).replace(" ", "").replace(",", "-")
    configs = [parse_config(c) for c in args.configs]
    os.makedirs(args.dir, exist_ok=True)
    rows: dict[str, list[dict]] = {n: [] for n, _ in configs}
    head = "| " + " | ".join(METRICS) + " | max | ids / gt |"
    print("| scene | config " + head)
    print("|---|---|" + "---|" * (len(METRICS) + 2))
    for seed in args.seeds:
        scene = os.path.join(args.dir, f"synth_{seed}_{args.duration:g}s_{args.drones}d{tag}.h5")
        if not os.path.exists(scene):
            write_scene(scene, seed=seed, duration_s=args.duration, drones=args.drones, **synth_kw)
        for name, kw in configs:
            pred = os.path.join(args.dir, f"pred_{seed}{tag}_{name}.h5")
            detect_file(scene, pred, DetectorConfig(**kw))
            m = evaluate_pair(scene, pred, field="label").metrics
            with EventFile(pred) as ef:
                tr = ef.tables.get("uav_tracks", {"target": np.zeros(0)})
            r = {k: float(m[k]) if m.get(k) is not None else float("nan") for k in METRICS}
            r.update(max=int(m["ids_per_gt_max"]), ids=int(np.unique(tr["target"]).size),
                     gt=int(m["gt_objects"]), seed=seed)
            rows[name].append(r)
            print(f"| {seed} | {name} | " + " | ".join(f"{r[k]:.3f}" for k in METRICS)
                  + f" | {r['max']} | {r['ids']} / {r['gt']} |", flush=True)
    print()
    print(f"Mean over seeds {', '.join(map(str, args.seeds))} ({args.duration:g} s, {args.drones} drones"
          + (f", {synth_kw}" if synth_kw else "") + "):")
    print()
    print("| config " + head)
    print("|---|" + "---|" * (len(METRICS) + 2))
    means = {}
    for name, rs in rows.items():
        means[name] = {k: float(np.nanmean([r[k] for r in rs])) for k in (*METRICS, "max", "ids", "gt")}
        mm = means[name]
        print(f"| {name} | " + " | ".join(f"{mm[k]:.3f}" for k in METRICS)
              + f" | {mm['max']:.2f} | {mm['ids']:.2f} / {mm['gt']:.0f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "means": means, "configs": dict(configs), "synth": synth_kw}, f, indent=1)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
