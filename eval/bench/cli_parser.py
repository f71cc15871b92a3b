"""Arguments of ``esuav bench`` (handler: eval/bench/cli.py). A parser module: imports nothing heavy (see
dataset/cli.py); the detector names and engines come from eval/bench/detectors.py and engines.py, which import
only the standard library."""

from __future__ import annotations

from eval.bench.detectors import BUILTIN, DEFAULT_DETECTORS
from eval.bench.engines import ENGINES


def register(sub) -> None:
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
    p.set_defaults(handler="eval.bench.cli:cmd_bench")
