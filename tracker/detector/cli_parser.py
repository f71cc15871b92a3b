"""Arguments of ``esuav detect`` and ``esuav train-verifier`` (handlers: tracker/detector/cli.py). A parser
module: imports nothing heavy (see dataset/cli.py)."""

from __future__ import annotations

from dataset.defaults import DEFAULT_CHUNK
from tracker.detector.config import ACCURATE


def register(sub) -> None:
    p = sub.add_parser("detect", help="the ASUMOT detector: events -> per-event UAV labels and UAV tracks")
    p.add_argument("input", help="recording (any supported format)")
    p.add_argument("--out", required=True, help="prediction event file to write (.h5)")
    p.add_argument("--no-mcc", action="store_true", help="ablation: every valid blob is its own UAV")
    p.add_argument("--no-mce", action="store_true", help="ablation: linear-regression (plane fit) trigger")
    p.add_argument("--no-mt", action="store_true", help="ablation: AEMOT covariance/size promotion, no verifier")
    p.add_argument("--tiny", action="store_true", help="ASUMOT-Tiny: intermittent motion estimation")
    p.add_argument("--accurate", action="store_true",
                   help=f"the accuracy-first operating point (tau_c {ACCURATE['tau_c']}, tau_y {ACCURATE['tau_y']}): "
                        "higher accuracy, slower")
    p.add_argument("--lag-ms", type=float, default=0.0,
                   help="fixed-lag smoothing: also label a UAV's events up to this many ms before its track starts "
                        "or resumes (0: off, the causal detector)")
    p.add_argument("--weights", default=None, help="verifier weights (.npz from train-verifier, or its .pt; default: the packaged ones)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    p.add_argument("--threads", type=int, default=1, help="BLAS threads for the verifier (default 1)")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(handler="tracker.detector.cli:cmd_detect")

    q = sub.add_parser("train-verifier", help="train the ASUMOT verifier on labelled event files")
    q.add_argument("inputs", nargs="+", help="labelled event files (labels/target or /tracks/gt_drones)")
    q.add_argument("--out", required=True, help="weights to write: OUT.pt (torch) and OUT.npz (the detector's arrays)")
    q.add_argument("--epochs", type=int, default=8)
    q.add_argument("--max-per-class", type=int, default=3000, help="patches per class per file at most")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--lr", type=float, default=5e-4)
    q.add_argument("--neg-ratio", type=float, default=1.0,
                   help="non-UAV patches kept per UAV patch (default 1: balanced classes)")
    q.add_argument("--scale-aug", type=float, nargs=2, default=(1.0, 1.0), metavar=("LO", "HI"),
                   help="zoom each training patch by a factor drawn log-uniformly from [LO, HI] (default 1 1: none)")
    q.add_argument("--polarity-aug", action="store_true", help="flip each training patch's polarity with p 1/2")
    q.add_argument("--width", type=int, default=8,
                   help="channels of the network's stem (the blocks have 1x, 2x, 4x this; default 8)")
    q.add_argument("--members", type=int, default=1,
                   help="networks in the verifier: member k trains as a single run with seed SEED + k does, and "
                        "the verifier scores with their mean logits (default 1; the packaged verifier has 3)")
    q.add_argument("--teacher", default=None,
                   help="verifier weights (.pt) to distil: the BCE's targets are its mean probabilities on each "
                        "training batch instead of the labels")
    q.add_argument("--patch-sets", type=int, default=1,
                   help="train each network on this many patch sets, set j collected as with seed SEED + j "
                        "(default 1)")
    q.add_argument("--collect-set", nargs="+", default=[], metavar="FIELD=VALUE",
                   help="DetectorConfig fields for collecting the training patches (default: the detector's "
                        "defaults with the C_k trigger alone, tracker.detector.train.COLLECT_CHANGES)")
    q.add_argument("--threads", type=int, default=1)
    q.set_defaults(handler="tracker.detector.cli:cmd_train")
