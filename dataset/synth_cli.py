"""``esuav synth``: a synthetic drone scene with ground truth, as an event file (and optionally RAW EVT 3.0)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from dataset.errors import EsuavError


def register(sub) -> None:
    from dataset.synth.defaults import DEFAULT_SEED

    p = sub.add_parser("synth", help="generate a synthetic drone scene with ground truth (.h5, optional .raw)",
                       description="Simulates an event camera watching drones over a cluttered city scene and "
                                   "writes the events with per-event labels and per-millisecond truth tables.")
    p.add_argument("--out", required=True, help="output event file (.h5)")
    p.add_argument("--raw", default=None, help="also write the same events as Prophesee RAW EVT 3.0")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})")
    p.add_argument("--duration", type=float, default=10.0, help="length, s (default 10)")
    p.add_argument("--drones", type=int, default=3, help="number of drones (default 3)")
    p.add_argument("--width", type=int, default=1280, help="sensor width, px (default 1280)")
    p.add_argument("--height", type=int, default=720, help="sensor height, px (default 720)")
    p.add_argument("--no-clutter", action="store_true", help="no cars, pedestrians, birds or trees")
    p.add_argument("--event-rate-scale", type=float, default=1.0,
                   help="multiply clutter and noise (2.5 gives about 1e6 events/s at 1280x720)")
    p.add_argument("--render-hz", type=int, default=1000, help="log-intensity render rate, Hz (default 1000)")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(handler=cmd_synth)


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
                              on_chunk=on_chunk)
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
