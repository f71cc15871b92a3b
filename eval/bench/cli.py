"""Handler of ``esuav bench DATASET_DIR --out RESULTS_DIR [--detectors ...] [--workers N]`` (arguments:
eval/bench/cli_parser.py)."""

from __future__ import annotations

import sys

from dataset.errors import EsuavError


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
