"""Handlers of ``esuav dataset build DIR``, ``dataset check DIR`` and ``dataset label DIR`` (arguments:
dataset/cli_parser.py)."""

from __future__ import annotations

import sys

from dataset.errors import EXIT_OK, EXIT_PROBLEMS, EsuavError


def _progress(r) -> None:
    if sys.stderr.isatty():
        print(f"  {r.seq.name}: {len(r.problems)} problem(s)", file=sys.stderr)


def cmd_build(args) -> int:
    from dataset.build import build_dataset

    from dataset import options

    options.number(args.size_window_ms, "--size-window-ms", positive=True)
    if args.size_window_ms <= 0 or args.size_min_events <= 0:
        raise EsuavError("--size-window-ms and --size-min-events must be positive")
    res = build_dataset(args.dir, out=args.out, plots=not args.no_plots,
                        window_us=int(round(args.size_window_ms * 1000)), min_events=args.size_min_events,
                        title=args.title, on_sequence=_progress)
    m, s = res.manifest, res.statistics
    share = "n/a" if s["share_under_32x32"] is None else f"{100 * s['share_under_32x32']:.1f}%"
    print(f"{m['n_sequences']} sequences, {m['n_events']} events, {m['n_labelled']} labelled, "
          f"{m['duration_s']:.3f} s; targets under 32x32 px: {share}")
    for p in res.written:
        print(f"wrote {p}")
    for p in res.problems:
        print(p)
    if res.problems:
        print(f"{len(res.problems)} problem(s)", file=sys.stderr)
        return EXIT_PROBLEMS
    return EXIT_OK


def cmd_check(args) -> int:
    from dataset.build import check_dataset

    probs = check_dataset(args.dir, use_manifest=not args.no_manifest)
    for p in probs:
        print(p)
    if probs:
        print(f"{len(probs)} problem(s)", file=sys.stderr)
        return EXIT_PROBLEMS
    print("ok: no problem found")
    return EXIT_OK


# -- esuav dataset label ------------------------------------------------------------------------------------
def cmd_label(args) -> int:
    from eval.bench.engines import map_jobs
    from tracker.label_dataset import label_job, plan

    if args.workers < 1:
        raise EsuavError(f"--workers must be at least 1, got {args.workers}")
    jobs, skipped = plan(args.dir, force=args.force, sequences=args.sequences)

    def show(r: dict) -> None:
        if r.get("status") == "ok":
            print(f"{r['sequence']}: {r['n_events']} events, {r['n_labelled']} labelled, {r['n_uavs']} UAV(s) "
                  f"-> {r['out']} ({r['seconds']:.1f} s)", flush=True)
        else:
            print(f"{r['sequence']}: {r['status']}", flush=True)

    for r in skipped:
        show(r)
    done = map_jobs(label_job, jobs, engine=args.engine, workers=args.workers, on_result=show)
    bad = [r for r in done + skipped if r["status"].startswith("error")]
    n_ok = sum(1 for r in done if r["status"] == "ok")
    n_up = sum(1 for r in skipped if r["status"] == "up to date")
    print(f"{n_ok} replayed, {n_up} up to date, {len(bad)} failed", file=sys.stderr)
    return EXIT_PROBLEMS if bad else EXIT_OK
