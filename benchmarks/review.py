"""The review queue against ground truth: does it point at the 50 ms bins where one-click labels fail?

    python benchmarks/review.py [--seeds 201 202 203 204] [--duration 10] [--drones 3] [--cache /tmp/esuav_review]
                                [--replays DIR] [--set FIELD=VALUE ...] [--verbose]

For each synthetic scene (``esuav synth``, cached in --cache), a simulated annotator places one seed per drone,
at the drone's first visible 50 ms bin (the first millisecond of that bin where the drone has events, at its
true centre plus N(0, 1.5 px) noise per axis, a new UAV per drone), propagates forward to the end and asks for
the review queue (``annotator.review.problems``, the list ``esuav review`` prints).

Bins up to the one holding a drone's seed are not counted (nothing can point before the first seed, and the
seed's own bin is only partly tracked). A drone's bin is *visible* when the drone fires at least --min-events events in it; a visible bin *fails* when
under half of the drone's events carry its UAV's label (recall < 0.5) or under half of the events labelled for
that UAV are the drone's (precision < 0.5). Failing bins of one drone form *episodes* (maximal runs of
consecutive failing visible bins; invisible bins in between do not break a run).

* bin recall: share of failing bins that lie in an episode with a problem of the drone's UAV at most one bin
  before its first bin or inside it, at or before the bin (a person jumping to that problem fixes what follows);
* strict bin recall: share of failing bins with a problem of the UAV within one bin of them;
* episode recall: share of episodes with a problem in them (or one bin before);
* precision: share of problems within one bin of a failing bin of their UAV's drone.

Targets: recall >= 0.9 at precision >= 0.3. The reasons and their thresholds were chosen on scene seeds
101-116 and 121-128; report on other seeds (201-208 and 301-304 reported before, 401-408 fresh: docs/annotator.md).
Every seed is the same kind of scene (``esuav synth --seed S --duration 10 --drones 3``: the default city view,
drone speeds 40-260 px/s, no dashes, clutter on). Prints the time the queue took beside the propagation's (same
run). ``--replays DIR`` keeps each scene's propagated replay (it does not depend on the review's thresholds), so
``--set FIELD=VALUE`` runs of other ``ReviewParams`` re-score in seconds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

BIN_US = 50_000


def scene(cache: Path, seed: int, duration: float, drones: int) -> Path:
    path = cache / f"synth_s{seed}_d{duration:g}_k{drones}.h5"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "dataset.cli", "synth", "--out", str(path), "--seed", str(seed),
                        "--duration", str(duration), "--drones", str(drones), "--json"], check=True,
                       stdout=subprocess.DEVNULL)
    return path


def first_seeds(g: dict, t0: int, width: int, height: int, *, min_events: int, rng) -> list[tuple[int, int, float, float]]:
    """(drone, t_us, x, y) of each drone's first seed (policy in the module docstring)."""
    out = []
    for k in np.unique(g["target"]).tolist():
        s = (g["target"] == k) & (g["n_events"] > 0) & (g["cx"] >= 2) & (g["cx"] <= width - 3) \
            & (g["cy"] >= 2) & (g["cy"] <= height - 3)
        if not s.any():
            continue
        t = g["t_us"][s]
        b = (t - t0) // BIN_US
        per_bin = np.bincount(b, weights=g["n_events"][s])
        vis = np.flatnonzero(per_bin >= min_events)
        if vis.size == 0:
            continue
        j = int(np.flatnonzero(b == vis[0])[0])
        x = float(np.clip(g["cx"][s][j] + rng.normal(0, 1.5), 0, width - 1))
        y = float(np.clip(g["cy"][s][j] + rng.normal(0, 1.5), 0, height - 1))
        out.append((int(k), int(t[j]) + 500, x, y))
    return out


