"""How often candidates repeat at the cells where earlier ones failed, and how many of those lie near a drone.

    python benchmarks/clutter_repeats.py SCENE.h5 [SCENE.h5 ...] [--set FIELD=VALUE ...]

Runs :class:`tracker.detector.pipeline.Detector` (defaults, or ``--set``; docs/detector.md runs it with
``clutter_cooldown_us=0``, the clutter map off) on scenes of ``esuav synth`` and records every CANDIDATE it
spawns: time, position, whether it was ever promoted, and whether it lies within 6 px of a ground-truth drone
box (``/tracks/gt_drones``, rows within 5 ms). Prints per scene the candidates, those near a drone, and the share
spawned in a ``mce_cell`` cell where an earlier candidate failed (was never promoted) in the previous second,
with how many of those were near a drone. Counts only; no timing.
"""

from __future__ import annotations

import argparse
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    import h5py
    import numpy as np

    import tracker.detector.initiation as ini
    import tracker.detector.pipeline as pl
    from dataset.eventfile import EventFile
    from tracker.detector.config import DetectorConfig, config_changes
    from tracker.state import CANDIDATE, VALID

    cfg = DetectorConfig(**config_changes(args.set))
    seed_candidate, apply_verification = ini.seed_candidate, pl.apply_verification
    print("| scene | candidates | near a drone | promoted | in a cell with a failure in the last 1 s "
          "| of them near a drone |")
    print("|---|---|---|---|---|---|")
    for path in args.scenes:
        with h5py.File(path, "r") as f:
            g = f["tracks/gt_drones"]
            gt = {k: g[k][:] for k in ("t_us", "x0", "x1", "y0", "y1")}
        spawns: list[tuple[int, int, float, float]] = []
        promoted: set[int] = set()

        def seed(s, prm, bid, t, x, y, *a):
            i = seed_candidate(s, prm, bid, t, x, y, *a)
            if i >= 0:
                spawns.append((int(bid), int(t), float(x), float(y)))
            return i

        def apply(s, ds, act, y, phi, c):
            was = s.status[act] == CANDIDATE
            out = apply_verification(s, ds, act, y, phi, c)
            promoted.update(int(b) for b in s.blob_id[act[was & (s.status[act] == VALID)]])
            return out

        ini.seed_candidate, pl.apply_verification = seed, apply
        try:
            ef = EventFile(path)
            det = pl.Detector(width=ef.info.width, height=ef.info.height, config=cfg)
            for ch in ef.chunks(1 << 16):
                det.process(ch)
        finally:
            ini.seed_candidate, pl.apply_verification = seed_candidate, apply_verification
        if not spawns:
            print(f"| {os.path.basename(path)} | 0 | | | | |")
            continue
        bid, t, x, y = (np.array(c) for c in zip(*spawns))
        m = 6.0
        near = np.array([np.any((np.abs(gt["t_us"] - tt) <= 5000) & (gt["x0"] - m <= xx) & (xx <= gt["x1"] + m)
                                & (gt["y0"] - m <= yy) & (yy <= gt["y1"] + m)) for tt, xx, yy in zip(t, x, y)])
        prom = np.array([b in promoted for b in bid])
        cell = (y // cfg.mce_cell).astype(np.int64) * 100_000 + (x // cfg.mce_cell).astype(np.int64)
        rep = np.array([np.any((cell[:j] == cell[j]) & (t[:j] > t[j] - 1_000_000) & ~prom[:j])
                        for j in range(t.size)])
        print(f"| {os.path.basename(path)} | {t.size} | {int(near.sum())} | {int(prom.sum())} | "
              f"{int(rep.sum())} ({rep.mean():.0%}) | {int((rep & near).sum())} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
