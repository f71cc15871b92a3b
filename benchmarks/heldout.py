"""Accuracy on held-out scene families: old and new verifier weights, Tiny, the ablations and the baselines.

    python benchmarks/heldout.py [--old-weights OLD.npz] [--new-weights NEW.npz] [--split held-out|train]
                                 [--families F ...] [--seeds 9101] [--duration 2] [--drones 3]
                                 [--dir /tmp/esuav_heldout] [--json OUT.json]

For every held-out family (:data:`dataset.synth.families.HELD_OUT`; nothing was trained or tuned on them) and
seed (9001 and up: used for nothing else), a scene is simulated (``write_scene(family=...)``, reused when its
file exists), then these detectors run in this process on it through the same APIs as ``esuav detect`` and
``esuav bench`` (:func:`tracker.detector.api.detect_file`, :func:`eval.bench.frame_baseline.run_frame_baseline`):

* ``full`` and ``tiny`` with the old weights (when ``--old-weights`` is given) and with the new weights
  (``--new-weights``, default: the packaged ones), so both weights are judged in the same run on the same scenes;
* the ablations ``no-mcc``, ``no-mce`` (new weights) and ``no-mt`` (no verifier), as ``esuav bench`` names
  them ``asumot-no-*`` (docs/bench.md);
* the baselines of ``esuav bench``: ``blob`` (the blob-level tracker) and ``frame`` (event-frame CC + IoU).

``--sensor clean|noisy`` gives every scene that sensor instead of its family's (``esuav synth --sensor``; scene
files named ``FAMILY-SENSOR_...``): the same scenes with one factor changed, a probe of what the verifier leans
on (docs/detector.md, "Sensor randomisation: measured, not adopted").

``--split train`` runs the same on the training families (:data:`dataset.synth.families.TRAIN`) instead: with
validation seeds (docs/detector.md uses 300 and up) it is where thresholds and training choices are made, so
that the held-out families stay untouched.

Each prediction is evaluated with :func:`eval.bench.evaluate.evaluate_pair` (ASUMOT rows on ``label``, the
frame baseline on its default field, as ``esuav bench`` does). Per family and pooled over all held-out scenes
(counts summed, as ``esuav bench`` pools): Pd, Acc, event IoU, MOTA, IDF1 and identities per drone (distinct
UAV identities in the prediction's ``/tracks/uav_tracks`` over the true drones). Then the held-out targets
(Pd >= 0.9, Acc >= 0.85, IoU >= 0.6, MOTA >= 0.65, IDF1 >= 0.7, <= 1.5 identities per drone; full above every
ablation and baseline in MOTA) are checked on the pooled rows.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

# benchmarks/eval.py would shadow the ``eval`` package: keep this folder off sys.path, the repository on it
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

from dataset.synth.families import FAMILIES, HELD_OUT, TRAIN  # noqa: E402
from tracker.detector.config import config_changes  # noqa: E402

METRICS = ("pd", "acc", "iou", "mota", "idf1", "ids_per_drone")
TARGETS = {"pd": 0.9, "acc": 0.85, "iou": 0.6, "mota": 0.65, "idf1": 0.7}
ABLATIONS = ("no-mcc", "no-mce", "no-mt")
BASELINES = ("blob", "frame")


def variants(old: str | None, new: str | None) -> dict[str, tuple[str, dict, str | None]]:
    """name -> (kind, DetectorConfig switches, weights); without ``old`` no old-weight rows."""
    vs = {
        "full (old w)": ("asumot", {}, old),
        "full (new w)": ("asumot", {}, new),
        "tiny (old w)": ("asumot", {"tiny": True}, old),
        "tiny (new w)": ("asumot", {"tiny": True}, new),
        "no-mcc": ("asumot", {"use_mcc": False}, new),
        "no-mce": ("asumot", {"use_mce": False}, new),
        "no-mt": ("asumot", {"use_mt": False}, None),
        "blob": ("asumot", {"use_mcc": False, "use_mce": False, "use_mt": False}, None),
        "frame": ("frame", {}, None),
    }
    return vs if old is not None else {k: v for k, v in vs.items() if "old w" not in k}


def run_one(kind: str, switches: dict, weights: str | None, scene: str, pred: str) -> float:
    """Writes ``pred``; returns the detector's wall time, s."""
    t0 = time.perf_counter()
    if kind == "frame":
        from eval.bench.frame_baseline import FrameBaselineParams, run_frame_baseline

        run_frame_baseline(scene, pred, params=FrameBaselineParams())
    else:
        from tracker.detector.api import detect_file
        from tracker.detector.config import DetectorConfig

        detect_file(scene, pred, DetectorConfig(**switches), weights=weights)
    return time.perf_counter() - t0


def identities(scene: str, pred: str) -> tuple[int, int]:
    """(distinct UAV identities in the prediction, distinct true drones)."""
    from dataset.eventfile import EventFile

    with EventFile(scene) as ef:
        n_gt = int(np.unique(ef.tables["gt_drones"]["target"]).size)
    with EventFile(pred) as ef:
        tr = ef.tables.get("uav_tracks")
        n_id = int(np.unique(tr["target"]).size) if tr is not None else 0
    return n_id, n_gt


