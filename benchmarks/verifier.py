"""Verifier inference speed: the Numba forward pass (``tracker.detector.verifier_forward``) against the PyTorch
network it was folded from, one thread each, on the patches the detector really scores. The rows time one
network (the packaged verifier's first); one more row times the packaged verifier, all of its networks.

    python benchmarks/verifier.py [--seed 301] [--duration 1.0] [--repeat 3] [--compare OTHER.npz ...]
                                  [--baseline-tree DIR]

The patches come from running the detector on an ``esuav synth`` scene (``--seed``) and recording every batch
the verifier scores; both paths then replay the same batches. Prints ms per patch (process CPU time, so a
busy machine disturbs it less than wall time), patches/s, the largest logit difference, and peak RSS.
``--compare`` adds a Numba row for each other weights file (e.g. a network of another width) on the same batches;
``--baseline-tree`` adds a row for the Numba forward pass of another source tree (e.g. a ``git archive`` of
main: its ``tracker/detector/verifier_forward.py``, loaded as a module of its own) with the same weights, and
the largest difference of its logits from this tree's.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402


def record_batches(seed: int, duration: float) -> list[np.ndarray]:
    from dataset.eventfile import EventFile
    from dataset.synth import write_scene
    from tracker.detector.pipeline import Detector
    from tracker.detector.verifier import Verifier

    batches: list[np.ndarray] = []

    class Recording(Verifier):
        def __call__(self, patches):
            batches.append(np.array(patches, np.float32))
            return super().__call__(patches)

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "scene.h5")
        write_scene(path, seed=seed, duration_s=duration, drones=3, event_rate_scale=2.5)
        with EventFile(path) as ef:
            det = Detector(width=ef.info.width, height=ef.info.height, verifier=Recording())
            for ch in ef.chunks(1 << 18):
                det.process(ch)
    return batches


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=301)
    ap.add_argument("--duration", type=float, default=1.0, help="scene length, s")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--compare", nargs="*", default=[], help="other verifier arrays files (.npz) to time")
    ap.add_argument("--baseline-tree", default=None, help="another tree whose Numba forward pass to time")
    args = ap.parse_args()
    batches = record_batches(args.seed, args.duration)
    n = sum(b.shape[0] for b in batches)
    print(f"{len(batches)} batches, {n} patches (seed {args.seed}, {args.duration} s at 2.5x rate); "
          f"mean non-zero pixels per patch {np.mean([np.count_nonzero(p) for b in batches for p in b]):.0f}")

    from tracker.detector.verifier import Verifier
    from tracker.detector.verifier_forward import ArrayVerifierNet
    v = Verifier()
    v(batches[0])                                     # compile
    one = ArrayVerifierNet(v.members[0])              # the packaged verifier's first network, alone
    best_np = min(_cpu(lambda: [one(b) for b in batches]) for _ in range(args.repeat))
    best_ens = min(_cpu(lambda: [v.net(b) for b in batches]) for _ in range(args.repeat))
    rss_np = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    others = []
    for w in args.compare:
        from tracker.detector.verifier_forward import ArrayVerifierNet, load_arrays
        o = ArrayVerifierNet(load_arrays(w)[0])
        o(batches[0])
        others.append((w, min(_cpu(lambda: [o(b) for b in batches]) for _ in range(args.repeat))))
    base_diff = None
    if args.baseline_tree:
        import importlib.util
        path = os.path.join(args.baseline_tree, "tracker", "detector", "verifier_forward.py")
        spec = importlib.util.spec_from_file_location("baseline_verifier_forward", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod          # Numba's cache finds a function's module by name
        spec.loader.exec_module(mod)
        o = mod.ArrayVerifierNet(v.members[0])
        o(batches[0])
        base_diff = max(float(np.abs(o(b) - one(b)).max()) for b in batches)
        # alternate with this tree's forward, so that both see the same load
        t_this, t_base = [], []
        for _ in range(args.repeat):
            t_base.append(_cpu(lambda: [o(b) for b in batches]))
            t_this.append(_cpu(lambda: [one(b) for b in batches]))
        best_np = min(best_np, min(t_this))
        others.append(("baseline tree", min(t_base)))

    import torch
    from tracker.detector.verifier_net import DEFAULT_TORCH_WEIGHTS, load_weight_members
    torch.set_num_threads(1)
    nets, _ = load_weight_members(DEFAULT_TORCH_WEIGHTS)
    with torch.inference_mode():
        run = lambda: [nets[0](torch.from_numpy(b[:, None])) for b in batches]  # noqa: E731
        run()
        best_t = min(_cpu(run) for _ in range(args.repeat))
        mean = lambda b: sum(n(torch.from_numpy(b[:, None])).numpy().astype(np.float64) for n in nets) / len(nets)  # noqa: E731
        diff = max(float(np.abs(mean(b) - v.net(b)).max()) for b in batches)
    rss_t = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{'path':<34}{'ms/patch':>10}{'patches/s':>12}")
    print(f"{'numba, sparse maps (no torch)':<34}{best_np / n * 1e3:>10.3f}{n / best_np:>12.0f}")
    print(f"{f'numba, the {len(v.members)}-network verifier':<34}{best_ens / n * 1e3:>10.3f}{n / best_ens:>12.0f}")
    print(f"{'torch eager, 1 thread (baseline)':<34}{best_t / n * 1e3:>10.3f}{n / best_t:>12.0f}")
    for w, b in others:
        print(f"{'numba, ' + os.path.basename(w):<34}{b / n * 1e3:>10.3f}{n / b:>12.0f}")
    if base_diff is not None:
        print(f"baseline tree's forward against this tree's: max |logit difference| {base_diff:.2e}")
    print(f"max |logit difference| of the verifier from the torch networks' mean {diff:.2e}; peak RSS {rss_np:.0f} MiB before importing torch, "
          f"{rss_t:.0f} MiB after")
    return 0


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
