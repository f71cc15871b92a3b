"""Detector proposals as seeds, against ground truth and against seeding by hand.

    python benchmarks/proposals.py [--seeds 501 502 503] [--duration 3] [--drones 3] [--cache /tmp/esuav_proposals]
                                   [--lag-ms MS]

For each synthetic scene (``esuav synth``, cached in --cache) two annotations are made and propagated forward
to the end:

* **proposals**: the ASUMOT detector (the proposals' configuration, packaged verifier; ``--lag-ms`` replaces its
  fixed-lag smoothing, ``annotator.proposals.PROPOSAL_LAG_US``, 0: the causal detector) runs over the recording
  (``annotator.proposals.Proposals.detect``) and every proposal is accepted, one new UAV each (clicks: run,
  accept all, propagate = 3);
* **by hand**: the simulated annotator of ``benchmarks/review.py`` clicks once per drone at its first visible
  50 ms bin (true centre + N(0, 1.5 px), a new UAV per drone) and propagates (clicks: drones + 1).

Per drone, a 50 ms bin is *visible* when the drone fires at least --min-events events in it, and *covered* when
at least half of those events carry a UAV label; its *identity* in a covered bin is the UAV labelling most of
them. Reported: coverage (covered / visible bins, pooled over drones), identities per drone (distinct UAVs over
its covered bins; 1 is ideal), label precision (share of labelled events that are drone events), proposals and
clicks. The seeds are used for nothing else (the detector was tuned on 10-13 and 20-23, evaluated on 101-104
and 301; the review benchmark uses 201-204).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BIN_US = 50_000


def measure(ann, gt_target, t_ev, t0, min_events):
    lab = ann.labels(0, ann.source.n_events)
    b = (t_ev - t0) // BIN_US
    vis = cov = 0
    ids = []
    for k in np.unique(gt_target[gt_target > 0]).tolist():
        d = gt_target == k
        bins = b[d]
        labs = lab[d]
        seen = set()
        for j in np.unique(bins).tolist():
            m = bins == j
            if m.sum() < min_events:
                continue
            vis += 1
            lj = labs[m]
            if np.mean(lj > 0) >= 0.5:
                cov += 1
                u, c = np.unique(lj[lj > 0], return_counts=True)
                seen.add(int(u[np.argmax(c)]))
        ids.append(len(seen))
    prec = float(np.mean(gt_target[lab > 0] > 0)) if (lab > 0).any() else float("nan")
    return {"coverage": cov / max(1, vis), "visible_bins": vis, "ids_per_drone": float(np.mean(ids)) if ids else 0.0,
            "precision": prec, "n_labelled": int((lab > 0).sum())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[501, 502, 503])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--min-events", type=int, default=20)
    ap.add_argument("--cache", default="/tmp/esuav_proposals")
    ap.add_argument("--lag-ms", type=float, default=None)
    args = ap.parse_args()

    from benchmarks.review import first_seeds, scene
    from dataset.eventfile import EventFile

    from annotator.model import Annotation
    from annotator.proposals import Proposals, default_detector, detector_key

    make, key = default_detector, None
    if args.lag_ms is not None:
        lag = int(round(args.lag_ms * 1000))
        make, key = functools.partial(default_detector, lag_us=lag), detector_key(lag_us=lag)

    rows = []
    for seed in args.seeds:
        path = scene(Path(args.cache), seed, args.duration, args.drones)
        with EventFile(path) as ef:
            t_ev = ef.read().t
            gt_target = ef.read_labels("target")
            g = ef.tables["gt_drones"]
            w, h = ef.info.width, ef.info.height
        t0 = int(t_ev[0])
        for mode in ("proposals", "by hand"):
            proj = Path(args.cache) / f"s{seed}_{mode.replace(' ', '_')}.esuav.json"
            for p in (proj, proj.with_name(proj.name[:-5] + ".proposals.json")):
                p.unlink(missing_ok=True)
            ann = Annotation.open(path, project=proj)
            t = time.perf_counter()
            if mode == "proposals":
                props = Proposals(ann, make_detector=make, key=key)
                job = props.detect()
                job.wait()
                if job.state != "done":
                    raise SystemExit(f"detector: {job.state} {props.message}")
                t_det = time.perf_counter() - t
                n_prop = len(props.items)
                if n_prop:
                    props.accept_all()
                clicks = 3
            else:
                t_det = 0.0
                rng = np.random.default_rng(seed)
                seeds = first_seeds(g, min(t0, int(g["t_us"].min())), w, h, min_events=args.min_events, rng=rng)
                for _, ts, x, y in seeds:
                    ann.add_seed(t_us=min(ts, ann.source.t_end_us), x=x, y=y)
                n_prop = 0
                clicks = len(seeds) + 1
            t = time.perf_counter()
            ann.propagate()
            ann.wait()
            t_prop = time.perf_counter() - t
            m = measure(ann, gt_target, t_ev, t0, args.min_events)
            ann.close()
            rows.append({"seed": seed, "mode": mode, "proposals": n_prop, "clicks": clicks, **m,
                         "detect_s": t_det, "propagate_s": t_prop})
            r = rows[-1]
            print(f"seed {seed} {mode:9s}: coverage {r['coverage']:.3f} of {r['visible_bins']} bins, "
                  f"ids/drone {r['ids_per_drone']:.2f}, precision {r['precision']:.3f}, {r['proposals']} proposals, "
                  f"{r['clicks']} clicks, detect {t_det:.1f} s, propagate {t_prop:.1f} s", flush=True)
    print("\n| mode | coverage | ids per drone | precision | clicks per scene | proposals per scene |")
    print("|---|---|---|---|---|---|")
    for mode in ("proposals", "by hand"):
        rs = [r for r in rows if r["mode"] == mode]
        vis = sum(r["visible_bins"] for r in rs)
        cov = sum(r["coverage"] * r["visible_bins"] for r in rs) / max(1, vis)
        print(f"| {mode} | {cov:.3f} | {np.mean([r['ids_per_drone'] for r in rs]):.2f} | "
              f"{np.nanmean([r['precision'] for r in rs]):.3f} | {np.mean([r['clicks'] for r in rs]):.1f} | "
              f"{np.mean([r['proposals'] for r in rs]):.1f} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
