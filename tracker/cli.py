"""Handler of ``esuav label`` (arguments: tracker/cli_parser.py)."""

from __future__ import annotations

import os
import sys

from dataset.errors import EsuavError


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
