"""ASUMOT ablation on synthetic scenes whose seeds were never used for training or tuning.

    python benchmarks/ablation.py [--seeds 101 102 103 104] [--duration 4] [--drones 3] [--dir /tmp/esuav_ablation]
                                  [--variants full tiny no-mcc no-mce no-mt] [--weights W.pt]

For every seed: ``esuav synth`` (default event rate, reused when the file exists), then for every variant
``esuav detect SCENE --out PRED [--no-mcc|--no-mce|--no-mt|--tiny]`` and
``esuav eval SCENE PRED --field label --json`` (each in its own subprocess, exactly the commands a user runs).
Prints a markdown table per scene and variant: Pd, IoU, Acc, Fa, MOTA, IDF1 from ``esuav eval``; ``ids``, the
number of distinct UAV identities in the prediction's ``/tracks/uav_tracks`` against the true drones (``gt``);
``dup``, the (frame, drone) pairs of the ground truth with more than one UAV track within 25 px of the drone
(each extra track counted), per 100 ground-truth (frame, drone) pairs. Then the mean over scenes per variant.

Seeds 0-2 trained the verifier weights, 10-13 were used for tuning the defaults (docs/detector.md); the
defaults here (101-104) were used for neither.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

VARIANTS = {"full": [], "tiny": ["--tiny"], "no-mcc": ["--no-mcc"], "no-mce": ["--no-mce"], "no-mt": ["--no-mt"]}
METRICS = ("pd", "iou", "acc", "fa", "mota", "idf1")
DUP_GATE_PX = 25.0


def esuav(*args: str) -> str:
    """Runs ``esuav ARGS`` (as ``python -m dataset.cli``) and returns its stdout; exits on failure."""
    cmd = [sys.executable, "-m", "dataset.cli", *args]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode:
        sys.exit(f"failed: esuav {' '.join(args)}\n{out.stderr}")
    return out.stdout


def duplicates(tracks: dict, gt: dict, gate: float = DUP_GATE_PX) -> tuple[int, int]:
    """(extra UAV tracks within ``gate`` px of a drone, summed over frames and drones; GT (frame, drone) pairs).

    A prediction row at frame time t is compared with the ground-truth rows at t rounded down to the ms (the
    ground truth is sampled every 1 ms)."""
    dup = pairs = 0
    g_t = gt["t_us"].astype(np.int64)
    for t in np.unique(tracks["t_us"]):
        g = g_t == (int(t) // 1000) * 1000
        m = tracks["t_us"] == t
        for cx, cy in zip(gt["cx"][g], gt["cy"][g]):
            pairs += 1
            near = np.hypot(tracks["cx"][m] - cx, tracks["cy"][m] - cy) < gate
            dup += max(0, int(near.sum()) - 1)
    return dup, pairs


def track_stats(scene: str, pred: str) -> dict:
    from dataset.eventfile import EventFile

    with EventFile(scene) as ef:
        gt = ef.tables["gt_drones"]
    with EventFile(pred) as ef:
        tr = ef.tables.get("uav_tracks", {"t_us": np.zeros(0), "target": np.zeros(0), "cx": np.zeros(0),
                                          "cy": np.zeros(0)})
    dup, pairs = duplicates(tr, gt)
    return {"ids": int(np.unique(tr["target"]).size), "gt": int(np.unique(gt["target"]).size),
            "dup": 100.0 * dup / max(1, pairs)}


def fmt_row(name: str, r: dict) -> str:
    cells = [f"{r[k]:.3f}" if k != "fa" else f"{r[k]:.2e}" for k in METRICS]
    return f"| {name} | " + " | ".join(cells) + f" | {r['ids']:.2f} / {r['gt']:.0f} | {r['dup']:.2f} |"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[101, 102, 103, 104])
    ap.add_argument("--duration", type=float, default=4.0, help="scene length, s")
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_ablation", help="where scenes and predictions go")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--weights", default=None, help="verifier weights (default: the packaged ones)")
    ap.add_argument("--json", default=None, help="also write every number to this JSON file")
    args = ap.parse_args()
    os.makedirs(args.dir, exist_ok=True)
    rows: dict[str, list[dict]] = {v: [] for v in args.variants}
    print("| scene | variant | " + " | ".join(METRICS) + " | ids / gt | dup % |")
    print("|---|---|" + "---|" * (len(METRICS) + 2))
    for seed in args.seeds:
        scene = os.path.join(args.dir, f"synth_{seed}_{args.duration:g}s_{args.drones}d.h5")
        if not os.path.exists(scene):
            esuav("synth", "--out", scene, "--seed", str(seed), "--duration", str(args.duration),
                  "--drones", str(args.drones))
        for v in args.variants:
            pred = os.path.join(args.dir, f"pred_{seed}_{v}.h5")
            extra = ["--weights", args.weights] if args.weights else []
            esuav("detect", scene, "--out", pred, *VARIANTS[v], *extra)
            m = json.loads(esuav("eval", scene, pred, "--field", "label", "--json"))
            r = {k: float(m[k]) if m.get(k) is not None else float("nan") for k in METRICS}
            r.update(track_stats(scene, pred))
            r["seed"] = seed
            rows[v].append(r)
            print(f"| {seed} |" + fmt_row(v, r)[1:], flush=True)
    print()
    print(f"Mean over seeds {', '.join(map(str, args.seeds))} ({args.duration:g} s, {args.drones} drones):")
    print()
    print("| variant | " + " | ".join(METRICS) + " | ids / gt | dup % |")
    print("|---|" + "---|" * (len(METRICS) + 2))
    means = {}
    for v, rs in rows.items():
        means[v] = {k: float(np.mean([r[k] for r in rs])) for k in (*METRICS, "ids", "gt", "dup")}
        print(fmt_row(v, means[v]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "means": means}, f, indent=1)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
