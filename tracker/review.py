"""The review queue: where a replayed annotation probably went wrong, ranked, as a pure function of the replay.

Input (:class:`ReviewInput`): the project's trackers, the blob trajectory samples of the replay (one row per
tracker per millisecond, the ``blob_tracks`` table of ``esuav label``), the labelled events per UAV in bins of
``bin_us`` (50 ms), and a reader of the events of a time window with their UAV labels. Output: a list of
:class:`Problem` (``t_us``, place ``x, y`` px, UAV ``target``, ``tracker`` or None, ``reason``, ``score``), the
``esuav review --json`` contract (docs/annotator.md, "Review queue and timeline"), most suspect first.

Each reason is one detector function ``detector(inp, prm) -> list[Problem]`` in :data:`DETECTORS`; a new reason
(for instance one that reads UAV-level state) is one more function in that list. Scores are comparable across
reasons: each is a strength in [0, 1] (how far the signal is past its threshold, squashed by
``s = 1 - exp(-excess)``) times the reason's weight in :attr:`ReviewParams.weights`.

Notation: ``r(l) = sqrt(support_gate) * l`` px is a blob's support radius along a principal axis of scale ``l``;
``R_k = max(r(l1), r(l2))`` of tracker ``k``. Times are us, positions px, velocities px/s.

A UAV's blobs are its project trackers and the automatic blobs the UAV layer spawned for it (ids from
:func:`tracker.uav.state.auto_id`, UAV from :func:`tracker.uav.state.auto_target`; docs/tracker.md, "UAV
layer"): the UAV-level reasons (gap, loss of the last blob, rate, unlabelled blobs, overlap, split) read both;
a problem at an automatic blob names no tracker (``tracker`` None).

* ``lost``: a tracker stops (its last sample at ``t_L``) before its end, before the end of what was
  propagated and more than ``border_px`` + R inside the sensor, and in the ``lost_look_us`` after ``t_L``
  unlabelled events keep arriving within ``max(lost_radius_px, 2 R)`` of where it was heading,
  ``p(t_L) + v (t - t_L)`` (speed capped at ``lost_max_speed``): ``n_near >= lost_min_events`` and
  ``n_near >= lost_bg_factor * n_bg`` (``n_bg`` = the count that density of unlabelled events over the whole
  sensor would put in that disc). A loss at the border is reported only with the same evidence.
  An automatic blob's end is a loss only when no other blob of its UAV is alive within ``lost_handover_us``
  after it and its UAV's seeds have not all ended.
* ``gap``: consecutive alive spans of one UAV (any of its blobs) more than ``gap_us`` apart.
* ``size-jump``: the support area ``l1 l2`` of a tracker changes by a factor over ``size_factor`` between the
  medians of the ``jump_half_us`` before and after ``t`` (the first time of each such stretch).
* ``size-growth`` (off unless ``grow_factor`` is finite): ``R(t) > grow_factor min R`` over the last
  ``grow_window_us`` and ``R(t) - min R >= grow_min_px``.
* ``speed-jump``: ``|v_after - v_before| > max(speed_jump_abs, speed_jump_rel |v_before|)``; with
  ``speed_from_positions`` the velocities are the blob's displacement over ``[t - h, t]`` and ``[t, t + h]``
  (``h = jump_half_us``) divided by the time, else medians of the filter's velocity as for the size.
* ``overlap``: the support discs of trackers of two UAVs intersect: ``|p_a - p_b| < R_a + R_b``.
* ``split``: two blobs of one UAV alive at the same millisecond (tested every ``split_every_us``) with
  ``|p_a - p_b| - R_a - R_b > split_px``; placed at the newer blob.
* ``rate-rise``: while a UAV has a blob alive, its labelled events in a bin exceed ``rise_factor`` times the
  median of its last ``rise_history`` bins (every bin with ``rate_min_level`` events counts, so a lasting rise
  becomes the level) and the level by ``rise_min_excess``; placed at the UAV's newest blob.
* ``rate-drop``: while a UAV has a tracker alive, its labelled events in a bin fall below ``rate_drop`` times
  its running level (the median of its last ``rate_history`` bins that held at least ``rate_min_level``
  events); one problem per drop, at its first bin.
* ``unlabelled-blob``: within ``blob_search_px`` of a UAV's tracker (or of where it was last, with a radius
  growing by ``blob_search_speed`` px/s since), the unlabelled events of a bin form a compact cluster: at least
  ``blob_min_events`` events on at least ``blob_min_pixels`` distinct pixels inside a disc of ``blob_radius_px``,
  and ``blob_bg_factor`` times what the background density gives there, outside every support of the UAV.
  While the UAV has blobs alive, the search also covers where one of its blobs ended ``tau`` ago (up to
  ``far_ended_keep_us``), carried on at its last velocity (speed capped at ``lost_max_speed``), ``p_e + v tau``
  with radius ``blob_search_px + |v| tau / 4``, when every blob alive is farther from that point than the radius
  plus its support radius (the UAV was handed to something else and its drone flies on unlabelled;
  ``blob_search_far_ended``). A cluster found in consecutive bins is one problem, listed again every
  ``blob_repeat_us`` while it lasts (0: once).
* ``jump`` (off unless ``jump_px`` is finite): an automatic blob of a UAV starts farther than
  ``jump_px + R_a + R_b + jump_speed dt`` from every other blob of the UAV seen in the second before
  (``dt``: since that blob's sample nearest the start); placed at its start, and listed again every
  ``jump_repeat_us`` (if > 0) while the UAV has a blob alive and no newer seed.

The ranking sorts by score, then time; problems of one UAV and reason closer than ``merge_us`` are merged
into the strongest (the earliest on ties).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Protocol

import numpy as np

from tracker.project import TrackerSeed
from tracker.uav.state import AUTO_ID_BASE, auto_target

BIN_US = 50_000
REASONS = ("lost", "gap", "size-jump", "speed-jump", "overlap", "rate-drop", "rate-rise", "size-growth",
           "split", "jump", "unlabelled-blob")


@dataclass(frozen=True)
class Problem:
    """One suspected problem: time us, place px, UAV, tracker (None: no single tracker), reason, score."""

    t_us: int
    x: float
    y: float
    target: int
    tracker: int | None
    reason: str
    score: float

    def to_json(self) -> dict:
        d = asdict(self)
        d["x"], d["y"], d["score"] = round(float(self.x), 2), round(float(self.y), 2), round(float(self.score), 4)
        return d


class EventWindow(Protocol):
    def __call__(self, t0_us: int, t1_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, target)`` of the events with ``t0_us <= t < t1_us`` (target 0 = unlabelled)."""


