"""Why the simulated annotator clicks: every correction of ``annotator.effort`` classified by its cause.

Runs the policy of ``annotator/effort.py`` on the scenes of ``benchmarks/annotation_effort.py`` (same cache,
same seeds) and, at each click, looks at the failing bin with the labels and the blob trajectories of that
round. Causes (the first that applies):

* ``purity:clutter`` / ``purity:neighbour``: under half of the UAV's labels are the drone's; most of the rest are
  background (clutter) events / another drone's; ``purity:clutter(box)``: as ``purity:clutter``, and inside the
  drone's own true box under half of the events are the drone's, so that no label region holding the drone can
  pass the precision test (only a per-event test could);
* ``recall:neighbour``: most of the drone's missed events carry another UAV's label;
* ``recall:no-blob``: no blob of the UAV has a sample in the bin (ended, or coasting without a blob);
* ``recall:drifted``: the UAV's blobs are all farther than ``2 * max(half size, 6 px)`` from the drone;
* ``recall:dash``: the drone moves faster than 1,500 px/s in the bin;
* ``recall:too-small``: a blob is on the drone but its support covers little of it (the drone's half diagonal
  is larger than twice the support radius of its largest blob);
* ``recall:sparse``: the drone fires under 2 events per millisecond in the bin;
* ``recall:other``.

    python benchmarks/effort_diagnose.py --set tune
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from annotator.effort import EffortPolicy, SimulatedAnnotator  # noqa: E402
from dataset.errors import EsuavError  # noqa: E402
from benchmarks.annotation_effort import SETS, scene  # noqa: E402
from tracker.params import BlobParams  # noqa: E402
from tracker.uav.options import UavOptions  # noqa: E402
from tracker.uav.state import auto_target, is_auto_id  # noqa: E402
from tracker.uav.tracker import make_tracker  # noqa: E402


def fp_breakdown(ann: SimulatedAnnotator, make) -> dict[str, int]:
    """Replays the annotator's final seeds (``tracker.replay.SeededRun``) and splits the false-positive labels
    (background events labelled with a UAV) by the blob that took the event: ``auto`` (an automatic blob),
    ``seeded``, ``support`` (inside a support, taken by no blob: ambiguous or outside every gate)."""
    from tracker.project import TrackerSeed
    from tracker.replay import SeededRun, run_seed

    seeds = [run_seed(TrackerSeed(t["id"], t["target"], t["t_us"], t["x"], t["y"], t["end_us"]), 1)
             for t in ann.trackers]
    run = SeededRun(make(1), [x for x in seeds if x is not None])
    out = collections.Counter()
    per_auto: collections.Counter = collections.Counter()
    hits: collections.Counter = collections.Counter()
    first: dict[int, tuple] = {}
    step = 1 << 18
    for a in range(0, ann.ev.size, step):
        r = run.feed(ann.ev.slice(a, min(a + step, ann.ev.size)))
        sm = run.tracker.samples(clear=True)
        for b, t, x, y in zip(sm["blob_id"].tolist(), sm["t_us"].tolist(), sm["x"].tolist(), sm["y"].tolist()):
            if b not in first:
                first[b] = (t, x, y)
        g = ann.gt[a:a + step]
        asg_all = np.asarray(r.assign)
        lab = np.asarray(r.label).astype(bool) & (g == 0)
        asg = asg_all[lab]
        auto = is_auto_id(asg) & (asg > 0)
        out["auto"] += int(np.count_nonzero(auto))
        out["seeded"] += int(np.count_nonzero((asg > 0) & ~is_auto_id(asg)))
        out["support"] += int(np.count_nonzero(asg <= 0))
        per_auto.update(asg[auto].tolist())
        ok = (g > 0) & (asg_all > 0) & is_auto_id(asg_all)
        hits.update(asg_all[ok].tolist())
    top = [(b, n, hits.get(b, 0), first.get(b)) for b, n in per_auto.most_common(6)]
    out_d = dict(out)
    out_d["top_auto"] = [f"id {b % (1 << 20)} of UAV {auto_target(b)}: {n} clutter / {h} drone events, first sample "
                         + (f"{f[0] / 1e3:.0f} ms ({f[1]:.0f}, {f[2]:.0f})" if f else "?") for b, n, h, f in top]
    return out_d


class DiagnosingAnnotator(SimulatedAnnotator):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.diag: list[dict] = []
        self.sg = math.sqrt(BlobParams().support_gate)

    def _blob_target(self, ids: np.ndarray) -> np.ndarray:
        tmap = {t["id"]: t["target"] for t in self.trackers}
        return np.array([auto_target(i) if i >= (1 << 40) else tmap.get(int(i), 0) for i in ids.tolist()], np.int64)

    def box_purity(self, d: int, rows: np.ndarray, i0: int, i1: int) -> float:
        """Share of the drone's events among all events of ``[i0, i1)`` inside the drone's true box at each
        event's millisecond: the best precision that any label region holding the whole drone can reach."""
        g = self.gd
        t = self.ev.t[i0:i1]
        k = np.clip(np.searchsorted(g["t_us"][rows], t), 0, rows.size - 1)
        r = rows[k]
        x, y = self.ev.x[i0:i1], self.ev.y[i0:i1]
        inb = (x >= g["x0"][r]) & (x <= g["x1"][r]) & (y >= g["y0"][r]) & (y <= g["y1"][r])
        n = int(np.count_nonzero(inb))
        return float(np.count_nonzero(inb & (self.gt[i0:i1] == d))) / n if n else 1.0

    def _click(self, d, b, c, lab):
        p = self.policy
        lo, hi = self.t0 + b * p.bin_us, self.t0 + (b + 1) * p.bin_us
        i0, i1 = self.src.index_range(lo, hi)
        gt, lb = self.gt[i0:i1], lab[i0:i1]
        nd, nh, nu = int(c["n_drone"][b]), int(c["n_hit"][b]), int(c["n_uav"][b])
        rec = nh / nd if nd else 1.0
        prec = nh / nu if nu else 1.0
        g = self.gd
        rows = np.flatnonzero((g["target"] == d) & (g["t_us"] >= lo) & (g["t_us"] < hi))
        speed = float(np.median(np.hypot(g["vx"][rows], g["vy"][rows]))) if rows.size else 0.0
        half = (float(np.median(np.hypot(g["x1"][rows] - g["x0"][rows], g["y1"][rows] - g["y0"][rows]))) / 2
                if rows.size else 0.0)
        rate = nd / (p.bin_us / 1000)
        # blob samples of this UAV in the bin
        n_blob = n_auto = 0
        dmin, lmax = 1e9, 0.0
        for blk in self.engine.blocks_overlapping(lo, hi):
            s = blk.samples
            if not s:
                continue
            m = (s["t_us"] >= lo) & (s["t_us"] < hi)
            if not m.any():
                continue
            ids = s["blob_id"][m]
            tg = self._blob_target(ids)
            mine = tg == d
            if not mine.any():
                continue
            uid = np.unique(ids[mine])
            n_blob += uid.size
            n_auto += int(np.count_nonzero(is_auto_id(uid)))
            tt = s["t_us"][m][mine]
            xs, ys = s["x"][m][mine], s["y"][m][mine]
            ll = np.maximum(s["l1"][m][mine], s["l2"][m][mine])
            k = np.clip(np.searchsorted(g["t_us"][rows], tt), 0, max(rows.size - 1, 0))
            if rows.size:
                dd = np.hypot(xs - g["cx"][rows][k], ys - g["cy"][rows][k])
                dmin = min(dmin, float(dd.min()))
            lmax = max(lmax, float(ll.max()))
        if nd >= p.min_events and nu >= p.min_events and prec < p.precision:
            other = lb == d
            n_clut = int(np.count_nonzero(other & (gt == 0)))
            n_nb = int(np.count_nonzero(other & (gt > 0) & (gt != d)))
            cause = "purity:clutter" if n_clut >= n_nb else "purity:neighbour"
            if cause == "purity:clutter" and rows.size and self.box_purity(d, rows, i0, i1) < p.precision:
                cause = "purity:clutter(box)"
        elif nd < p.min_events and prec < p.precision:
            cause = "purity:clutter(invisible)"
        else:
            miss = (gt == d) & (lb != d)
            stolen = int(np.count_nonzero(miss & (lb > 0)))
            if stolen > 0.5 * max(1, int(miss.sum())):
                cause = "recall:neighbour"
            elif n_blob == 0:
                cause = "recall:no-blob"
            elif dmin > 2 * max(half, 6.0):
                cause = "recall:drifted"
            elif speed > 1500:
                cause = "recall:dash"
            elif half > 2 * self.sg * lmax:
                cause = "recall:too-small"
            elif rate < 2:
                cause = "recall:sparse"
            else:
                cause = "recall:other"
        click = super()._click(d, b, c, lab)
        self.diag.append(dict(drone=d, bin=b, t_ms=lo / 1e3, kind=click.kind, cause=cause, rec=rec, prec=prec,
                              n_drone=nd, rate=rate, speed=speed, half=half, n_blob=n_blob, n_auto=n_auto,
                              dmin=dmin, lmax=lmax))
        return click


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", choices=sorted(SETS), default="tune")
    ap.add_argument("--scenes")
    ap.add_argument("--mode", default="uav")
    ap.add_argument("--cache", default=os.path.join(os.environ.get("ESUAV_CACHE", os.path.expanduser("~/.cache/esuav")),
                                                    "effort"))
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args()
    scenes = ([(k, int(s)) for k, s in (p.split(":") for p in args.scenes.split(","))] if args.scenes
              else SETS[args.set])
    total = collections.Counter()
    for kind, seed in scenes:
        ev, gt, gd, w, h = scene(kind, seed, 10.0, 2, args.cache)
        drones = [int(d) for d in np.unique(gt[gt > 0])]
        uavs = {d: UavOptions(enabled=(args.mode == "uav")) for d in drones}
        def make(dr, w=w, h=h, uavs=uavs):
            return make_tracker(width=w, height=h, params=BlobParams(), direction=dr, uavs=uavs)

        ann = DiagnosingAnnotator(ev, gt, gd, width=w, height=h, policy=EffortPolicy(), rng_seed=seed,
                                  make_tracker=make)
        res = ann.run()
        cnt = collections.Counter(x["cause"] for x in ann.diag)
        total.update(cnt)
        try:
            fp = fp_breakdown(ann, make)
        except EsuavError as e:  # the policy's tracker ids may repeat after a removed tracker (annotator.effort)
            fp = {"n/a": str(e)}
        top = fp.pop("top_auto", [])
        print(f"{kind}:{seed} {args.mode}: {res.corrections} corrections, {res.per_drone_second:.3f}/drone-s, "
              f"IoU {res.iou:.3f}, FP {res.fp_rate:.2e} (false-positive labels by taker {fp}): "
              f"{dict(cnt.most_common())}", flush=True)
        for line in top:
            print("      " + line)
        if args.verbose:
            for x in ann.diag:
                print(f"   d{x['drone']} {x['t_ms']:8.0f} ms {x['kind']:>6} {x['cause']:<18} rec {x['rec']:.2f} "
                      f"prec {x['prec']:.2f} ev/ms {x['rate']:5.1f} v {x['speed']:6.0f} half {x['half']:4.1f} "
                      f"blobs {x['n_blob']}({x['n_auto']} auto) dmin {x['dmin']:6.1f} lmax {x['lmax']:4.1f}")
    print("all:", dict(total.most_common()))


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
