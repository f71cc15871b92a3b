"""``esuav bench DATASET_DIR --out RESULTS_DIR [--detectors ...] [--workers N]``."""

from __future__ import annotations

import sys

from dataset.errors import EsuavError


def register(sub) -> None:
    from eval.bench.detectors import BUILTIN, DEFAULT_DETECTORS
    from eval.bench.engines import ENGINES

    p = sub.add_parser("bench", help="detectors x sequences -> the paper's tables (markdown, CSV, JSON)")
    p.add_argument("dataset", metavar="DATASET_DIR", help="dataset folder: <sequence>/labels.h5 ...")
    p.add_argument("--out", required=True, metavar="RESULTS_DIR", help="results folder (resumes what is there)")
    p.add_argument("--detectors", nargs="+", default=None, metavar="NAME",
                   help=f"detectors to run: {', '.join(BUILTIN)} or external:NAME=PATH "
                        f"(default: {' '.join(DEFAULT_DETECTORS)}; ASUMOT rows need the detector)")
    p.add_argument("--workers", type=int, default=1, help="parallel jobs (default 1)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local process pool, or a Ray / Dask cluster when installed")
    p.add_argument("--sequences", nargs="+", default=None, metavar="SEQ", help="only these sequences")
    p.add_argument("--no-keep-predictions", action="store_true", help="delete each .pred.h5 once evaluated")
    p.add_argument("--threshold", type=float, default=None, help="score threshold of a positive event (0.9)")
    p.add_argument("--field", choices=["auto", "score", "label"], default=None,
                   help="prediction array to evaluate (default: label for ASUMOT rows, auto for the others)")
    p.add_argument("--bin-ms", type=float, default=None, help="Pd / Fa time bin, ms (50)")
    p.add_argument("--fa", default=None, help="Fa variant: evuav, evuav-official, event-rate")
    p.set_defaults(handler=cmd_bench)


def cmd_bench(args) -> int:
    from eval.bench.runner import _print, run_bench

    from dataset import options

    options.number(args.threshold, "--threshold")
    options.number(args.bin_ms, "--bin-ms", positive=True)
    options.count(args.workers, "--workers")
    ev = {}
    if args.threshold is not None:
        ev["threshold"] = args.threshold
    if args.field is not None:
        ev["field"] = args.field
    if args.bin_ms is not None:
        if args.bin_ms <= 0:
            raise EsuavError("--bin-ms must be positive")
        ev["bin_us"] = int(round(args.bin_ms * 1000))
    if args.fa is not None:
        from eval.fa import check_variant

        ev["fa"] = check_variant(args.fa)
    res = run_bench(args.dataset, args.out, detectors=args.detectors, workers=args.workers, engine=args.engine,
                    eval_options=ev, keep_predictions=not args.no_keep_predictions, sequences=args.sequences,
                    on_result=_print)
    for name in res.skipped:
        print(f"skipped {name}: the ASUMOT detector is not installed", file=sys.stderr)
    from eval.bench import tables as T

    for name in ("detection", "tracking", "ablation", "speed"):
        t = res.tables[name]
        if t.rows:
            print(T.to_markdown(t))
    n_err = sum(1 for r in res.results if r.get("status") != "ok")
    print(f"{len(res.results)} jobs ({res.resumed} resumed, {n_err} failed); tables in {args.out}/tables/")
    return 1 if n_err else 0
