"""``esuav eval GT PRED [--json]``: Pd, Fa, Acc, IoU and MOTA, IDF1, Rcll, Prcn of a prediction."""

from __future__ import annotations

import json
import os
import sys

from dataset.errors import EsuavError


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
    p.set_defaults(handler=cmd_eval)


def cmd_eval(args) -> int:
    from dataset import options
    from eval.api import evaluate, pair_directories

    options.number(args.threshold, "--threshold")
    options.number(args.bin_ms, "--bin-ms", positive=True)
    options.number(args.min_fraction, "--min-fraction", lo=0.0, hi=1.0)
    options.number(args.gate_px, "--gate-px", positive=True)
    options.number(args.frame_hz, "--frame-hz", positive=True)
    options.number(args.box_t0_us, "--box-t0-us", lo=-2.0 ** 53, hi=2.0 ** 53)
    options.count(args.chunk, "--chunk")
    if os.path.isdir(args.gt) != os.path.isdir(args.pred):
        raise EsuavError("give two files or two folders")
    pairs = pair_directories(args.gt, args.pred) if os.path.isdir(args.gt) else [(args.gt, args.pred)]
    bin_us = round(args.bin_ms * 1000.0)
    if bin_us <= 0 or abs(bin_us - args.bin_ms * 1000.0) > 1e-6:
        raise EsuavError(f"--bin-ms must be a positive whole number of microseconds, got {args.bin_ms}")
    res = evaluate(pairs, threshold=args.threshold, field=args.field, bin_us=int(bin_us),
                   min_fraction=args.min_fraction, bins=args.bins, fa=args.fa, tracking=not args.no_tracking,
                   gate_px=args.gate_px, frame_hz=args.frame_hz, check=args.check, box_t0_us=args.box_t0_us,
                   chunk_size=args.chunk, show_progress=False if args.json else None)
    d = res.to_dict()
    if args.json:
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
        return 0
    c = res.counts
    print(f"sequences {c.sequences}, events {c.events}, (target, bin) pairs {c.objects}, bins {c.bins}")

    def f(v, scale=1.0, digits=4):
        return "n/a" if v is None else f"{v * scale:.{digits}f}"

    print(f"Pd  {f(d['pd'], 100, 2)} %   Acc {f(d['acc'], 100, 2)} %   IoU {f(d['iou'], 100, 2)} %")
    print(f"Fa  {f(d['fa'], 1e6, 3)} x1e-6 ({args.fa});  evuav {f(d['fa_evuav'], 1e6, 3)}, "
          f"evuav-official {f(d['fa_evuav_official'], 1e6, 3)} x1e-6, event-rate {f(d['fa_event_rate'], 100, 3)} %")
    if not args.no_tracking:
        print(f"MOTA {f(d['mota'], 100, 2)} %  IDF1 {f(d['idf1'], 100, 2)} %  Rcll {f(d['recall'], 100, 2)} %  "
              f"Prcn {f(d['precision'], 100, 2)} %  (gate {args.gate_px:g} px, {args.frame_hz:g} Hz)")
        src = res.sequences[0].tracks_source
        print(f"tracks: gt from {src['gt']}; prediction from {src['pred']}"
              + (" (first sequence)" if len(res.sequences) > 1 else ""))
    return 0
