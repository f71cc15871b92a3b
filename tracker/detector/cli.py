"""Handlers of ``esuav detect`` and ``esuav train-verifier`` (arguments: tracker/detector/cli_parser.py)."""

from __future__ import annotations

import os
import sys

from dataset import options
from dataset.errors import EsuavError
from dataset.numba_start import lean_cache_loads
from tracker.detector.api import detect_file


def detector_config(args):
    from tracker.detector.config import ACCURATE, DetectorConfig

    lag = args.lag_ms
    if not (lag >= 0.0 and lag <= 10_000.0):   # the held output grows with the lag (events of L ms)
        raise EsuavError(f"--lag-ms must lie in [0, 10000] ms, got {lag}")
    return DetectorConfig(use_mcc=not args.no_mcc, use_mce=not args.no_mce, use_mt=not args.no_mt,
                          tiny=bool(args.tiny), lag_us=int(round(lag * 1000.0)), **(ACCURATE if args.accurate else {}))


def cmd_detect(args) -> int:
    options.count(args.threads, "--threads")
    if args.chunk <= 0:
        raise EsuavError("--chunk must be a positive number of events")
    if os.path.abspath(args.out) == os.path.abspath(args.input):
        raise EsuavError("--out would overwrite the input", path=args.out)
    cfg = detector_config(args)
    with lean_cache_loads():   # cached kernels load without Numba's compiler registries (dataset/numba_start.py)
        res = detect_file(args.input, args.out, cfg, weights=args.weights, chunk_size=args.chunk,
                          compression=None if args.compression == "none" else args.compression,
                          show_progress=args.progress, threads=args.threads)
    st = res["stats"]
    print(f"{res['path']}: {res['events']} events in {res['seconds']:.2f} s "
          f"({res['events'] / max(res['seconds'], 1e-9) / 1e6:.2f} Mev/s), {res['uav_tracks']} UAV tracks, "
          f"{st.candidates} candidates, {st.promoted} promoted, {st.patches} verifier patches", file=sys.stdout)
    return 0


def cmd_train(args) -> int:
    import torch

    from tracker.detector.train import train_from_files
    from tracker.detector.verifier_forward import MAX_MEMBERS

    options.number(args.lr, "--lr", positive=True)
    options.count(args.threads, "--threads")
    if args.epochs <= 0 or args.max_per_class <= 0:
        raise EsuavError("--epochs and --max-per-class must be positive")
    options.count(args.width, "--width", maximum=64)
    options.count(args.members, "--members", maximum=MAX_MEMBERS)
    options.count(args.patch_sets, "--patch-sets", maximum=16)
    if args.teacher is not None and not str(args.teacher).endswith(".pt"):
        raise EsuavError("--teacher takes verifier weights written as .pt by train-verifier", path=args.teacher)
    if args.teacher is not None and not os.path.isfile(args.teacher):
        raise EsuavError("no such file", path=args.teacher)
    if not (args.neg_ratio >= 1.0 and args.neg_ratio <= 20.0):
        raise EsuavError(f"--neg-ratio must lie in [1, 20], got {args.neg_ratio}")
    lo, hi = args.scale_aug
    if not (0.1 <= lo <= hi <= 10.0):
        raise EsuavError(f"--scale-aug must be LO HI with 0.1 <= LO <= HI <= 10, got {lo} {hi}")
    from tracker.detector.config import config_changes

    try:
        collect = config_changes(args.collect_set)
    except ValueError as e:
        raise EsuavError(f"--collect-set: {e}") from None
    torch.set_num_threads(max(1, args.threads))
    meta = train_from_files(args.inputs, args.out, epochs=args.epochs, max_per_class=args.max_per_class,
                            seed=args.seed, lr=args.lr, neg_ratio=args.neg_ratio,
                            scale_aug=(float(lo), float(hi)), polarity_aug=bool(args.polarity_aug),
                            width=int(args.width), members=int(args.members), teacher=args.teacher,
                            patch_sets=int(args.patch_sets), collect_changes=collect,
                            log=lambda m: print(m, file=sys.stderr))
    what = (f"{args.members} networks trained on {', '.join(map(str, meta['member_patches']))} patches"
            if args.members > 1 else f"verifier trained on {meta['n_patches']} patches")
    print(f"{meta['pt']} and {meta['npz']}: {what} from {len(args.inputs)} file(s)")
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
