"""Which drone events one detector labels and another does not, and when: before or after the first's first
label of that drone.

    python benchmarks/label_gap.py --scenes SCENE.h5 [...] --a PATTERN --b PATTERN

Each side's prediction of a scene is its pattern with ``{scene}`` replaced by the scene's file name and
``{key}`` by its first two ``_`` fields (family_seed): ``benchmarks/detector_sweep.py --out-dir OUT`` writes
``OUT/pred_RUN_{scene}`` (``--a 'OUT/pred_defaults_{scene}' --b 'OUT/pred_use_mcc-false_{scene}'``),
``benchmarks/heldout.py --dir DIR`` writes ``DIR/pred_{key}_VARIANT.h5`` (``--a 'DIR/pred_{key}_full_new_w.h5'
--b 'DIR/pred_{key}_no-mcc.h5'``). Per drone
(``target`` of the scene), the events labelled UAV by B and not by A are split into those before A's first
UAV-labelled event of that drone (A's start latency) and after it (A's drop-outs), with the reverse count
(labelled by A only). Printed per scene family and pooled, as shares of the drones' events.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import defaultdict

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def gap(scene: str, pred_a: str, pred_b: str) -> np.ndarray:
    """[drone events, labelled by A, by B, by B only before A's first label, after it, by A only]."""
    from dataset.eventfile import EventFile

    with EventFile(scene) as ef:
        t = ef.read().t
        target = ef.read_labels("target")
    with EventFile(pred_a) as pf:
        la = pf.read_labels("label") == 1
    with EventFile(pred_b) as pf:
        lb = pf.read_labels("label") == 1
    if la.size != t.size or lb.size != t.size:
        from dataset.errors import EsuavError

        raise EsuavError(f"{la.size} / {lb.size} predicted events for {t.size} scene events", path=scene)
    out = np.zeros(6, np.int64)
    b_only = lb & ~la
    for d in np.unique(target[target > 0]):
        m = target == d
        hit = m & la
        first = t[hit][0] if hit.any() else np.iinfo(np.int64).max
        out += [m.sum(), hit.sum(), (m & lb).sum(), (b_only & m & (t < first)).sum(),
                (b_only & m & (t >= first)).sum(), (m & la & ~lb).sum()]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="+", required=True)
    ap.add_argument("--a", required=True, help="path pattern of detector A's predictions")
    ap.add_argument("--b", required=True, help="path pattern of detector B's predictions")
    args = ap.parse_args()
    for side in (args.a, args.b):
        try:
            side.format(scene="s.h5", key="f_1")
        except (KeyError, IndexError, ValueError):
            ap.error(f"a prediction pattern may hold {{scene}} and {{key}} only: {side!r}")
    fam: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(6, np.int64))
    for s in args.scenes:
        name = os.path.basename(s)
        key = "_".join(name.split("_")[:2])
        row = gap(s, args.a.format(scene=name, key=key), args.b.format(scene=name, key=key))
        fam[name.split("_")[0]] += row
        fam["pooled"] += row
    print("| family | drone events | Acc A | Acc B | B only, before A's first label | B only, after | A only |")
    print("|---|---|---|---|---|---|---|")
    for f in sorted(fam, key=lambda k: (k == "pooled", k)):
        n, a, b, before, after, a_only = fam[f].tolist()
        print(f"| {f} | {n} | {a / n:.3f} | {b / n:.3f} | {before / n:.4f} | {after / n:.4f} | {a_only / n:.4f} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
