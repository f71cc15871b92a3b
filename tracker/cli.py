"""Command-line commands of the tracker part: ``esuav label``."""

from __future__ import annotations

import os
import sys

from dataset.errors import EsuavError
from dataset.recording import DEFAULT_CHUNK


def register(sub) -> None:
    p = sub.add_parser("label", help="replay an annotation project headless -> labelled event file")
    p.add_argument("project", help="annotation project (.json)")
    p.add_argument("--out", required=True, help="labelled event file to write (.h5)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(handler=cmd_label)
    __import__("tracker.detector.cli", fromlist=["register"]).register(sub)  # esuav detect, train-verifier


def cmd_label(args) -> int:
    from dataset.atomic import report_removed
    from tracker.label import remove_leftovers, replay_labels
    from tracker.project import load_project

    if args.chunk <= 0:
        raise EsuavError("--chunk must be a positive number of events")
    report_removed("label", remove_leftovers(args.out))
    proj = load_project(args.project)
    if os.path.abspath(args.out) == os.path.abspath(proj.recording_path()):
        raise EsuavError("--out would overwrite the recording", path=args.out)
    res = replay_labels(proj, out=args.out, chunk_size=args.chunk, show_progress=args.progress,
                        compression=None if args.compression == "none" else args.compression)
    print(f"{res.path}: {res.n_events} events, {res.n_labelled} labelled "
          f"({100.0 * res.n_labelled / max(res.n_events, 1):.3f} %), {len(proj.trackers)} trackers, "
          f"{res.tracks['t_us'].shape[0]} blob-track samples", file=sys.stdout)
    return 0
