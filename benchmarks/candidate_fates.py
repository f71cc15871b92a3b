"""How the candidates that start on drones end: promoted, or lost (and why), with the verifier's confidences.

    python benchmarks/candidate_fates.py SCENE.h5 [SCENE.h5 ...] [--tiny] [--set FIELD=VALUE ...]

Each scene runs through :class:`tracker.detector.pipeline.Detector` (defaults, or ``--set`` changes) in 1 ms
slices. A candidate is *on a drone* when, at the first control step that sees it, its centre lies in a true drone's
box padded by 4 px (``tracks/gt_drones``, rows within 40 ms; as ``benchmarks/drone_latency.py`` matches). After
every control step each such candidate is followed until it is VALID (promoted) or no longer live; a lost one
is counted under the core's loss reason (``tracker.state.LOST_REASONS``: ``out_of_frame``, ``degenerate``, ...),
``removed`` split into ``rejected`` (deleted by the verification step: all of its buffer below
``reject_threshold``, or never promoted after 2B verifications) and ``timed out`` (the candidate time-out of the
lifecycle step). Printed: the counts, and for the lost ones the
quantiles of the verifier confidences they had been given (those verified at least once), their age (ms) and
their events.
"""

from __future__ import annotations

import os
import sys
from collections import Counter

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [_HERE, os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


def fates(scene: str, cfg) -> tuple[Counter, list[np.ndarray], list[float], list[int]]:
    """(end counts, the confidences of each lost candidate, their ages ms, their events) of ``scene``."""
    from dataset.eventfile import EventFile
    from drone_latency import drone_boxes, feed_ms, on_a_drone
    from tracker.detector.pipeline import Detector
    from tracker.state import CANDIDATE, LOST, LOST_REASONS, VALID

    with EventFile(scene) as ef:
        ev = ef.read()
        boxes = drone_boxes(ef.tables["gt_drones"])
        W, H = ef.info.width, ef.info.height
    det = Detector(width=W, height=H, config=cfg)
    control = det._control
    verify = det._verify
    rejected: set[int] = set()   # blob ids the verification step deleted

    def verify_seen(t_b):
        s = det.trk.state
        live = np.flatnonzero(s.status == CANDIDATE)
        verify(t_b)
        rejected.update(s.blob_id[live[s.status[live] == LOST]].tolist())

    det._verify = verify_seen
    ends: Counter = Counter()
    confs: list[np.ndarray] = []
    ages: list[float] = []
    events: list[int] = []
    watch: dict[int, dict] = {}
    seen: set[int] = set()

    def watched(t_b):
        s, ds = det.trk.state, det.state
        control(t_b)
        for bid, w in list(watch.items()):
            i = w["slot"]
            if s.blob_id[i] == bid and s.status[i] == VALID:
                ends["promoted"] += 1
            elif s.blob_id[i] == bid and s.status[i] == CANDIDATE:
                w["conf"] = ds.conf[i, :min(int(ds.n_conf[i]), ds.conf.shape[1])].copy()
                w["events"] = int(s.n_events[i])
                continue
            else:
                lost = s.blob_id[i] == bid and s.status[i] == LOST
                why = LOST_REASONS.get(int(s.reason[i]), "?") if lost else "slot reused"
                if why == "removed":
                    why = "rejected" if bid in rejected else "timed out"
                ends[why] += 1
                confs.append(w["conf"])
                ages.append((t_b - w["t0"]) / 1000)
                events.append(w["events"])
            del watch[bid]
        for i in np.flatnonzero(s.status == CANDIDATE).tolist():
            bid = int(s.blob_id[i])
            if bid not in seen:
                seen.add(bid)
                if on_a_drone(boxes, float(s.x[i, 0]), float(s.x[i, 1]), t_b):
                    watch[bid] = {"slot": i, "t0": t_b, "conf": np.zeros(0), "events": int(s.n_events[i])}

    det._control = watched
    feed_ms(det, ev)
    return ends, confs, ages, events


def main() -> int:
    from drone_latency import parse_scene_args

    args, cfg = parse_scene_args(__doc__)
    ends: Counter = Counter()
    confs, ages, events = [], [], []
    for scene in args.scenes:
        e, c, a, n = fates(scene, cfg)
        ends += e
        confs += c
        ages += a
        events += n
    q = [0.1, 0.25, 0.5, 0.75, 0.9]
    print(f"candidates on drones: {sum(ends.values())}; " + ", ".join(f"{k} {v}" for k, v in ends.most_common()))
    verified = [c for c in confs if c.size]
    print(f"lost: {len(confs)}, of them verified at least once: {len(verified)}")
    if verified:
        allc = np.concatenate(verified)
        best = np.array([c.max() for c in verified])
        print("their confidences, quantiles 0.1 / 0.25 / 0.5 / 0.75 / 0.9:", np.round(np.quantile(allc, q), 3))
        print("the best confidence of each, same quantiles:", np.round(np.quantile(best, q), 3))
    if confs:
        print("age at the end, ms, same quantiles:", np.round(np.quantile(ages, q), 1))
        print("events at the end, same quantiles:", np.quantile(events, q))
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
