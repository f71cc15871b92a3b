"""Arguments of ``esuav eval`` (handler: eval/cli.py). A parser module: imports nothing heavy (see
dataset/cli.py)."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("eval", help="Pd, Fa, Acc, IoU (+ MOTA, IDF1, Rcll, Prcn) of a prediction")
    p.add_argument("gt", help="ground-truth event file (.h5), or a folder of them")
    p.add_argument("pred", help="prediction: event file, .npy/.npz scores, MOT or FRED .txt boxes (or a folder "
                                "with files of the same names as the ground truth's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--threshold", type=float, default=None, help="score threshold (default 0.9)")
    p.add_argument("--field", choices=["auto", "score", "label"], default="auto",
                   help="prediction array: scores when present (auto), or force one")
    p.add_argument("--fa", choices=["evuav", "evuav-official", "event-rate"], default="evuav",
                   help="Fa variant reported as 'fa' (all three are printed)")
    p.add_argument("--bins", choices=["esuav", "evuav-official"], default="esuav",
                   help="Pd/Fa bin edges: half-open from the first event (esuav) or the official code's")
    p.add_argument("--bin-ms", type=float, default=50.0, help="Pd/Fa time bin, ms (default 50)")
    p.add_argument("--min-fraction", type=float, default=1e-4, help="Pd: fraction of a target's events (1e-4)")
    p.add_argument("--no-tracking", action="store_true", help="skip MOTA/IDF1/Rcll/Prcn")
    p.add_argument("--gate-px", type=float, default=100.0, help="tracking: centre-distance gate, px (100)")
    p.add_argument("--frame-hz", type=float, default=30.0, help="tracking / box frame rate, Hz (30)")
    p.add_argument("--box-t0-us", type=int, default=None, help="time of box frame 1's start, us (default: first event)")
    p.add_argument("--check", choices=["full", "count"], default="full",
                   help="compare the prediction's x, y, t with the ground truth's (full) or only the count")
    p.add_argument("--chunk", type=int, default=1 << 20, help="events per streamed chunk")
    p.set_defaults(handler="eval.cli:cmd_eval")