def failing_bins(gt_k, lab, t_ev, t0, n_bins, uav_of, seed_bin, min_events):
    """drone -> (visible bin indices after its seed's bin, failing mask)."""
    b = np.clip((t_ev - t0) // BIN_US, 0, n_bins - 1)
    out = {}
    for k, u in uav_of.items():
        is_d = gt_k == k
        is_u = lab == u
        n_d = np.bincount(b[is_d], minlength=n_bins)
        n_u = np.bincount(b[is_u], minlength=n_bins)
        n_both = np.bincount(b[is_d & is_u], minlength=n_bins)
        vis = np.flatnonzero(n_d >= min_events)
        vis = vis[vis > seed_bin[k]]
        rec = n_both[vis] / n_d[vis]
        prec = np.where(n_u[vis] > 0, n_both[vis] / np.maximum(n_u[vis], 1), 0.0)
        out[k] = (vis, (rec < 0.5) | (prec < 0.5))
    return out


def score(problems, fails, uav_of, t0):
    drone_of = {u: k for k, u in uav_of.items()}
    pbins: dict[int, list[int]] = {}
    for p in problems:
        if p.target in drone_of:
            pbins.setdefault(drone_of[p.target], []).append((p.t_us - t0) // BIN_US)
    n_fail = n_found = n_strict = n_ep = n_ep_found = 0
    fail_sets = {}
    for k, (vis, fail) in fails.items():
        fb = vis[fail]
        fail_sets[k] = set(fb.tolist())
        pb = np.array(sorted(pbins.get(k, [])), np.int64)
        # episodes: consecutive failing entries of the visible-bin list
        runs, cur = [], []
        for i, f in enumerate(fail):
            if f:
                cur.append(int(vis[i]))
            elif cur:
                runs.append(cur)
                cur = []
        if cur:
            runs.append(cur)
        for r in runs:
            n_ep += 1
            inside = pb[(pb >= r[0] - 1) & (pb <= r[-1])]
            if inside.size:
                n_ep_found += 1
            for bb in r:
                n_fail += 1
                if np.any(inside <= bb):
                    n_found += 1
                if np.any(np.abs(pb - bb) <= 1):
                    n_strict += 1
    n_true = 0
    for p in problems:
        k = drone_of.get(p.target)
        bb = (p.t_us - t0) // BIN_US
        if k is not None and any(x in fail_sets.get(k, ()) for x in (bb - 1, bb, bb + 1)):
            n_true += 1
    return dict(failing_bins=n_fail, found=n_found, strict=n_strict, episodes=n_ep, episodes_found=n_ep_found,
                problems=len(problems), true_problems=n_true)


def replay(path: Path, seed: int, min_events: int, cache: Path | None):
    """The propagated replay of a scene after the first seeds: what the review reads, the labels, the ground
    truth. With ``cache`` the replay is kept in ``cache/<scene>.replay.pkl`` (the review's thresholds do not change
    it), so a second run with other review parameters (``--set``) skips the propagation."""
    import pickle

    from dataset.eventfile import EventFile

    from annotator.model import Annotation
    from annotator.review import review_input

    saved = cache / f"{path.stem}.replay.pkl" if cache is not None else None
    if saved is not None and saved.exists():
        with open(saved, "rb") as f:
            return pickle.load(f)
    with EventFile(path) as ef:
        g = {k: np.asarray(v) for k, v in ef.tables["gt_drones"].items()}
        gt_k = ef.read_labels("target")
        ev = ef.read(0, ef.n_events)
    proj = path.with_name(path.stem + ".bench.esuav.json")
    if proj.exists():
        proj.unlink()
    ann = Annotation.open(path, project=proj)
    try:
        src = ann.source
        t0 = src.t_start_us - src.t_start_us % 1000
        rng = np.random.default_rng(seed)
        uav_of, seed_bin = {}, {}
        for k, t_us, x, y in first_seeds(g, t0, src.width, src.height, min_events=min_events, rng=rng):
            tid = ann.add_seed(t_us=t_us, x=x, y=y)
            uav_of[k] = ann.spec.tracker(tid).target
            seed_bin[k] = (t_us - t0) // BIN_US
        ann.wait()
        t = time.perf_counter()
        ann.propagate().wait()
        t_prop = time.perf_counter() - t
        inp = review_input(ann)
        lab = ann.labels(0, src.n_events)
        n_events = int(src.n_events)
    finally:
        ann.close()
        if proj.exists():
            proj.unlink()
    rep = dict(inp={k: v for k, v in inp.__dict__.items() if k != "window"}, x=np.asarray(ev.x), y=np.asarray(ev.y),
               t=np.asarray(ev.t, np.int64), lab=lab, gt=gt_k, uav_of=uav_of, seed_bin=seed_bin, t0=int(t0),
               n_events=n_events, propagate_s=round(t_prop, 2))
    if saved is not None:
        tmp = saved.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            pickle.dump(rep, f, protocol=5)
        tmp.replace(saved)
    return rep


def review_params(changes: list[str]):
    """``ReviewParams`` with ``FIELD=VALUE`` changes (numbers; ``inf`` turns a reason off where it reads so)."""
    from dataclasses import fields, replace

    from tracker.review import ReviewParams

    prm = ReviewParams()
    kinds = {f.name: type(getattr(prm, f.name)) for f in fields(prm) if f.name != "weights"}
    out = {}
    for c in changes:
        name, _, value = c.partition("=")
        if name not in kinds:
            raise SystemExit(f"--set: no review parameter {name!r} (one of {', '.join(sorted(kinds))})")
        kind = kinds[name]
        out[name] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(float(value))
    return replace(prm, **out)


def run_scene(path: Path, seed: int, min_events: int, verbose: bool, replay_cache: Path | None = None, prm=None):
    from tracker.review import ReviewInput, review

    rep = replay(path, seed, min_events, replay_cache)
    x, y, t_ev, lab = rep["x"], rep["y"], rep["t"], rep["lab"]

    def window(a: int, b: int):
        i0, i1 = np.searchsorted(t_ev, [a, b])
        return x[i0:i1], y[i0:i1], lab[i0:i1]

    inp = ReviewInput(window=window, **rep["inp"])
    t = time.perf_counter()
    found = review(inp, prm)
    t_rev = time.perf_counter() - t
    t0, uav_of = rep["t0"], rep["uav_of"]
    fails = failing_bins(rep["gt"], lab, t_ev, t0, inp.n_bins, uav_of, rep["seed_bin"], min_events)
    res = score(found, fails, uav_of, t0)
    res.update(seed=seed, n_events=rep["n_events"], propagate_s=rep["propagate_s"], review_s=round(t_rev, 2))
    if verbose:
        for k, (vis, fail) in fails.items():
            fb = vis[fail].tolist()
            print(f"  drone {k} (UAV {uav_of[k]}): {len(vis)} visible bins, failing: {fb}")
        for p in found:
            print(f"    {p.reason:16s} t={(p.t_us - t0) / 1e3:8.1f} ms bin {(p.t_us - t0) // BIN_US:4d} "
                  f"UAV {p.target} trk {p.tracker} ({p.x:.0f},{p.y:.0f}) score {p.score:.3f}")
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[201, 202, 203, 204])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--drones", type=int, default=3)
    ap.add_argument("--min-events", type=int, default=10, help="drone events that make a bin visible")
    ap.add_argument("--cache", default="/tmp/esuav_review")
    ap.add_argument("--replays", default=None, help="folder keeping each scene's propagated replay (the review's "
                    "thresholds do not change it): a second run re-scores without propagating")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="review parameters (ReviewParams)")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    prm = review_params(args.set)
    rows = []
    for s in args.seeds:
        path = scene(Path(args.cache), s, args.duration, args.drones)
        r = run_scene(path, s, args.min_events, args.verbose,
                      Path(args.replays) if args.replays else None, prm)
        rows.append(r)
        print(f"seed {s}: {r['n_events'] / 1e6:.2f} M events; failing bins {r['failing_bins']} in {r['episodes']} "
              f"episodes; bin recall {r['found'] / max(1, r['failing_bins']):.3f} (strict "
              f"{r['strict'] / max(1, r['failing_bins']):.3f}), episode recall "
              f"{r['episodes_found'] / max(1, r['episodes']):.3f}; precision "
              f"{r['true_problems'] / max(1, r['problems']):.3f} of {r['problems']} problems; review {r['review_s']:.2f} s "
              f"[baseline: propagation {r['propagate_s']:.2f} s]", flush=True)
    tot = {k: sum(r[k] for r in rows) for k in ("failing_bins", "found", "strict", "episodes", "episodes_found",
                                                  "problems", "true_problems")}
    print(f"pooled over seeds {args.seeds}: bin recall {tot['found'] / max(1, tot['failing_bins']):.3f} (strict "
          f"{tot['strict'] / max(1, tot['failing_bins']):.3f}), episode recall "
          f"{tot['episodes_found'] / max(1, tot['episodes']):.3f}, precision "
          f"{tot['true_problems'] / max(1, tot['problems']):.3f} ({tot['problems']} problems, "
          f"{tot['failing_bins']} failing bins)  [targets: recall >= 0.9 at precision >= 0.3]")
    if args.json:
        print(json.dumps({"scenes": rows, "pooled": tot}))
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
