"""Every output of the ASUMOT detector on fixed synthetic scenes, dumped to one ``.npz``; and a byte-for-byte
comparison of two such dumps (for changes that must not change results).

    python benchmarks/detector_outputs.py dump OUT.npz [--dir /tmp/esuav_detector_outputs] [--seeds 301 102]
    python benchmarks/detector_outputs.py compare A.npz B.npz

Scenes (made once, reused when the file exists): seed 301 as ``benchmarks/detect.py --rate-scale 2.5 --seed 301``
makes it (2 s, 3 drones, ``event_rate_scale`` 2.5, about 1 Mev/s), seed 102 as ``benchmarks/ablation.py`` does
(``esuav synth --seed 102 --duration 4 --drones 3``). Each scene runs through ``detect_file`` (what ``esuav detect``
runs) for the variants full, tiny, no-mcc, no-mce and no-mt. Stored per ``SEED/VARIANT/``: the per-event
``label``, ``target``, ``score`` of the written prediction file, every column of its ``uav_tracks`` and ``boxes``
tables, and every counter of the run's ``DetectorStats`` (``uav_tracks``: the sorted identities).

The verifier runs on one BLAS thread, as ``esuav detect`` does by default.

``compare`` prints one line per key that differs (dtype, shape or bytes) and exits 1 if any does, 0 when every
array is byte-identical.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

VARIANTS = {
    "full": {},
    "tiny": {"tiny": True},
    "no-mcc": {"use_mcc": False},
    "no-mce": {"use_mce": False},
    "no-mt": {"use_mt": False},
}
SCENES = {  # seed -> write_scene keyword arguments
    301: {"duration_s": 2.0, "drones": 3, "event_rate_scale": 2.5},
    102: {"duration_s": 4.0, "drones": 3},
}


def scene_path(folder: Path, seed: int) -> Path:
    from dataset.synth import write_scene

    path = folder / f"scene_{seed}.h5"
    if not path.exists():
        write_scene(path, seed=seed, **SCENES[seed])
    return path


def run_one(scene: Path, pred: Path, variant: str) -> dict:
    import numpy as np

    from dataset.eventfile import EventFile
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig

    res = detect_file(scene, pred, DetectorConfig(**VARIANTS[variant]))
    out = {}
    with EventFile(pred) as ef:
        for name in ("label", "target", "score"):
            out[name] = np.asarray(ef.read_labels(name))
        for tab in ("uav_tracks", "boxes"):
            for col, a in ef.tables[tab].items():
                out[f"{tab}.{col}"] = np.asarray(a)
    st = res["stats"]
    for f in dataclasses.fields(st):
        v = getattr(st, f.name)
        out[f"stats.{f.name}"] = np.asarray(sorted(v), np.int64) if isinstance(v, set) else np.asarray(v)
    return out


def dump(args) -> int:
    import numpy as np

    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for seed in args.seeds:
        scene = scene_path(folder, seed)
        for variant in args.variants:
            pred = folder / f"pred_{seed}_{variant}.h5"
            for k, a in run_one(scene, pred, variant).items():
                arrays[f"{seed}/{variant}/{k}"] = a
            pred.unlink()
            n = arrays[f"{seed}/{variant}/label"]
            print(f"seed {seed} {variant}: {n.size} events, {int(n.sum())} labelled, "
                  f"{arrays[f'{seed}/{variant}/uav_tracks.t_us'].size} track rows", flush=True)
    tmp = Path(args.out).with_suffix(".part.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, args.out)
    print(f"{args.out}: {len(arrays)} arrays")
    return 0


def compare(args) -> int:
    import numpy as np

    a, b = np.load(args.a), np.load(args.b)
    bad = 0
    for k in sorted(set(a.files) | set(b.files)):
        if k not in a.files or k not in b.files:
            print(f"{k}: only in {'A' if k in a.files else 'B'}")
            bad += 1
            continue
        x, y = a[k], b[k]
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            print(f"{k}: differs (A {x.dtype}{x.shape}, B {y.dtype}{y.shape})")
            bad += 1
    n = len(set(a.files) | set(b.files))
    print(f"{n - bad} of {n} arrays byte-identical" + ("" if bad else " (all)"))
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    d.add_argument("--dir", default="/tmp/esuav_detector_outputs", help="scenes and temporary predictions")
    d.add_argument("--seeds", type=int, nargs="+", default=list(SCENES), choices=list(SCENES))
    d.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    return dump(args) if args.cmd == "dump" else compare(args)


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
