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
