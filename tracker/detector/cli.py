"""``esuav detect`` and ``esuav train-verifier`` (register with :func:`register` from tracker/cli.py)."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from dataset.errors import EsuavError
from dataset.recording import DEFAULT_CHUNK


def register(sub) -> None:
    p = sub.add_parser("detect", help="the ASUMOT detector: events -> per-event UAV labels and UAV tracks")
    p.add_argument("input", help="recording (any supported format)")
    p.add_argument("--out", required=True, help="prediction event file to write (.h5)")
    p.add_argument("--no-mcc", action="store_true", help="ablation: every valid blob is its own UAV")
    p.add_argument("--no-mce", action="store_true", help="ablation: linear-regression (plane fit) trigger")
    p.add_argument("--no-mt", action="store_true", help="ablation: AEMOT covariance/size promotion, no verifier")
    p.add_argument("--tiny", action="store_true", help="ASUMOT-Tiny: intermittent motion estimation")
    p.add_argument("--weights", default=None, help="verifier weights (.pt; default: the packaged ones)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    p.add_argument("--threads", type=int, default=1, help="torch threads for the verifier (default 1)")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(handler=cmd_detect)

    q = sub.add_parser("train-verifier", help="train the ASUMOT verifier on labelled event files")
    q.add_argument("inputs", nargs="+", help="labelled event files (labels/target or /tracks/gt_drones)")
    q.add_argument("--out", required=True, help="weights file to write (.pt)")
    q.add_argument("--epochs", type=int, default=8)
    q.add_argument("--max-per-class", type=int, default=3000, help="patches per class per file at most")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--lr", type=float, default=5e-4)
    q.add_argument("--threads", type=int, default=1)
    q.set_defaults(handler=cmd_train)


def detector_config(args):
    from tracker.detector.config import DetectorConfig

    return DetectorConfig(use_mcc=not args.no_mcc, use_mce=not args.no_mce, use_mt=not args.no_mt,
                          tiny=bool(args.tiny))


def run_detect(input_path, out_path, config, *, weights=None, chunk=DEFAULT_CHUNK, compression="lzf",
               show_progress=False) -> dict:
    """Streams ``input_path`` through the detector into ``out_path`` (atomic); returns a summary."""
    from dataset.eventfile import EventFileWriter
    from dataset.progress import progress
    from dataset.readers import open_recording
    from tracker.detector.pipeline import Detector

    rec = open_recording(input_path)
    info = rec.info
    det = Detector(width=info.width, height=info.height, config=config, verifier=weights)
    t0 = time.perf_counter()
    attrs = {"source": "esuav detect", "detector": "ASUMOT", "detector_config": repr(config)}
    with EventFileWriter(out_path, width=info.width, height=info.height, compression=compression,
                         labels=("label", "target", "score"), attrs=attrs) as w:
        for ch in progress(rec.chunks(chunk), rec, enabled=show_progress, desc="detect"):
            lab, tgt, sc = det.process(ch)
            w.append(ch, label=lab, target=tgt, score=sc)
        tracks = det.finish()
        w.add_table("uav_tracks", tracks)
        w.add_table("boxes", boxes_table(tracks, config.frame_us))
    secs = time.perf_counter() - t0
    return {"path": os.fspath(out_path), "events": det.stats.events, "seconds": secs,
            "uav_tracks": len(np.unique(tracks["target"])), "rows": int(tracks["t_us"].size), "stats": det.stats}


def boxes_table(tracks: dict, frame_us: float) -> dict:
    """Per-frame boxes (frame 0-based on the frame grid of the tracks, id, corners px, score)."""
    t = tracks["t_us"]
    if t.size == 0:
        return {k: np.zeros(0, np.float32) for k in ("frame", "id", "x0", "y0", "x1", "y1", "score")}
    frame = np.rint((t - t.min()) / frame_us).astype(np.int64)
    return {"frame": frame, "t_us": t, "id": tracks["target"], "x0": tracks["x0"], "y0": tracks["y0"],
            "x1": tracks["x1"], "y1": tracks["y1"], "score": tracks["score"]}


def cmd_detect(args) -> int:
    import torch

    from dataset import options

    options.count(args.threads, "--threads")
    if args.chunk <= 0:
        raise EsuavError("--chunk must be a positive number of events")
    if os.path.abspath(args.out) == os.path.abspath(args.input):
        raise EsuavError("--out would overwrite the input", path=args.out)
    torch.set_num_threads(max(1, args.threads))
    cfg = detector_config(args)
    res = run_detect(args.input, args.out, cfg, weights=args.weights, chunk=args.chunk,
                     compression=None if args.compression == "none" else args.compression,
                     show_progress=args.progress)
    st = res["stats"]
    print(f"{res['path']}: {res['events']} events in {res['seconds']:.2f} s "
          f"({res['events'] / max(res['seconds'], 1e-9) / 1e6:.2f} Mev/s), {res['uav_tracks']} UAV tracks, "
          f"{st.candidates} candidates, {st.promoted} promoted, {st.patches} verifier patches", file=sys.stdout)
    return 0


def cmd_train(args) -> int:
    import torch

    from tracker.detector.train import train_from_files

    from dataset import options

    options.number(args.lr, "--lr", positive=True)
    options.count(args.threads, "--threads")
    if args.epochs <= 0 or args.max_per_class <= 0:
        raise EsuavError("--epochs and --max-per-class must be positive")
    torch.set_num_threads(max(1, args.threads))
    meta = train_from_files(args.inputs, args.out, epochs=args.epochs, max_per_class=args.max_per_class,
                            seed=args.seed, lr=args.lr, log=lambda m: print(m, file=sys.stderr))
    print(f"{args.out}: verifier trained on {meta['n_patches']} patches from {len(args.inputs)} file(s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m tracker.detector.cli detect|train-verifier ...``: the same commands, parsing and error
    handling as ``esuav`` (this only forwards)."""
    from dataset.cli import main as esuav_main

    args = sys.argv[1:] if argv is None else list(argv)
    if args and args[0] not in ("detect", "train-verifier", "-h", "--help"):
        print(f"python -m tracker.detector.cli: unknown command {args[0]!r} (detect, train-verifier)", file=sys.stderr)
        return 2
    return esuav_main(args)


if __name__ == "__main__":
    sys.exit(main())
