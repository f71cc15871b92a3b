"""Annotation effort: a simulated careful annotator that corrects the labels of a scene with ground truth, and
the figures of what it took (``benchmarks/annotation_effort.py``; a review-queue benchmark can reuse the bins).

The policy, exactly (``EffortPolicy`` holds its numbers):

1. Seed each drone once, at its first *visible* 50 ms bin: at the first millisecond of that bin at which the
   drone has at least ``seed_min_events`` events (``gt_drones``), at its true centre plus N(0, 1.5 px) noise per
   axis (clipped to the sensor), as UAV ``target = drone id``.
2. Replay (the annotator's checkpointed propagation, ``annotator.propagation.PropagationEngine``, i.e. the code of
   ``esuav label``).
3. Walk each drone's 50 ms bins in time order. A bin is *visible* when the drone has at least ``min_events``
   events in it; it *fails* when it is visible and the recall of the drone's events (labelled with its UAV) is
   below 0.5, or when the UAV has at least ``min_events`` labelled events in it and under half of them are the
   drone's. At the first failing bin not tried before, click once (the bin is then tried):

   * *partly covered* (recall >= ``covered_recall`` and precision >= 0.5): add a blob tracker of that UAV at
     the centre of the missed drone events: the mean position and median time of the first ``click_events``
     missed events of the bin;
   * *lost or drifted* (otherwise) and the drone visible: re-seed: the UAV's latest tracker ends at the bin start
     and a new tracker of the UAV starts there, at the drone's true centre plus 1.5 px noise;
   * drifted while the drone is not visible: end the UAV's trackers that are still open at the bin start.

   One click per drone per round; then replay and walk again; stop when no drone has an untried failing bin.

Figures: corrections (clicks after each drone's first seed) per visible drone-second (visible bins x 50 ms),
the final per-event IoU and Pd of ``label`` (any UAV) against the truth, and the per-event false-positive
rate (events labelled although they belong to no drone, over all events of no drone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dataset.events import Events
from tracker.project import TrackerSeed
from tracker.replay import run_seed

BIN_US = 50_000


@dataclass(frozen=True)
class EffortPolicy:
    """The simulated annotator's numbers (module docstring)."""

    bin_us: int = BIN_US
    min_events: int = 20          # a bin is visible / checked for precision with this many events
    seed_min_events: int = 3      # events in a millisecond of the first visible bin to seed at it
    recall: float = 0.5
    precision: float = 0.5
    covered_recall: float = 0.1   # "part of the drone still covered"
    click_noise_px: float = 1.5
    click_events: int = 20
    max_rounds: int = 400


