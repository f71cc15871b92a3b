"""Where a drone's first detection waits: the stages from its first event to its first UAV-labelled event.

    python benchmarks/drone_latency.py SCENE.h5 [SCENE.h5 ...] [--tiny] [--set FIELD=VALUE ...]

Each scene runs through :class:`tracker.detector.pipeline.Detector` (defaults, or ``--set`` changes) in 1 ms
slices; after every control step the blobs are matched to the true drones by the ground-truth box at that time
(``tracks/gt_drones``, padded by 4 px). Per drone, the times (ms after its first event) when it first had: a
blob of any status on it (the MCE trigger spawned a candidate there), a VALID blob on it (the verifier promoted
one), a UAV label on a blob on it (the UAV layer: MCC and GM-PHD), and a UAV-labelled event (the per-event
output); and how many MCE evaluations fell on the drone before its first blob. Printed per drone, then per
stage the median over the drones that reached it (and how many did), and the median wait between stages.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

STAGES = ("blob", "valid", "uav", "label")


def drone_boxes(table) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """target -> (t_us sorted, boxes [N, 4] x0 x1 y0 y1) of the ground-truth drone table."""
    tg = np.asarray(table["target"])
    out = {}
    for d in np.unique(tg):
        m = tg == d
        order = np.argsort(np.asarray(table["t_us"])[m], kind="stable")
        box = np.stack([np.asarray(table[k])[m][order] for k in ("x0", "x1", "y0", "y1")], axis=1)
        out[int(d)] = (np.asarray(table["t_us"])[m][order], box)
    return out


def _box_at(tt: np.ndarray, bx: np.ndarray, t: int) -> tuple[np.ndarray, int]:
    """The ground-truth box (x0, x1, y0, y1) of the first row at or after ``t`` us (the last row after the end),
    and that row's distance from ``t``, us."""
    k = min(int(np.searchsorted(tt, t)), tt.size - 1)
    return bx[k], abs(int(tt[k]) - t)


def in_drone_box(tt: np.ndarray, bx: np.ndarray, x: float, y: float, t: int) -> tuple[bool, int]:
    """Whether (x, y) px lies in the drone's box (:func:`_box_at` at ``t`` us) padded by 4 px, and that box's row's
    distance from ``t``, us."""
    (x0, x1, y0, y1), gap = _box_at(tt, bx, t)
    return bool(x0 - 4 <= x <= x1 + 4 and y0 - 4 <= y <= y1 + 4), gap


def on_a_drone(boxes: dict, x: float, y: float, t: int) -> bool:
    """(x, y) px lies in a true drone's box at ``t`` us, padded by 4 px (a ground-truth row within 40 ms)."""
    for tt, bx in boxes.values():
        inside, gap = in_drone_box(tt, bx, x, y, t)
        if gap <= 40_000 and inside:
            return True
    return False


