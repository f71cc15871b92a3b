"""Handler of ``esuav eval GT PRED [--json]`` (arguments: eval/cli_parser.py): Pd, Fa, Acc, IoU and MOTA,
IDF1, Rcll, Prcn of a prediction."""

from __future__ import annotations

import json
import os
import sys

from dataset.errors import EsuavError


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
        print(f"identities per true target {f(d['ids_per_gt'], 1, 2)} (max {d['ids_per_gt_max']}; "
              f"{d['gt_matched']} of {d['gt_objects']} targets matched)")
        src = res.sequences[0].tracks_source
        print(f"tracks: gt from {src['gt']}; prediction from {src['pred']}"
              + (" (first sequence)" if len(res.sequences) > 1 else ""))
    return 0
