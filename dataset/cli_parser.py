"""Arguments of ``esuav info``, ``convert``, ``dataset build|check|label`` and ``synth`` (handlers: dataset/commands.py,
dataset/build_cli.py, dataset/synth_cli.py). A parser module: imports nothing heavy (see dataset/cli.py)."""

from __future__ import annotations

import argparse

from dataset import options
from dataset.defaults import DEFAULT_CHUNK, DEFAULT_MAX_GAP_US
from dataset.errors import EXIT_BAD_INPUT
from dataset.synth.defaults import DEFAULT_SEED, FAMILY_NAMES, SENSOR_NAMES


def _add_reader_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", default=None, help="force the input format instead of sniffing it")
    p.add_argument("--width", type=int, default=None, help="sensor width, px (RAW files without geometry)")
    p.add_argument("--height", type=int, default=None, help="sensor height, px")
    p.add_argument("--time-unit", choices=["us", "ms", "s"], default=None,
                   help="CSV/TXT only: unit of the time column (default: us for integers, s for decimals)")


def register(sub) -> None:
    p = sub.add_parser("info", help="format, resolution, event count, duration, rate")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_reader_options(p)
    options.add_gap_options(p, DEFAULT_MAX_GAP_US / 1e6)
    p.set_defaults(handler="dataset.commands:cmd_info", no_linear_algebra=True)

    p = sub.add_parser("convert", help="any supported format -> the event file (.h5)")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    _add_reader_options(p)
    options.add_gap_options(p, DEFAULT_MAX_GAP_US / 1e6)
    p.set_defaults(handler="dataset.commands:cmd_convert", no_linear_algebra=True)

    _register_dataset(sub)
    _register_synth(sub)


def _register_dataset(sub) -> None:
    p = sub.add_parser("dataset", help="build and check a dataset folder (manifest, statistics, card)")
    dsub = p.add_subparsers(dest="dataset_command", metavar="ACTION")
    p.set_defaults(handler=lambda args: (p.print_help(), EXIT_BAD_INPUT)[1])  # no ACTION

    b = dsub.add_parser("build", help="manifest, statistics, PNG plots and a markdown card of DIR")
    b.add_argument("dir", help="dataset folder: DIR/<sequence>/labels.h5 [+ recording.*] [+ meta.json]")
    b.add_argument("--out", default=None, help="output folder (default: DIR itself)")
    b.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    b.add_argument("--size-window-ms", type=float, default=33.333, help="window of a target size sample, ms")
    b.add_argument("--size-min-events", type=int, default=3, help="fewest events for a size sample")
    b.add_argument("--title", default=None, help="title of the dataset card (default: the folder name)")
    b.set_defaults(handler="dataset.build_cli:cmd_build")

    c = dsub.add_parser("check", help="labels aligned with recordings, time order, label/target consistency")
    c.add_argument("dir")
    c.add_argument("--no-manifest", action="store_true", help="do not compare file hashes with manifest.json")
    c.set_defaults(handler="dataset.build_cli:cmd_check")

    lb = dsub.add_parser("label", help="replay every <sequence>/project.json into <sequence>/labels.h5",
                         description="Replays the annotation project of every sequence (one job per sequence, "
                                     "resumable: sequences whose labels.h5 is up to date are skipped).")
    lb.add_argument("dir", help="dataset folder: DIR/<sequence>/project.json")
    lb.add_argument("--engine", choices=("local", "ray", "dask"), default="local",
                    help="local process pool, or a Ray / Dask cluster when installed (as esuav bench)")
    lb.add_argument("--workers", type=int, default=1, help="parallel jobs (default 1)")
    lb.add_argument("--force", action="store_true", help="replay even the sequences that are up to date")
    lb.add_argument("--sequences", nargs="+", default=None, metavar="SEQ", help="only these sequences")
    lb.set_defaults(handler="dataset.build_cli:cmd_label")


def _register_synth(sub) -> None:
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
    p.add_argument("--family", default=None, choices=FAMILY_NAMES, metavar="NAME",
                   help="a scene family: drone models, sizes, rotor rates, background, clutter and sensor ranges "
                        f"(docs/synth.md; one of {', '.join(FAMILY_NAMES)}; default: the default scene)")
    p.add_argument("--sensor", default=None, choices=SENSOR_NAMES,
                   help="replace the family's sensor: clean (the default scene's) or noisy (noise 0.6 Hz/px, threshold "
                        "sigma 0.06, refractory spread 60 us, 60 hot pixels per Mpx; docs/synth.md)")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(handler="dataset.synth_cli:cmd_synth")
