"""Where the verifier loses drones: its decisions on the detector's own patches, per scene.

    python benchmarks/verifier_patches.py collect SCENE.h5 ... --dir DIR [--max-per-class 1500] [--neg-ratio 4]
    python benchmarks/verifier_patches.py score --weights W.npz --dir DIR [--tau 0.5]
    python benchmarks/verifier_patches.py train --dir DIR --names N ... --out W.pt [--neg-ratio 1] [--epochs 6]
                                     [--scale-aug LO HI] [--polarity-aug]

``collect`` runs the detector with the verifier off on each labelled scene (exactly as
:func:`tracker.detector.train.collect_patches` does for ``esuav train-verifier``) and stores its UAV and non-UAV
patches in ``DIR/NAME.npz`` (NAME: the scene's file name without ``.h5``). ``score`` gives, per stored scene,
the share of UAV patches the verifier scores above ``tau`` (the promotion threshold ``tau_y``: its true-positive
rate, TPR) and the share of non-UAV patches above it (FPR), plus the share below ``reject_threshold`` 0.3 (the
deletion threshold). On validation scenes of the training families (seeds 300 and up, docs/detector.md) this
says how much of the held-out loss the verifier explains, without looking at the held-out families. ``train``
trains on stored patches (same function and options as ``esuav train-verifier``) so that data mixes can be
compared without re-running the detector; the weights it writes are for comparison only (the shipped ones come
from ``esuav train-verifier``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def collect(args) -> None:
    from tracker.detector.train import patches_from_file

    os.makedirs(args.dir, exist_ok=True)
    for i, path in enumerate(args.scenes):
        t0 = time.process_time()
        p, y, ph = patches_from_file(path, max_per_class=args.max_per_class, seed=i, neg_ratio=args.neg_ratio)
        name = os.path.basename(path).removesuffix(".h5")
        np.savez_compressed(os.path.join(args.dir, name + ".npz"), patches=p, y=y, phi=ph)
        print(f"{name}: {int(y.sum())} UAV + {int((1 - y).sum())} non-UAV patches "
              f"({time.process_time() - t0:.0f} s CPU)", flush=True)


def _load(d: str, names: list[str] | None):
    out = {}
    for f in sorted(os.listdir(d)):
        if f.endswith(".npz") and (names is None or f.removesuffix(".npz") in names):
            z = np.load(os.path.join(d, f))
            out[f.removesuffix(".npz")] = (z["patches"], z["y"], z["phi"])
    return out


def score(args) -> None:
    from tracker.detector.verifier import Verifier

    v = Verifier(args.weights)
    print(f"| scene | UAV patches | TPR (> {args.tau}) | UAV < 0.3 | non-UAV | FPR (> {args.tau}) |\n|---|---|---|---|---|---|")
    tot = np.zeros(5)
    for name, (p, y, _) in _load(args.dir, args.names).items():
        yh, _ = v(p.astype(np.float32))
        pos, neg = yh[y > 0], yh[y == 0]
        row = np.array([pos.size, (pos > args.tau).sum(), (pos < 0.3).sum(), neg.size, (neg > args.tau).sum()])
        tot += row
        print(f"| {name} | {pos.size} | {row[1] / max(row[0], 1):.3f} | {row[2] / max(row[0], 1):.3f} | "
              f"{neg.size} | {row[4] / max(row[3], 1):.3f} |")
    print(f"| pooled | {int(tot[0])} | {tot[1] / max(tot[0], 1):.3f} | {tot[2] / max(tot[0], 1):.3f} | "
          f"{int(tot[3])} | {tot[4] / max(tot[3], 1):.3f} |")


def train(args) -> None:
    from tracker.detector.train import train_verifier
    from tracker.detector.verifier_forward import save_arrays
    from tracker.detector.verifier_net import export_arrays, save_weights

    rng = np.random.default_rng(args.seed)
    ps, ys, phs = [], [], []
    for name, (p, y, ph) in _load(args.dir, args.names).items():
        pos, neg = np.flatnonzero(y > 0), np.flatnonzero(y == 0)
        m_neg = min(neg.size, int(round(args.neg_ratio * pos.size)))
        sel = np.r_[pos, rng.permutation(neg)[:m_neg]]
        ps.append(p[sel]); ys.append(y[sel]); phs.append(ph[sel])
        print(f"{name}: {pos.size} UAV + {m_neg} non-UAV", flush=True)
    P, Y, PH = np.concatenate(ps), np.concatenate(ys), np.concatenate(phs)
    t0 = time.process_time()
    net = train_verifier(P, Y, PH, epochs=args.epochs, seed=args.seed, scale_aug=tuple(args.scale_aug),
                         polarity_aug=args.polarity_aug)
    print(f"trained on {P.shape[0]} patches in {time.process_time() - t0:.0f} s CPU")
    base = os.path.splitext(args.out)[0]
    save_weights(net, base + ".pt", n_patches=int(P.shape[0]), epochs=args.epochs, seed=args.seed)
    save_arrays(export_arrays(net.eval()), base + ".npz", n_patches=int(P.shape[0]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("scenes", nargs="+")
    c.add_argument("--dir", required=True)
    c.add_argument("--max-per-class", type=int, default=1500)
    c.add_argument("--neg-ratio", type=float, default=4.0)
    s = sub.add_parser("score")
    s.add_argument("--weights", default=None)
    s.add_argument("--dir", required=True)
    s.add_argument("--names", nargs="+", default=None)
    s.add_argument("--tau", type=float, default=0.5)
    t = sub.add_parser("train")
    t.add_argument("--dir", required=True)
    t.add_argument("--names", nargs="+", default=None)
    t.add_argument("--out", required=True)
    t.add_argument("--neg-ratio", type=float, default=1.0)
    t.add_argument("--epochs", type=int, default=6)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--scale-aug", type=float, nargs=2, default=(1.0, 1.0))
    t.add_argument("--polarity-aug", action="store_true")
    args = ap.parse_args()
    {"collect": collect, "score": score, "train": train}[args.cmd](args)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
