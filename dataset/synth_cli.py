"""Handler of ``esuav synth`` (arguments: dataset/cli_parser.py): a synthetic drone scene with ground truth, as
an event file (and optionally RAW EVT 3.0)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from dataset.errors import EsuavError


def cmd_synth(args: argparse.Namespace) -> int:
    from dataset.synth.api import write_scene

    from dataset import options

    options.number(args.duration, "--duration", positive=True)
    options.count(args.drones, "--drones", minimum=0)
    options.count(args.width, "--width", maximum=65535)
    options.count(args.height, "--height", maximum=65535)
    options.number(args.event_rate_scale, "--event-rate-scale", non_negative=True)
    options.count(args.render_hz, "--render-hz")
    out = args.out
    if os.path.isdir(out):
        raise EsuavError("is a folder; --out needs a file name", path=out)
    bar = None
    if not args.json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=round(args.duration, 3), unit="s", desc="synth", leave=False,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")

    def on_chunk(t_done: int, t_total: int) -> None:
        if bar is not None:
            bar.n = round(t_done / 1e6, 3)
            bar.refresh()

    try:
        summary = write_scene(out, raw_out=args.raw, seed=args.seed, duration_s=args.duration, drones=args.drones,
                              width=args.width, height=args.height, clutter=not args.no_clutter,
                              event_rate_scale=args.event_rate_scale, render_hz=args.render_hz,
                              compression=None if args.compression == "none" else args.compression,
                              on_chunk=on_chunk, family=args.family, sensor_name=args.sensor)
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(json.dumps(summary))
    else:
        raw = f" and {summary['raw']}" if summary["raw"] else ""
        print(f"wrote {summary['events']} events ({summary['labelled']} on {len(summary['drones'])} drones, "
              f"{summary['rate_ev_per_s']:.0f} ev/s over {summary['duration_s']:g} s) to {out}{raw} "
              f"in {summary['seconds']:.1f} s")
    return 0