@dataclass
class ReviewInput:
    """What the review reads of a replay.

    Attributes:
        width, height: sensor, px. t_start_us, t_end_us: recording span, us.
        done: ``[(t0, t1), ...]`` time ranges (us) the replay covered (forward and backward).
        trackers: the project's trackers.
        tracks: trajectory samples, columns ``blob_id, t_us, x, y, vx, vy, l1, l2`` (one row per tracker per ms).
        bin_t0: start of bin 0, us; bin_us: bin length, us.
        counts: UAV id -> labelled events per bin (int64 array, one entry per bin).
        window: event reader (:class:`EventWindow`).
        support_gate, border_px: the tracker's parameters (squared Mahalanobis radius; frame border, px).
    """

    width: int
    height: int
    t_start_us: int
    t_end_us: int
    done: list[tuple[int, int]]
    trackers: list[TrackerSeed]
    tracks: dict[str, np.ndarray]
    bin_t0: int
    bin_us: int
    counts: dict[int, np.ndarray]
    window: EventWindow
    support_gate: float = 9.21
    border_px: float = 0.0

    def covered(self, t_us: int) -> bool:
        return any(a <= t_us < b for a, b in self.done)

    @property
    def n_bins(self) -> int:
        return max(1, -(-(self.t_end_us + 1 - self.bin_t0) // self.bin_us))


@dataclass(frozen=True, kw_only=True)
class ReviewParams:
    """Thresholds of the detectors (see the module docstring; us, px, px/s, factors)."""

    lost_look_us: int = 300_000
    lost_radius_px: float = 12.0
    lost_max_speed: float = 2000.0
    lost_min_events: int = 12
    lost_bg_factor: float = 4.0
    gap_us: int = 100_000
    size_factor: float = 3.0
    jump_half_us: int = 30_000
    speed_jump_abs: float = 400.0
    speed_jump_rel: float = 1.5
    rate_drop: float = 0.3
    rate_history: int = 10
    rate_min_level: float = 20.0
    blob_search_px: float = 60.0
    blob_search_speed: float = 300.0
    blob_search_max_px: float = 250.0
    blob_keep_us: int = 2_000_000
    blob_radius_px: float = 6.0
    blob_min_events: int = 15
    blob_min_pixels: int = 6
    blob_bg_factor: float = 6.0
    merge_us: int = 150_000
    lost_handover_us: int = 20_000
    speed_from_positions: bool = True
    grow_factor: float = float("inf")
    split_px: float = 30.0
    split_every_us: int = 5_000
    grow_window_us: int = 1_000_000
    grow_min_px: float = 4.0
    rise_factor: float = 2.0
    rise_history: int = 10
    rise_min_excess: float = 60.0
    blob_repeat_us: int = 500_000
    blob_search_far_ended: bool = True
    far_ended_keep_us: int = 1_000_000
    jump_px: float = float("inf")
    jump_speed: float = 400.0
    jump_repeat_us: int = 0
    weights: dict = field(default_factory=lambda: {
        "lost": 1.0, "gap": 0.9, "unlabelled-blob": 0.8, "rate-drop": 0.7, "rate-rise": 0.65, "size-growth": 0.55,
        "split": 0.6, "jump": 0.6, "overlap": 0.6, "size-jump": 0.5, "speed-jump": 0.4})


def _strength(excess: float) -> float:
    return float(1.0 - math.exp(-max(0.0, excess)))


# -- trajectories ---------------------------------------------------------------------------------------------
@dataclass
class Span:
    """One stretch of a tracker's life: samples ``[i0, i1)`` of its rows, times ``t0 .. t1`` us."""

    tracker: int
    target: int
    t0: int
    t1: int
    rows: np.ndarray  # indices into ReviewInput.tracks


def tracker_rows(inp: ReviewInput) -> dict[int, np.ndarray]:
    """Row indices of each tracker's samples, in time order."""
    bid = np.asarray(inp.tracks.get("blob_id", np.empty(0, np.int64)))
    t = np.asarray(inp.tracks.get("t_us", np.empty(0, np.int64)))
    if bid.size == 0:
        return {}
    order = np.lexsort((t, bid))
    b = bid[order]
    cuts = np.flatnonzero(np.diff(b)) + 1
    return {int(bid[g[0]]): g for g in np.split(order, cuts)}


def blob_target(inp: ReviewInput, blob_id: int) -> int:
    """The UAV of a blob of the replay: a project tracker's target, or the UAV an automatic blob of the UAV
    layer belongs to (its id encodes it, :func:`tracker.uav.state.auto_target`); 0 for neither."""
    if blob_id >= AUTO_ID_BASE:
        return int(auto_target(blob_id))
    for k in inp.trackers:
        if k.id == blob_id:
            return int(k.target)
    return 0


def is_auto(blob_id: int | None) -> bool:
    """Whether a blob id is an automatic blob of the UAV layer (not a tracker of the project)."""
    return blob_id is not None and int(blob_id) >= AUTO_ID_BASE


def spans(inp: ReviewInput, *, max_gap_us: int = 2_000, auto: bool = False) -> list[Span]:
    """Alive stretches of every tracker (samples no more than ``max_gap_us`` apart); ``auto``: of the UAV
    layer's automatic blobs too (``Span.tracker`` is then their blob id)."""
    targets = {k.id: k.target for k in inp.trackers}
    t = np.asarray(inp.tracks.get("t_us", np.empty(0, np.int64)))
    out = []
    for tid, rows in tracker_rows(inp).items():
        if tid not in targets:
            if not (auto and tid >= AUTO_ID_BASE):
                continue
            targets[tid] = int(auto_target(tid))
        ts = t[rows]
        cuts = np.flatnonzero(np.diff(ts) > max_gap_us) + 1
        for g in np.split(rows, cuts):
            out.append(Span(tid, targets[tid], int(t[g[0]]), int(t[g[-1]]), g))
    out.sort(key=lambda s: (s.t0, s.tracker))
    return out


def support_radius(l1, l2, gate: float):
    return np.sqrt(gate) * np.maximum(np.asarray(l1, np.float64), np.asarray(l2, np.float64))


def end_reason(inp: ReviewInput, span: Span, trk: TrackerSeed) -> str:
    """Why a span ends: ``ended`` (its end), ``not-propagated`` (end of the replay), ``out_of_frame``, ``lost``."""
    t1 = span.t1
    if trk.end_us is not None and t1 + 2_000 >= trk.end_us:
        return "ended"
    if t1 + 2_000 >= inp.t_end_us or not inp.covered(t1 + 2_000):
        return "not-propagated"
    j = span.rows[-1]
    x, y = float(inp.tracks["x"][j]), float(inp.tracks["y"][j])
    r = float(support_radius(inp.tracks["l1"][j], inp.tracks["l2"][j], 1.0))
    b = inp.border_px + max(2.0, r)
    if x < b or y < b or x > inp.width - 1 - b or y > inp.height - 1 - b:
        return "out_of_frame"
    return "lost"


# -- detectors ------------------------------------------------------------------------------------------------
def _near_count(x, y, cx, cy, r) -> int:
    return int(np.count_nonzero((x - cx) ** 2 + (y - cy) ** 2 <= r * r))


def detect_lost(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """Trackers that stop while events keep arriving where they were heading."""
    info = {k.id: k for k in inp.trackers}
    tr = inp.tracks
    out = []
    area = float(inp.width * inp.height)
    step = inp.bin_us
    all_spans = spans(inp, auto=True)
    for sp in all_spans:
        if sp.tracker in info:
            why = end_reason(inp, sp, info[sp.tracker])
        else:  # an automatic blob: a loss only where the UAV's last blob stops before its seeds' ends
            if any(o.target == sp.target and o is not sp and o.t0 <= sp.t1 + prm.lost_handover_us and o.t1 > sp.t1
                   for o in all_spans):
                continue
            seeds = [k for k in inp.trackers if k.target == sp.target]
            if seeds and all(k.end_us is not None and k.end_us <= sp.t1 + 2_000 for k in seeds):
                continue
            why = end_reason(inp, sp, TrackerSeed(id=sp.tracker, target=sp.target, t_us=sp.t0, x=0.0, y=0.0))
        if why not in ("lost", "out_of_frame"):
            continue
        j = sp.rows[-1]
        x0, y0 = float(tr["x"][j]), float(tr["y"][j])
        vx, vy = float(tr["vx"][j]), float(tr["vy"][j])
        sp_v = math.hypot(vx, vy)
        if sp_v > prm.lost_max_speed:
            vx, vy = vx * prm.lost_max_speed / sp_v, vy * prm.lost_max_speed / sp_v
        r0 = max(prm.lost_radius_px, 2.0 * float(support_radius(tr["l1"][j], tr["l2"][j], inp.support_gate)))
        best = 0.0
        best_t = None
        best_xy = (x0, y0)
        for a in range(sp.t1, min(sp.t1 + prm.lost_look_us, inp.t_end_us), step):
            b = min(a + step, inp.t_end_us + 1)
            if not inp.covered(a):
                break
            ex, ey, et = inp.window(a, b)
            free = et == 0
            if not free.any():
                continue
            ex, ey = ex[free].astype(np.float64), ey[free].astype(np.float64)
            dt = (0.5 * (a + b) - sp.t1) * 1e-6
            cx, cy = x0 + vx * dt, y0 + vy * dt
            r = r0 + 0.25 * math.hypot(vx, vy) * dt
            n = _near_count(ex, ey, cx, cy, r)
            n_bg = ex.size * math.pi * r * r / area
            if n < prm.lost_min_events:
                continue
            ratio = n / max(n_bg, 0.5)
            if ratio < prm.lost_bg_factor:
                continue
            s = _strength(math.log(ratio / prm.lost_bg_factor) + (n - prm.lost_min_events) / prm.lost_min_events)
            if s > best:
                best, best_t, best_xy = s, a, (cx, cy)
        if best_t is None:
            continue
        out.append(Problem(sp.t1, best_xy[0], best_xy[1], sp.target, None if is_auto(sp.tracker) else sp.tracker,
                           "lost", prm.weights["lost"] * max(best, 0.05)))
    return out


def detect_gap(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """Stretches of a UAV's time with no tracker alive between two that are."""
    out = []
    by_uav: dict[int, list[Span]] = {}
    for sp in spans(inp, auto=True):
        by_uav.setdefault(sp.target, []).append(sp)
    tr = inp.tracks
    for uav, ss in by_uav.items():
        ss.sort(key=lambda s: s.t0)
        reach, last = ss[0].t1, ss[0]
        for s in ss[1:]:
            if s.t0 - reach > prm.gap_us:
                j = last.rows[-1]
                excess = (s.t0 - reach - prm.gap_us) / prm.gap_us
                out.append(Problem(reach, float(tr["x"][j]), float(tr["y"][j]), uav, None, "gap",
                                   prm.weights["gap"] * max(0.05, _strength(1.0 + excess))))
            if s.t1 > reach:
                reach, last = s.t1, s
    return out


def _medians(t: np.ndarray, v: np.ndarray, half_us: int, every: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At every ``every``-th sample: median of ``v`` over ``[t - half, t)`` and ``[t, t + half)``."""
    if t.size < 4:
        return np.empty(0, np.int64), np.empty(0), np.empty(0)
    idx = np.arange(0, t.size, every)
    lo = np.searchsorted(t, t[idx] - half_us)
    hi = np.searchsorted(t, t[idx] + half_us)
    ok = (idx - lo >= 5) & (hi - idx >= 5) & (t[idx] - t[lo] >= half_us * 0.6) & (t[np.maximum(hi - 1, 0)] - t[idx] >= half_us * 0.6)
    idx, lo, hi = idx[ok], lo[ok], hi[ok]
    if v.ndim == 1:
        before = np.array([np.median(v[a:b]) for a, b in zip(lo, idx)])
        after = np.array([np.median(v[a:b]) for a, b in zip(idx, hi)])
    else:
        before = np.array([np.median(v[a:b], axis=0) for a, b in zip(lo, idx)]).reshape(-1, v.shape[1])
        after = np.array([np.median(v[a:b], axis=0) for a, b in zip(idx, hi)]).reshape(-1, v.shape[1])
    return idx, before, after


def _first_of_runs(flag: np.ndarray) -> np.ndarray:
    if flag.size == 0:
        return np.empty(0, np.int64)
    f = flag.astype(np.int8)
    return np.flatnonzero(np.diff(np.concatenate([[0], f])) == 1)


def detect_size_jump(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    tr = inp.tracks
    out = []
    for sp in spans(inp):
        rows = sp.rows
        t = tr["t_us"][rows]
        area = np.asarray(tr["l1"][rows], np.float64) * np.asarray(tr["l2"][rows], np.float64)
        idx, a0, a1 = _medians(t, area, prm.jump_half_us)
        if idx.size == 0:
            continue
        ratio = np.maximum(a1 / np.maximum(a0, 1e-6), a0 / np.maximum(a1, 1e-6))
        flag = ratio > prm.size_factor
        for k in _first_of_runs(flag):
            run_end = k
            while run_end + 1 < flag.size and flag[run_end + 1]:
                run_end += 1
            m = k + int(np.argmax(ratio[k:run_end + 1]))
            j = rows[idx[m]]
            s = _strength(math.log(ratio[m] / prm.size_factor) * 2 + 0.3)
            out.append(Problem(int(t[idx[m]]), float(tr["x"][j]), float(tr["y"][j]), sp.target, sp.tracker,
                               "size-jump", prm.weights["size-jump"] * s))
    return out


def detect_size_growth(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """A blob's support radius grows slowly past ``grow_factor`` times its smallest value of the last
    ``grow_window_us`` (and by at least ``grow_min_px``): it is taking in a neighbour or clutter."""
    tr = inp.tracks
    out = []
    if not math.isfinite(prm.grow_factor):
        return out
    for sp in spans(inp, auto=True):
        rows = sp.rows[::5]
        if rows.size < 4:
            continue
        t = np.asarray(tr["t_us"][rows])
        r = support_radius(tr["l1"][rows], tr["l2"][rows], inp.support_gate)
        lo = np.searchsorted(t, t - prm.grow_window_us)
        # running minimum over the window (a plain loop over the 5-ms samples: spans are short)
        rmin = np.array([r[a:i + 1].min() for i, a in enumerate(lo)])
        flag = (r > prm.grow_factor * rmin) & (r - rmin >= prm.grow_min_px) & (t - t[0] >= prm.grow_window_us // 4)
        for k in _first_of_runs(flag):
            j = rows[k]
            s = _strength(2.0 * math.log(r[k] / (prm.grow_factor * rmin[k])) + 0.3)
            out.append(Problem(int(t[k]), float(tr["x"][j]), float(tr["y"][j]), sp.target,
                               None if is_auto(sp.tracker) else sp.tracker, "size-growth",
                               prm.weights["size-growth"] * s))
    return out


def _displacement_speeds(t: np.ndarray, x: np.ndarray, y: np.ndarray, half_us: int, every: int = 5):
    """At every ``every``-th sample ``i``: the mean velocity (px/s) over ``[t_i - half, t_i]`` and over
    ``[t_i, t_i + half]`` from the positions at the ends (samples at least 0.6 half apart on each side)."""
    if t.size < 4:
        return np.empty(0, np.int64), np.empty((0, 2)), np.empty((0, 2))
    idx = np.arange(0, t.size, every)
    lo = np.searchsorted(t, t[idx] - half_us)
    hi = np.minimum(np.searchsorted(t, t[idx] + half_us, side="right") - 1, t.size - 1)
    dt0 = (t[idx] - t[lo]) * 1e-6
    dt1 = (t[hi] - t[idx]) * 1e-6
    ok = (dt0 >= 0.6 * half_us * 1e-6) & (dt1 >= 0.6 * half_us * 1e-6)
    idx, lo, hi, dt0, dt1 = idx[ok], lo[ok], hi[ok], dt0[ok], dt1[ok]
    v0 = np.stack([(x[idx] - x[lo]) / dt0, (y[idx] - y[lo]) / dt0], axis=1)
    v1 = np.stack([(x[hi] - x[idx]) / dt1, (y[hi] - y[idx]) / dt1], axis=1)
    return idx, v0, v1


def detect_speed_jump(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    tr = inp.tracks
    out = []
    for sp in spans(inp):
        rows = sp.rows
        t = tr["t_us"][rows]
        if prm.speed_from_positions:  # the blob's own displacement over the half windows (not the filter's v)
            idx, v0, v1 = _displacement_speeds(t, np.asarray(tr["x"][rows], np.float64),
                                               np.asarray(tr["y"][rows], np.float64), prm.jump_half_us)
        else:
            v = np.stack([np.asarray(tr["vx"][rows], np.float64), np.asarray(tr["vy"][rows], np.float64)], axis=1)
            idx, v0, v1 = _medians(t, v, prm.jump_half_us)
        if idx.size == 0:
            continue
        dv = np.hypot(*(v1 - v0).T)
        thr = np.maximum(prm.speed_jump_abs, prm.speed_jump_rel * np.hypot(*v0.T))
        flag = dv > thr
        for k in _first_of_runs(flag):
            run_end = k
            while run_end + 1 < flag.size and flag[run_end + 1]:
                run_end += 1
            m = k + int(np.argmax((dv / thr)[k:run_end + 1]))
            j = rows[idx[m]]
            s = _strength(math.log(dv[m] / thr[m]) * 2 + 0.3)
            out.append(Problem(int(t[idx[m]]), float(tr["x"][j]), float(tr["y"][j]), sp.target, sp.tracker,
                               "speed-jump", prm.weights["speed-jump"] * s))
    return out


def detect_overlap(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    tr = inp.tracks
    targets = {k.id: k.target for k in inp.trackers}
    if tr.get("t_us") is None or tr["t_us"].size == 0:
        return []
    t = np.asarray(tr["t_us"])
    bid = np.asarray(tr["blob_id"])
    tg = np.array([targets.get(int(b), 0) if int(b) < AUTO_ID_BASE else int(auto_target(int(b))) for b in bid]) \
        if bid.size else np.empty(0, int)
    rad = support_radius(tr["l1"], tr["l2"], inp.support_gate)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    cuts = np.flatnonzero(np.diff(ts)) + 1
    active: dict[tuple[int, int], int] = {}  # pair -> last overlapping t
    out = []
    for g in np.split(order, cuts):
        if g.size < 2 or np.unique(tg[g]).size < 2:
            continue
        x = np.asarray(tr["x"][g], np.float64)
        y = np.asarray(tr["y"][g], np.float64)
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        lim = rad[g][:, None] + rad[g][None, :]
        hit = (d < lim) & (tg[g][:, None] != tg[g][None, :]) & (tg[g][:, None] > 0) & (tg[g][None, :] > 0)
        now = int(t[g[0]])
        for a, b in zip(*np.nonzero(np.triu(hit, 1))):
            ia, ib = g[a], g[b]
            key = tuple(sorted((int(bid[ia]), int(bid[ib]))))
            prev = active.get(key)
            active[key] = now
            if prev is not None and now - prev <= prm.merge_us:
                continue
            s = _strength(2.0 * (1.0 - d[a, b] / lim[a, b]) + 0.3)
            for i in (ia, ib):
                out.append(Problem(now, float(0.5 * (x[a] + x[b])), float(0.5 * (y[a] + y[b])), int(tg[i]),
                                   None if is_auto(int(bid[i])) else int(bid[i]), "overlap",
                                   prm.weights["overlap"] * s))
    return out


def detect_split(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """Two blobs of one UAV alive at once with their supports more than ``split_px`` apart,
    ``|p_a - p_b| - R_a - R_b > split_px``: one of them follows something else (placed at the newer one)."""
    tr = inp.tracks
    if not math.isfinite(prm.split_px) or tr.get("t_us") is None or tr["t_us"].size == 0:
        return []
    t = np.asarray(tr["t_us"])
    bid = np.asarray(tr["blob_id"])
    targets = {k.id: k.target for k in inp.trackers}
    tg = np.array([targets.get(int(b), 0) if int(b) < AUTO_ID_BASE else int(auto_target(int(b))) for b in bid])
    rad = support_radius(tr["l1"], tr["l2"], inp.support_gate)
    first_t: dict[int, int] = {}
    for b in np.unique(bid).tolist():
        first_t[int(b)] = int(t[bid == b].min())
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.flatnonzero(np.diff(ts, prepend=ts[0] - 1) != 0)  # first row of each time
    step = max(1, int(prm.split_every_us // 1000))
    groups = np.split(order, keep[1:])
    out = []
    last: dict[int, int] = {}
    for g in groups[::step]:
        if g.size < 2:
            continue
        for uav in np.unique(tg[g]).tolist():
            if uav <= 0:
                continue
            m = g[tg[g] == uav]
            if m.size < 2:
                continue
            x = np.asarray(tr["x"][m], np.float64)
            y = np.asarray(tr["y"][m], np.float64)
            gap = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]) - rad[m][:, None] - rad[m][None, :]
            a, b = np.unravel_index(int(np.argmax(gap)), gap.shape)
            if gap[a, b] <= prm.split_px:
                continue
            now = int(t[m[0]])
            prev = last.get(uav)
            last[uav] = now
            if prev is not None and now - prev <= prm.merge_us:
                continue
            i = m[a] if first_t[int(bid[m[a]])] >= first_t[int(bid[m[b]])] else m[b]
            s = _strength(math.log(gap[a, b] / prm.split_px) + 0.3)
            out.append(Problem(now, float(tr["x"][i]), float(tr["y"][i]), int(uav),
                               None if is_auto(int(bid[i])) else int(bid[i]), "split", prm.weights["split"] * s))
    return out


def detect_jump(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """An automatic blob of a UAV starts far from where the UAV was: its distance to the nearest other blob of
    the UAV alive then, or to where the UAV's last blob ended (``dt`` before), exceeds
    ``jump_px + R_a + R_b + jump_speed dt``: the UAV layer handed the UAV to something else. With
    ``jump_repeat_us`` > 0 the problem is listed again every ``jump_repeat_us`` (at the UAV's newest blob) while
    no new seed of the UAV starts and the UAV has a blob alive (the person has not fixed it)."""
    tr = inp.tracks
    if not math.isfinite(prm.jump_px) or tr.get("t_us") is None or tr["t_us"].size == 0:
        return []
    by_uav: dict[int, list[Span]] = {}
    for sp in spans(inp, auto=True):
        by_uav.setdefault(sp.target, []).append(sp)
    seeds_t = {}
    for k in inp.trackers:
        seeds_t.setdefault(int(k.target), []).append(int(k.t_us))

    def rad(j: int) -> float:
        return float(support_radius(tr["l1"][j], tr["l2"][j], inp.support_gate))

    out = []
    for uav, ss in by_uav.items():
        ss.sort(key=lambda q: (q.t0, q.tracker))
        jumps = []
        for i, sp in enumerate(ss):
            if not is_auto(sp.tracker):
                continue
            j0 = sp.rows[0]
            x0, y0, r0 = float(tr["x"][j0]), float(tr["y"][j0]), rad(j0)
            best = None  # smallest excess over the gate among the UAV's earlier blobs
            for o in ss[:i]:
                if o.t1 < sp.t0 - 1_000_000:
                    continue
                ts = tr["t_us"][o.rows]
                c = int(np.clip(np.searchsorted(ts, sp.t0), 0, o.rows.size - 1))
                jo = o.rows[c]
                dt = max(0.0, (sp.t0 - int(ts[c])) * 1e-6)
                d = math.hypot(float(tr["x"][jo]) - x0, float(tr["y"][jo]) - y0)
                gate = prm.jump_px + r0 + rad(jo) + prm.jump_speed * dt
                e = d / gate
                best = e if best is None else min(best, e)
            if best is not None and best > 1.0:
                jumps.append((sp, best))
        for sp, e in jumps:
            j0 = sp.rows[0]
            sc = prm.weights["jump"] * _strength(math.log(e) + 0.3)
            out.append(Problem(sp.t0, float(tr["x"][j0]), float(tr["y"][j0]), uav, None, "jump", sc))
            if prm.jump_repeat_us <= 0:
                continue
            fixed = min([t for t in seeds_t.get(uav, []) if t > sp.t0], default=None)
            t_next = sp.t0 + prm.jump_repeat_us
            while fixed is None or t_next < fixed:
                now = [q for q in ss if q.t0 <= t_next <= q.t1]
                if not now or t_next > inp.t_end_us:
                    break
                q = max(now, key=lambda q: (q.t0, q.tracker))
                i = int(np.clip(np.searchsorted(tr["t_us"][q.rows], t_next), 0, q.rows.size - 1))
                j = q.rows[i]
                out.append(Problem(int(t_next), float(tr["x"][j]), float(tr["y"][j]), uav,
                                   None if is_auto(q.tracker) else q.tracker, "jump", sc * 0.9))
                t_next += prm.jump_repeat_us
    return out


def _uav_position(inp: ReviewInput, rows_by_trk: dict[int, np.ndarray], uav: int, t_us: int):
    """Position px of a UAV at ``t_us``: its alive tracker sample nearest in time (None: none within 50 ms)."""
    tr = inp.tracks
    best = None
    for kid, rows in rows_by_trk.items():
        if blob_target(inp, kid) != uav:
            continue
        ts = tr["t_us"][rows]
        i = int(np.clip(np.searchsorted(ts, t_us), 0, ts.size - 1))
        for c in (i - 1, i):
            if 0 <= c < ts.size:
                d = abs(int(ts[c]) - t_us)
                if best is None or d < best[0]:
                    best = (d, rows[c], kid)
    if best is None:
        return None
    return best


def detect_rate_drop(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    tr = inp.tracks
    rows_by = tracker_rows(inp)
    out = []
    alive_bins: dict[int, np.ndarray] = {}
    for sp in spans(inp, auto=True):
        a = np.zeros(inp.n_bins, bool) if sp.target not in alive_bins else alive_bins[sp.target]
        k0 = max(0, (sp.t0 - inp.bin_t0) // inp.bin_us)
        k1 = min(inp.n_bins - 1, (sp.t1 - inp.bin_t0) // inp.bin_us)
        a[k0:k1 + 1] = True
        alive_bins[sp.target] = a
    for uav, alive in alive_bins.items():
        c = np.asarray(inp.counts.get(uav, np.zeros(inp.n_bins, np.int64)), np.float64)
        hist: list[float] = []
        in_drop = False
        was_alive = False
        for k in range(inp.n_bins):
            t_k = inp.bin_t0 + k * inp.bin_us
            if not inp.covered(t_k) or not inp.covered(min(t_k + inp.bin_us - 1, inp.t_end_us)):
                in_drop = False
                continue
            if not alive[k] and not was_alive:
                continue
            level = float(np.median(hist[-prm.rate_history:])) if len(hist) >= 3 else None
            if level is not None and c[k] < prm.rate_drop * level:
                if not in_drop:
                    pos = _uav_position(inp, rows_by, uav, t_k + inp.bin_us // 2)
                    if pos is not None and pos[0] <= 500_000:
                        j = pos[1]
                        s = _strength(2.0 * (1.0 - c[k] / (prm.rate_drop * level)) + 0.2)
                        out.append(Problem(int(t_k), float(tr["x"][j]), float(tr["y"][j]), uav, None, "rate-drop",
                                           prm.weights["rate-drop"] * s))
                    in_drop = True
            else:
                in_drop = False
                if c[k] >= prm.rate_min_level:
                    hist.append(float(c[k]))
            was_alive = alive[k]
    return out


def detect_rate_rise(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    """A UAV's labelled events jump well above their running level: its blobs took on something else (clutter,
    a neighbour, a second object next to the drone). Placed at the UAV's newest blob alive then."""
    tr = inp.tracks
    out = []
    by_uav: dict[int, list[Span]] = {}
    for sp in spans(inp, auto=True):
        by_uav.setdefault(sp.target, []).append(sp)
    for uav, ss in by_uav.items():
        alive = np.zeros(inp.n_bins, bool)
        for sp in ss:
            k0 = max(0, (sp.t0 - inp.bin_t0) // inp.bin_us)
            k1 = min(inp.n_bins - 1, (sp.t1 - inp.bin_t0) // inp.bin_us)
            alive[k0:k1 + 1] = True
        c = np.asarray(inp.counts.get(uav, np.zeros(inp.n_bins, np.int64)), np.float64)
        hist: list[float] = []
        in_rise = False
        for k in range(inp.n_bins):
            t_k = inp.bin_t0 + k * inp.bin_us
            if not alive[k] or not inp.covered(t_k) or not inp.covered(min(t_k + inp.bin_us - 1, inp.t_end_us)):
                in_rise = False
                continue
            level = float(np.median(hist[-prm.rise_history:])) if len(hist) >= 3 else None
            if level is not None and c[k] > prm.rise_factor * level and c[k] - level >= prm.rise_min_excess:
                if not in_rise:
                    mid = t_k + inp.bin_us // 2
                    now = [sp for sp in ss if sp.t0 <= t_k + inp.bin_us and sp.t1 >= t_k]
                    sp = max(now, key=lambda q: (q.t0, q.tracker))
                    i = int(np.clip(np.searchsorted(tr["t_us"][sp.rows], mid), 0, sp.rows.size - 1))
                    j = sp.rows[i]
                    s = _strength(2.0 * math.log(c[k] / (prm.rise_factor * level)) + 0.3)
                    out.append(Problem(int(t_k), float(tr["x"][j]), float(tr["y"][j]), uav,
                                       None if is_auto(sp.tracker) else sp.tracker, "rate-rise",
                                       prm.weights["rate-rise"] * s))
                    in_rise = True
            else:
                in_rise = False
            if c[k] >= prm.rate_min_level:  # a lasting rise becomes the running level
                hist.append(float(c[k]))
    return out


def _compact_cluster(x: np.ndarray, y: np.ndarray, radius: float):
    """The densest disc of ``radius`` px among the events: (count, distinct pixels, cx, cy)."""
    if x.size == 0:
        return 0, 0, 0.0, 0.0
    cell = max(1.0, radius)
    cx = np.floor(x / cell).astype(np.int64)
    cy = np.floor(y / cell).astype(np.int64)
    key = cx * 100_003 + cy
    u, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    # 2x2-cell sums approximate a disc of the radius: take the best cell's neighbourhood
    best_n, best_c = -1, None
    ux, uy = u // 100_003, u % 100_003
    lut = dict(zip(u.tolist(), cnt.tolist()))
    for i in np.argsort(-cnt)[:8]:
        n = sum(lut.get((ux[i] + a) * 100_003 + (uy[i] + b), 0) for a in (-1, 0, 1) for b in (-1, 0, 1))
        if n > best_n:
            best_n, best_c = n, (ux[i], uy[i])
    sel = (np.abs(cx - best_c[0]) <= 1) & (np.abs(cy - best_c[1]) <= 1)
    mx, my = float(np.mean(x[sel])), float(np.mean(y[sel]))
    d = (x - mx) ** 2 + (y - my) ** 2 <= (radius * 1.5) ** 2
    n = int(np.count_nonzero(d))
    pix = int(np.unique(x[d].astype(np.int64) * 100_003 + y[d].astype(np.int64)).size)
    if n:
        mx, my = float(np.mean(x[d])), float(np.mean(y[d]))
    return n, pix, mx, my


def detect_unlabelled_blob(inp: ReviewInput, prm: ReviewParams) -> list[Problem]:
    tr = inp.tracks
    sps = spans(inp, auto=True)
    if not sps:
        return []
    out = []
    area = float(inp.width * inp.height)
    last_hit: dict[int, int] = {}
    reported: dict[int, int] = {}
    for k in range(inp.n_bins):
        a = inp.bin_t0 + k * inp.bin_us
        b = a + inp.bin_us
        if not inp.covered(a):
            continue
        mid = a + inp.bin_us // 2
        # where each UAV is (alive) or was last (within blob_keep_us)
        where: dict[int, list[tuple[float, float, float, bool, int]]] = {}
        for sp in sps:
            if sp.t0 > b:
                continue
            if sp.t1 >= a:
                i = int(np.clip(np.searchsorted(tr["t_us"][sp.rows], mid), 0, sp.rows.size - 1))
                j = sp.rows[i]
                r = float(support_radius(tr["l1"][j], tr["l2"][j], inp.support_gate))
                where.setdefault(sp.target, []).append((float(tr["x"][j]), float(tr["y"][j]), r, True, sp.tracker))
            elif mid - sp.t1 <= prm.blob_keep_us:
                j = sp.rows[-1]
                r = float(support_radius(tr["l1"][j], tr["l2"][j], inp.support_gate))
                where.setdefault(sp.target, []).append((float(tr["x"][j]), float(tr["y"][j]), r, False,
                                                         -(mid - sp.t1), float(tr["vx"][j]), float(tr["vy"][j])))
        if not where:
            continue
        ex, ey, et = inp.window(a, b)
        free = et == 0
        fx, fy = ex[free].astype(np.float64), ey[free].astype(np.float64)
        dens = fx.size / area
        for uav, spots in where.items():
            alive = [s for s in spots if s[3]]
            if alive:
                search = [(s[0], s[1], prm.blob_search_px + s[2]) for s in alive]
                if prm.blob_search_far_ended:
                    # where a blob of the UAV ended, when every blob alive now is farther from it than the UAV
                    # could have flown since (the UAV jumped to something else): search there too
                    for e in spots:
                        if e[3]:
                            continue
                        gone = -e[4] * 1e-6
                        if gone > prm.far_ended_keep_us * 1e-6:
                            continue
                        v = math.hypot(e[5], e[6])
                        f = min(1.0, prm.lost_max_speed / v) if v > 0 else 1.0
                        px, py = e[0] + e[5] * f * gone, e[1] + e[6] * f * gone
                        reach = prm.blob_search_px + 0.25 * v * f * gone
                        if all(math.hypot(s[0] - px, s[1] - py) > reach + s[2] for s in alive):
                            search.append((px, py, min(prm.blob_search_max_px, reach)))
            else:
                lost_for = min(-s[4] for s in spots) * 1e-6
                search = [(s[0], s[1], min(prm.blob_search_max_px, prm.blob_search_px + prm.blob_search_speed
                                            * lost_for)) for s in spots]
            m = np.zeros(fx.size, bool)
            for cx, cy, r in search:
                m |= (fx - cx) ** 2 + (fy - cy) ** 2 <= r * r
            for s in alive:  # outside every support of the UAV
                m &= (fx - s[0]) ** 2 + (fy - s[1]) ** 2 > (s[2] * 1.2) ** 2
            # ... and of the other UAVs' alive trackers
            for other, ospots in where.items():
                if other == uav:
                    continue
                for s in ospots:
                    if s[3]:
                        m &= (fx - s[0]) ** 2 + (fy - s[1]) ** 2 > (s[2] * 1.5) ** 2
            if np.count_nonzero(m) < prm.blob_min_events:
                continue
            n, pix, bx, by = _compact_cluster(fx[m], fy[m], prm.blob_radius_px)
            n_bg = dens * math.pi * (1.5 * prm.blob_radius_px) ** 2
            if n < prm.blob_min_events or pix < prm.blob_min_pixels or n < prm.blob_bg_factor * max(n_bg, 0.5):
                continue
            prev = last_hit.get(uav)
            last_hit[uav] = a
            if prev is not None and a - prev <= prm.merge_us:
                # the same cluster as the bin before: listed again only every blob_repeat_us while it lasts
                if prm.blob_repeat_us <= 0 or a - reported.get(uav, a) < prm.blob_repeat_us:
                    continue
            reported[uav] = a
            s = _strength(math.log(n / prm.blob_min_events) + 0.2)
            trk = alive[0][4] if len(alive) == 1 and not is_auto(alive[0][4]) else None
            out.append(Problem(int(a), bx, by, uav, trk, "unlabelled-blob", prm.weights["unlabelled-blob"] * s))
    return out


Detector = Callable[[ReviewInput, ReviewParams], list[Problem]]
DETECTORS: list[Detector] = [detect_lost, detect_gap, detect_size_jump, detect_size_growth, detect_speed_jump,
                             detect_overlap, detect_split, detect_jump, detect_rate_drop, detect_rate_rise,
                             detect_unlabelled_blob]


def rank(problems: list[Problem], *, merge_us: int = 150_000) -> list[Problem]:
    """Most suspect first; of the problems of one UAV and reason closer than ``merge_us`` only the strongest."""
    best_first = sorted(problems, key=lambda p: (-p.score, p.t_us, p.target, p.reason, p.tracker or 0))
    kept: list[Problem] = []
    for p in best_first:
        if any(q.target == p.target and q.reason == p.reason and abs(q.t_us - p.t_us) < merge_us for q in kept):
            continue
        kept.append(p)
    return kept


def review(inp: ReviewInput, prm: ReviewParams | None = None, *,
           detectors: list[Detector] | None = None) -> list[Problem]:
    """The ranked review queue of a replay (pure: the same input gives the same list)."""
    prm = prm or ReviewParams()
    found: list[Problem] = []
    for det in detectors if detectors is not None else DETECTORS:
        found.extend(det(inp, prm))
    return rank(found, merge_us=prm.merge_us)