def bin_counts(gt_target: np.ndarray, t_us: np.ndarray, lab_target: np.ndarray, drones, *, t0_us: int,
               n_bins: int, bin_us: int = BIN_US) -> dict[int, dict[str, np.ndarray]]:
    """Per drone and bin: ``n_drone`` (its events), ``n_hit`` (those labelled with its UAV, target = drone id),
    ``n_uav`` (events labelled with its UAV). Bins ``[t0 + k bin_us, t0 + (k+1) bin_us)``."""
    b = np.clip((np.asarray(t_us) - t0_us) // bin_us, 0, n_bins - 1).astype(np.int64)
    out = {}
    for d in drones:
        mine = gt_target == d
        lab = lab_target == d
        out[int(d)] = {"n_drone": np.bincount(b[mine], minlength=n_bins),
                       "n_hit": np.bincount(b[mine & lab], minlength=n_bins),
                       "n_uav": np.bincount(b[lab], minlength=n_bins)}
    return out


def failing_bins(c: dict[str, np.ndarray], policy: EffortPolicy = EffortPolicy()) -> tuple[np.ndarray, np.ndarray]:
    """``(failing, visible)`` boolean arrays over the bins of one drone's :func:`bin_counts`."""
    nd, nh, nu = c["n_drone"], c["n_hit"], c["n_uav"]
    visible = nd >= policy.min_events
    with np.errstate(invalid="ignore", divide="ignore"):
        rec = np.where(nd > 0, nh / np.maximum(nd, 1), 1.0)
        prec = np.where(nu > 0, nh / np.maximum(nu, 1), 1.0)
    fail = (visible & (rec < policy.recall)) | ((nu >= policy.min_events) & (prec < policy.precision))
    return fail, visible


@dataclass
class Click:
    drone: int
    bin: int
    kind: str  # "seed", "add", "reseed", "end"
    t_us: int
    x: float | None = None
    y: float | None = None


class MemorySource:
    """An in-memory event source with the interface the propagation engine reads (``annotator.source``)."""

    def __init__(self, events: Events, width: int, height: int) -> None:
        self.events = events
        self.width, self.height = int(width), int(height)
        self.n_events = int(events.size)
        self.t_start_us = int(events.t[0])
        self.t_end_us = int(events.t[-1])

    def index_range(self, t0: int, t1: int) -> tuple[int, int]:
        t = self.events.t
        return int(np.searchsorted(t, t0, side="left")), int(np.searchsorted(t, t1, side="left"))

    def read(self, i0: int, i1: int) -> Events:
        return self.events.slice(i0, i1)


@dataclass
class EffortResult:
    clicks: list[Click] = field(default_factory=list)
    rounds: int = 0
    visible_s: float = 0.0
    corrections: int = 0
    iou: float = 0.0
    pd: float = 0.0
    fp_rate: float = 0.0
    per_drone: dict = field(default_factory=dict)
    inter: int = 0   # event counts behind iou, pd, fp_rate (for pooling)
    union: int = 0
    n_gt: int = 0
    n_fp: int = 0
    n_neg: int = 0

    @property
    def per_drone_second(self) -> float:
        return self.corrections / self.visible_s if self.visible_s > 0 else 0.0


class SimulatedAnnotator:
    """Runs the policy on one scene.

    Args:
        events: the scene's events; gt_target: int per event (drone id, 0 none); gt_drones: the scene's
            per-millisecond truth table (``t_us, target, cx, cy, n_events``).
        make_tracker: ``direction -> tracker`` (e.g. ``tracker.uav.tracker.make_tracker`` with the layer on/off).
        rng_seed: the click-noise seed.
    """

    def __init__(self, events: Events, gt_target: np.ndarray, gt_drones: dict, *, width: int, height: int,
                 make_tracker, policy: EffortPolicy = EffortPolicy(), rng_seed: int = 0,
                 block_us: int = 200_000) -> None:
        from annotator.propagation import PropagationEngine

        self.ev = events
        self.gt = np.asarray(gt_target)
        self.gd = {k: np.asarray(v) for k, v in gt_drones.items()}
        self.W, self.H = int(width), int(height)
        self.policy = policy
        self.rng = np.random.default_rng(rng_seed)
        self.src = MemorySource(events, width, height)
        self.engine = PropagationEngine(self.src, make_tracker, direction=1, block_us=block_us)
        self.t0 = self.src.t_start_us
        self.n_bins = int((self.src.t_end_us - self.t0) // policy.bin_us + 1)
        self.drones = [int(d) for d in np.unique(self.gt[self.gt > 0])]
        self.trackers: list[dict] = []  # id, target, t_us, x, y, end_us
        self._n_ids = 0  # tracker ids are never reused (a removed tracker's id would otherwise come back)
        self.tried: dict[int, set] = {d: set() for d in self.drones}

    # -- truth helpers -----------------------------------------------------------------------------
    def _centre(self, drone: int, t_us: int) -> tuple[float, float]:
        g = self.gd
        sel = np.flatnonzero(g["target"] == drone)
        k = sel[np.argmin(np.abs(g["t_us"][sel] - t_us))]
        nx, ny = self.rng.normal(0.0, self.policy.click_noise_px, 2)
        return (float(np.clip(g["cx"][k] + nx, 0, self.W - 1)),
                float(np.clip(g["cy"][k] + ny, 0, self.H - 1)))

    def _labels(self) -> np.ndarray:
        out = np.zeros(self.ev.size, np.int32)
        idx, tgt = self.engine.labels(0, self.ev.size)
        out[idx] = tgt
        return out

    # -- edits -------------------------------------------------------------------------------------
    def _push(self) -> None:
        seeds = [run_seed(TrackerSeed(t["id"], t["target"], t["t_us"], t["x"], t["y"], t["end_us"]), 1)
                 for t in self.trackers]
        self.engine.set_seeds([s for s in seeds if s is not None])

    def _add(self, drone: int, t_us: int, x: float, y: float) -> None:
        self._n_ids += 1
        self.trackers.append({"id": self._n_ids, "target": drone, "t_us": int(t_us), "x": x, "y": y,
                              "end_us": None})

    def _end_latest(self, drone: int, t_us: int, *, all_open: bool = False) -> None:
        mine = [t for t in self.trackers if t["target"] == drone]
        if not mine:
            return
        todo = mine if all_open else [max(mine, key=lambda t: (t["t_us"], t["id"]))]
        for t in todo:
            if t["end_us"] is not None and t["end_us"] <= t_us:
                continue
            if t_us <= t["t_us"]:
                self.trackers.remove(t)
            else:
                t["end_us"] = int(t_us)

    def seed_all(self) -> list[Click]:
        """Step 1 of the policy."""
        p = self.policy
        g = self.gd
        clicks = []
        counts = bin_counts(self.gt, self.ev.t, np.zeros(self.ev.size, np.int32), self.drones, t0_us=self.t0,
                            n_bins=self.n_bins, bin_us=p.bin_us)
        for d in self.drones:
            vis = np.flatnonzero(counts[d]["n_drone"] >= p.min_events)
            if vis.size == 0:
                continue
            b = int(vis[0])
            lo, hi = self.t0 + b * p.bin_us, self.t0 + (b + 1) * p.bin_us
            rows = np.flatnonzero((g["target"] == d) & (g["t_us"] >= lo - 1000) & (g["t_us"] < hi)
                                  & (g["n_events"] >= p.seed_min_events) & (g["cx"] >= 0) & (g["cx"] <= self.W - 1)
                                  & (g["cy"] >= 0) & (g["cy"] <= self.H - 1))
            t_us = int(max(g["t_us"][rows[0]], lo)) if rows.size else lo
            x, y = self._centre(d, t_us)
            self._add(d, t_us, x, y)
            clicks.append(Click(d, b, "seed", t_us, x, y))
            self.tried[d].add(b)
        self._push()
        return clicks

    def _click(self, d: int, b: int, c: dict, lab: np.ndarray) -> Click:
        p = self.policy
        lo = self.t0 + b * p.bin_us
        nd, nh, nu = int(c["n_drone"][b]), int(c["n_hit"][b]), int(c["n_uav"][b])
        rec = nh / nd if nd else 1.0
        prec = nh / nu if nu else 1.0
        visible = nd >= p.min_events
        if visible and rec >= p.covered_recall and prec >= p.precision:
            i0, i1 = self.src.index_range(lo, lo + p.bin_us)
            miss = np.flatnonzero((self.gt[i0:i1] == d) & (lab[i0:i1] != d))[:p.click_events] + i0
            x = float(np.mean(self.ev.x[miss]))
            y = float(np.mean(self.ev.y[miss]))
            t_us = int(np.median(self.ev.t[miss]))
            self._add(d, t_us, x, y)
            return Click(d, b, "add", t_us, x, y)
        if visible:
            x, y = self._centre(d, lo)
            self._end_latest(d, lo)
            self._add(d, lo, x, y)
            return Click(d, b, "reseed", lo, x, y)
        self._end_latest(d, lo, all_open=True)
        return Click(d, b, "end", lo)

    def run(self) -> EffortResult:
        """The whole policy; returns the figures."""
        p = self.policy
        res = EffortResult()
        res.clicks = self.seed_all()
        while res.rounds < p.max_rounds:
            res.rounds += 1
            self.engine.run(self.engine.tau_of(self.src.t_end_us))
            lab = self._labels()
            counts = bin_counts(self.gt, self.ev.t, lab, self.drones, t0_us=self.t0, n_bins=self.n_bins,
                                bin_us=p.bin_us)
            clicked = False
            for d in self.drones:
                fail, _ = failing_bins(counts[d], p)
                for b in np.flatnonzero(fail).tolist():
                    if b in self.tried[d]:
                        continue
                    self.tried[d].add(b)
                    res.clicks.append(self._click(d, b, counts[d], lab))
                    clicked = True
                    break
            if not clicked:
                break
            self._push()
        self.engine.run(self.engine.tau_of(self.src.t_end_us))
        lab = self._labels()
        counts = bin_counts(self.gt, self.ev.t, lab, self.drones, t0_us=self.t0, n_bins=self.n_bins,
                            bin_us=p.bin_us)
        vis_bins = 0
        for d in self.drones:
            fail, vis = failing_bins(counts[d], p)
            n_clicks = sum(1 for c in res.clicks if c.drone == d)
            res.per_drone[d] = {"visible_s": float(vis.sum() * p.bin_us * 1e-6), "clicks": n_clicks,
                                "failing_bins_left": int(fail.sum())}
            vis_bins += int(vis.sum())
        res.visible_s = vis_bins * p.bin_us * 1e-6
        res.corrections = sum(1 for c in res.clicks if c.kind != "seed")
        pred = lab > 0
        gt = self.gt > 0
        inter = int(np.count_nonzero(pred & gt))
        union = int(np.count_nonzero(pred | gt))
        res.inter, res.union, res.n_gt = inter, union, int(gt.sum())
        res.n_fp, res.n_neg = int(np.count_nonzero(pred & ~gt)), int(np.count_nonzero(~gt))
        res.iou = inter / union if union else 1.0
        res.pd = inter / res.n_gt if res.n_gt else 1.0
        res.fp_rate = res.n_fp / max(1, res.n_neg)
        return res
