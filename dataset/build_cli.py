"""``esuav dataset build DIR`` and ``esuav dataset check DIR``."""

from __future__ import annotations

import sys

from dataset.errors import EsuavError


def register(sub) -> None:
    p = sub.add_parser("dataset", help="build and check a dataset folder (manifest, statistics, card)")
    dsub = p.add_subparsers(dest="dataset_command", metavar="ACTION")
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])

    b = dsub.add_parser("build", help="manifest, statistics, PNG plots and a markdown card of DIR")
    b.add_argument("dir", help="dataset folder: DIR/<sequence>/labels.h5 [+ recording.*] [+ meta.json]")
    b.add_argument("--out", default=None, help="output folder (default: DIR itself)")
    b.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    b.add_argument("--size-window-ms", type=float, default=33.333, help="window of a target size sample, ms")
    b.add_argument("--size-min-events", type=int, default=3, help="fewest events for a size sample")
    b.add_argument("--title", default=None, help="title of the dataset card (default: the folder name)")
    b.set_defaults(handler=cmd_build)

    c = dsub.add_parser("check", help="labels aligned with recordings, time order, label/target consistency")
    c.add_argument("dir")
    c.add_argument("--no-manifest", action="store_true", help="do not compare file hashes with manifest.json")
    c.set_defaults(handler=cmd_check)
    register_label(dsub)


def _progress(r) -> None:
    if sys.stderr.isatty():
        print(f"  {r.seq.name}: {len(r.problems)} problem(s)", file=sys.stderr)


def cmd_build(args) -> int:
    from dataset.build import build_dataset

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
        return 1
    return 0


def cmd_check(args) -> int:
    from dataset.build import check_dataset

    probs = check_dataset(args.dir, use_manifest=not args.no_manifest)
    for p in probs:
        print(p)
    if probs:
        print(f"{len(probs)} problem(s)", file=sys.stderr)
        return 1
    print("ok: no problem found")
    return 0


# -- esuav dataset label ------------------------------------------------------------------------------------
def register_label(dsub) -> None:
    """``esuav dataset label DIR [--engine local|ray|dask] [--workers N] [--force] [--sequences ...]``."""
    from eval.bench.engines import ENGINES

    lb = dsub.add_parser("label", help="replay every <sequence>/project.json into <sequence>/labels.h5",
                         description="Replays the annotation project of every sequence (one job per sequence, "
                                     "resumable: sequences whose labels.h5 is up to date are skipped).")
    lb.add_argument("dir", help="dataset folder: DIR/<sequence>/project.json")
    lb.add_argument("--engine", choices=ENGINES, default="local",
                    help="local process pool, or a Ray / Dask cluster when installed (as esuav bench)")
    lb.add_argument("--workers", type=int, default=1, help="parallel jobs (default 1)")
    lb.add_argument("--force", action="store_true", help="replay even the sequences that are up to date")
    lb.add_argument("--sequences", nargs="+", default=None, metavar="SEQ", help="only these sequences")
    lb.set_defaults(handler=cmd_label)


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
    return 1 if bad else 0
