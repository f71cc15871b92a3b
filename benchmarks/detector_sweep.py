"""One-factor sweep of DetectorConfig values on validation scenes of the training families.

    python benchmarks/detector_sweep.py --scenes DIR/*.h5 --set FIELD=V1,V2,... [--set ...] [--weights W.npz]
                                        [--base FIELD=V ...] [--tiny] [--json OUT.json]

Each value of each ``--set`` field is run alone (the other fields at their defaults, or at ``--base``'s values) on every scene with
:func:`tracker.detector.api.detect_file` and evaluated with :func:`eval.bench.evaluate.evaluate_pair` on the
``label`` field; rows are pooled over the scenes as ``benchmarks/heldout.py`` pools them (Pd, Acc, event IoU,
MOTA, IDF1, UAV identities per true drone). The defaults' row comes first. docs/detector.md ("Where the
held-out accuracy goes") runs it on the validation seed 300 of the training families only: thresholds are
chosen here, never on the held-out families.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def _value(s: str):
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(s.lower(), s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="+", required=True)
    ap.add_argument("--set", action="append", default=[], help="FIELD=V1,V2,...")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--base", nargs="+", default=[], help="FIELD=V: the values every run starts from")
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--out-dir", default=None, help="keep the predictions here (default: a temporary folder)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from eval.bench.evaluate import evaluate_pair
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig

    sys.path.insert(0, _HERE)
    from heldout import METRICS, fmt, identities, pooled  # noqa: E402

    runs: list[tuple[str, dict]] = [("defaults" + (" + " + " ".join(args.base) if args.base else ""), {})]
    for s in args.set:
        k, vs = s.split("=", 1)
        runs += [(f"{k}={v}", {k: _value(v)}) for v in vs.split(",")]
    tmp = None
    if args.out_dir is None:   # one folder per run: two sweeps at once must not overwrite each other's files
        tmp = tempfile.TemporaryDirectory(prefix="esuav_sweep_")
        args.out_dir = tmp.name
    os.makedirs(args.out_dir, exist_ok=True)
    base = {"tiny": True} if args.tiny else {}
    base.update({b.split("=", 1)[0]: _value(b.split("=", 1)[1]) for b in args.base})
    out = {}
    print("| run | " + " | ".join(METRICS) + " |\n|---|" + "---|" * len(METRICS), flush=True)
    for name, ch in runs:
        cfg = DetectorConfig(**base).replace(**ch)
        rows = []
        for sc in args.scenes:
            slug = name.replace(" ", "").replace("+", "_").replace("=", "-")
            pred = os.path.join(args.out_dir, f"pred_{slug}_" + os.path.basename(sc))
            detect_file(sc, pred, cfg, weights=args.weights)
            ev = evaluate_pair(sc, pred, field="label")
            n_id, n_gt = identities(sc, pred)
            rows.append({"detection": ev["detection"], "tracking": ev["tracking"], "ids": n_id, "gt": n_gt})
        out[name] = pooled(rows)
        print(fmt(name, out[name]), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