def feed_ms(det, ev) -> np.ndarray:
    """Feeds the events ``ev`` to the detector ``det`` in 1 ms slices; returns the per-event labels."""
    edges = np.arange(int(ev.t[0]) // 1000 * 1000, int(ev.t[-1]) + 1001, 1000)
    idx = np.searchsorted(ev.t, edges)
    label = np.zeros(ev.size, np.uint8)
    for k in range(edges.size - 1):
        a, b = int(idx[k]), int(idx[k + 1])
        if b > a:
            label[a:b] = det.process(ev.slice(a, b))[0]
    return label


def parse_scene_args(doc: str, *, tiny: bool = True, **base):
    """``SCENE.h5 ... [--tiny] [--set FIELD=VALUE ...]`` of a diagnostic script: (args, the ``DetectorConfig`` of
    ``--tiny`` and ``--set`` over ``base``); an unknown field is the parser's error."""
    from tracker.detector.config import DetectorConfig, config_changes

    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+")
    if tiny:
        ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
    try:
        cfg = DetectorConfig(**{**base, "tiny": bool(getattr(args, "tiny", False)), **config_changes(args.set)})
    except ValueError as e:
        ap.error(str(e))
    return args, cfg


def stage_times(scene: str, cfg) -> dict[int, dict[str, float]]:
    """Per drone: the ms from its first event to each of :data:`STAGES` (NaN: not reached)."""
    from dataset.eventfile import EventFile
    from tracker.detector.pipeline import Detector
    from tracker.state import CANDIDATE, VALID

    with EventFile(scene) as ef:
        ev = ef.read()
        target = ef.read_labels("target")
        boxes = drone_boxes(ef.tables["gt_drones"])
        W, H = ef.info.width, ef.info.height
    det = Detector(width=W, height=H, config=cfg)
    first_ev = {d: int(ev.t[target == d][0]) for d in boxes if np.any(target == d)}
    seen: dict[int, dict[str, int]] = {d: {} for d in first_ev}
    control = det._control

    def watched(t_b):
        control(t_b)
        s = det.trk.state
        live = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
        for d, (tt, bx) in boxes.items():
            if d not in seen or t_b < first_ev[d]:
                continue
            (x0, x1, y0, y1), gap = _box_at(tt, bx, t_b)
            if gap > 40_000:
                continue
            on = live[(s.x[live, 0] >= x0 - 4) & (s.x[live, 0] <= x1 + 4)
                      & (s.x[live, 1] >= y0 - 4) & (s.x[live, 1] <= y1 + 4)]
            marks = {"blob": on.size > 0, "valid": bool(np.any(s.status[on] == VALID)),
                     "uav": bool(np.any(det.state.uav_of[on] > 0))}
            for name, hit in marks.items():
                if hit and name not in seen[d]:
                    seen[d][name] = t_b

    det._control = watched
    evaluate = det.mce.evaluate
    evals: list[tuple[int, int, int]] = []

    def recorded(T, x, y, t_us, **kw):
        evals.append((int(t_us), int(x), int(y)))
        return evaluate(T, x, y, t_us, **kw)

    det.mce.evaluate = recorded
    label = feed_ms(det, ev)
    out = {}
    for d, t0 in first_ev.items():
        hit = (target == d) & (label == 1)
        if np.any(hit):
            seen[d]["label"] = int(ev.t[hit][0])
        out[d] = {name: (seen[d][name] - t0) / 1000 if name in seen[d] else float("nan") for name in STAGES}
        # the MCE evaluations on the drone (its box at the evaluation's time, padded) before its first blob
        tt, bx = boxes[d]
        n_on = 0
        for te, xe, ye in evals:
            if te < t0 or te >= seen[d].get("blob", 1 << 62):
                continue
            n_on += int(in_drone_box(tt, bx, xe, ye, te)[0])
        out[d]["evals"] = n_on
    return out


def main() -> int:
    args, cfg = parse_scene_args(__doc__)
    rows = []
    print(f"{'scene':>40} {'drone':>5} " + " ".join(f"{s + ' ms':>9}" for s in STAGES) + "  MCE before blob")
    for scene in args.scenes:
        for d, st in stage_times(scene, cfg).items():
            rows.append(st)
            print(f"{os.path.basename(scene):>40} {d:5d} " + " ".join(f"{st[s]:9.0f}" for s in STAGES)
                  + f"  {st['evals']:15d}")
    def med(v):
        v = [x for x in v if x == x]
        return f"{np.median(v):5.0f} ({len(v)}/{len(rows)})" if v else f"{'-':>5} (0/{len(rows)})"

    print(f"{'median (reached / drones)':>46} " + " ".join(med([r[s] for r in rows]) for s in STAGES)
          + f"  {np.median([r['evals'] for r in rows]):15.1f}")
    print("median per-drone wait, ms: first event -> blob " + med([r["blob"] for r in rows]) + "; "
          + "; ".join(f"{a} -> {b} " + med([r[b] - r[a] for r in rows]) for a, b in zip(STAGES, STAGES[1:])))
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