def pooled(rows: list[dict]) -> dict:
    from eval.bench.evaluate import pool_detection, pool_tracking

    det = pool_detection([r["detection"] for r in rows]).metrics()
    trk = pool_tracking([r["tracking"] for r in rows])
    n_id, n_gt = sum(r["ids"] for r in rows), sum(r["gt"] for r in rows)
    return {"pd": det["pd"], "acc": det["acc"], "iou": det["iou"], "mota": trk["mota"], "idf1": trk["idf1"],
            "ids_per_drone": n_id / n_gt if n_gt else math.nan}


def fmt(name: str, m: dict) -> str:
    return f"| {name} | " + " | ".join(f"{m[k]:.3f}" if k != "ids_per_drone" else f"{m[k]:.2f}" for k in METRICS) + " |"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old-weights", default=None, help="weights to compare against (.npz or .pt; default: none)")
    ap.add_argument("--new-weights", default=None, help="the new weights (default: the packaged ones)")
    ap.add_argument("--split", choices=("held-out", "train"), default="held-out",
                    help="the families to run (default: the held-out ones)")
    ap.add_argument("--families", nargs="+", default=None, choices=list(FAMILIES),
                    help="these families instead of the split's")
    ap.add_argument("--seeds", type=int, nargs="+", default=[9101])
    ap.add_argument("--sensor", choices=("clean", "noisy"), default=None,
                    help="replace each family's sensor (esuav synth --sensor; a probe of what the verifier leans on)")
    ap.add_argument("--duration", type=float, default=2.0, help="scene length, s")
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--only", nargs="+", default=None, help="run only these variants (names as printed)")
    ap.add_argument("--dir", default="/tmp/esuav_heldout", help="where scenes and predictions go")
    ap.add_argument("--json", default=None, help="also write every number to this JSON file")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="DetectorConfig fields to change in every ASUMOT run, e.g. --set max_speed=3000")
    args = ap.parse_args()
    try:
        changes = config_changes(args.set)
    except ValueError as e:
        ap.error(str(e))
    if args.families is None:
        args.families = list(HELD_OUT if args.split == "held-out" else TRAIN)
    from dataset.synth.api import write_scene
    from eval.bench.evaluate import evaluate_pair

    os.makedirs(args.dir, exist_ok=True)
    vs = variants(args.old_weights, args.new_weights)
    if args.only:
        vs = {k: v for k, v in vs.items() if k in args.only}
    rows: dict[str, list[dict]] = {v: [] for v in vs}
    per_family: dict[str, dict[str, list[dict]]] = {}
    for fam in args.families:
        per_family[fam] = {v: [] for v in vs}
        for seed in args.seeds:
            stem = fam if args.sensor is None else f"{fam}-{args.sensor}"
            scene = os.path.join(args.dir, f"{stem}_{seed}_{args.duration:g}s_{args.drones}d.h5")
            if not os.path.exists(scene):
                s = write_scene(scene, seed=seed, duration_s=args.duration, drones=args.drones, family=fam,
                                sensor_name=args.sensor)
                print(f"{fam} seed {seed}: {s['events']} events ({s['rate_ev_per_s'] / 1e6:.2f} Mev/s), "
                      f"{s['labelled']} on drones of {[d['span_px'] for d in s['drones']]} px", flush=True)
            for name, (kind, sw, w) in vs.items():
                slug = name.replace(" ", "_").replace("(", "").replace(")", "")
                pred = os.path.join(args.dir, f"pred_{stem}_{seed}_{slug}.h5")
                secs = run_one(kind, {**sw, **changes} if kind == "asumot" else sw, w, scene, pred)
                ev = evaluate_pair(scene, pred, **({"field": "label"} if kind == "asumot" else {}))
                n_id, n_gt = identities(scene, pred)
                r = {"family": fam, "seed": seed, "detection": ev["detection"], "tracking": ev["tracking"],
                     "ids": n_id, "gt": n_gt, "seconds": secs}
                rows[name].append(r)
                per_family[fam][name].append(r)
                print(f"  {fam} {seed} {name}: " + ", ".join(f"{k} {v:.3f}" for k, v in pooled([r]).items())
                      + f" ({secs:.1f} s)", flush=True)
    head = "| variant | " + " | ".join(METRICS) + " |\n|---|" + "---|" * len(METRICS)
    out = {"families": args.families, "seeds": args.seeds, "duration_s": args.duration, "per_family": {},
           "pooled": {}}
    for fam, by in per_family.items():
        print(f"\n{fam} (seeds {', '.join(map(str, args.seeds))}):\n\n{head}")
        out["per_family"][fam] = {}
        for name, rs in by.items():
            m = pooled(rs)
            out["per_family"][fam][name] = m
            print(fmt(name, m))
    print(f"\nPooled over {', '.join(args.families)}:\n\n{head}")
    for name, rs in rows.items():
        out["pooled"][name] = pooled(rs)
        print(fmt(name, out["pooled"][name]))
    full = out["pooled"].get("full (new w)")
    if full is not None:
        print("\nTargets (pooled, full model with the new weights):")
        for k, v in TARGETS.items():
            print(f"  {k} >= {v}: {full[k]:.3f} {'met' if full[k] >= v else 'NOT met'}")
        print(f"  ids per drone <= 1.5: {full['ids_per_drone']:.2f} "
              f"{'met' if full['ids_per_drone'] <= 1.5 else 'NOT met'}")
        for other in (*ABLATIONS, *BASELINES):
            if other in out["pooled"]:
                mo = out["pooled"][other]["mota"]
                print(f"  MOTA full {full['mota']:.3f} > {other} {mo:.3f}: {'met' if full['mota'] > mo else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({**out, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
