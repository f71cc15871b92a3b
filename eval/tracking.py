"""Tracking metrics (FRED protocol): MOTA, IDF1, Rcll, Prcn on UAV tracks sampled every 33.33 ms.

Frames: frame ``k`` covers ``t0 + k P <= t < t0 + (k + 1) P`` with ``P = 1e6 / frame_hz`` us (30 Hz: 33.33 ms)
and ``t0`` the ground truth's first event time; a sequence has ``floor((t_last - t0) / P) + 1`` frames.

Tracks of one side (ground truth or prediction), in this order of preference:

1. a track table in the file: ``/tracks/gt_drones`` (synthetic ground truth, one row per ms) or
   ``/tracks/uav_tracks``; columns read: ``t_us`` (int, us), ``target`` (int id), ``cx``, ``cy`` (px);
   ``x0, y0, x1, y1`` are carried along when present but not used by the metrics. A row belongs to the frame
   its ``t_us`` falls in; when one target has several rows in a frame, the one nearest the frame's mid-time
   ``t0 + (k + 1/2) P`` is used;
2. boxes of a box prediction (MOT / FRED text): the box centre in its frame;
3. derived from the per-event labels: for each frame and target, the centre is the mean ``(x, y)`` of the
   target's events in the frame (the kernel also sums the box ``[min x, max x + 1) x [min y, max y + 1)``,
   which the metrics do not use). Ground truth uses
   ``labels/target`` (``labels/label`` as one target when there is no target array); a prediction uses its
   positive events (score >= threshold, or label 1) with its ``labels/target`` ids, or one track when it has
   no ids. The result says which source each side used.

Matching: per frame, Euclidean distance between centres, pairs farther than ``gate_px`` (100 px) are not
allowed; py-motmetrics does the assignment (Hungarian, keeping previous matches) and the metrics::

    MOTA = 1 - (FN + FP + IDSW) / GT,   IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN),
    Rcll = TP / GT,                     Prcn = TP / (TP + FP)

pooled over all frames of all sequences (motmetrics' "OVERALL").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from dataset.errors import EsuavError
from eval.predictions import US

DEFAULT_FRAME_HZ = 30.0
DEFAULT_GATE_PX = 100.0
TRACK_TABLES = ("gt_drones", "uav_tracks")


@dataclass
class Tracks:
    """Per-frame track points of one sequence side: ``frame`` (0-based), ``id``, centre ``cx, cy`` px."""

    frame: np.ndarray
    id: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    source: str

    @property
    def size(self) -> int:
        return int(self.frame.shape[0])


def _frame_index(t_us: np.ndarray, t0: int, frame_hz: float) -> np.ndarray:
    from eval.predictions import frame_of

    return frame_of(t_us, t0, frame_hz)


def tracks_from_table(table: dict, *, t0: int, frame_hz: float, source: str) -> Tracks:
    """Samples a track table (``t_us, target, cx, cy``) on the frame grid (nearest row to each frame's middle)."""
    missing = [c for c in ("t_us", "target", "cx", "cy") if c not in table]
    if missing:
        raise EsuavError(f"track table {source} lacks column(s) {', '.join(missing)} (needs t_us, target, cx, cy)")
    from dataset import validate

    if not (np.shape(table["t_us"]) == np.shape(table["target"]) == np.shape(table["cx"]) == np.shape(table["cy"])):
        raise EsuavError(f"track table {source} has columns of different lengths")
    t = validate.time_column(table["t_us"], field=f"{source} t_us")
    tid = validate.int_column(table["target"], field=f"{source} target", lo=-(1 << 31), hi=(1 << 31) - 1)
    cx = validate.finite_column(table["cx"], field=f"{source} cx").astype(np.float64)
    cy = validate.finite_column(table["cy"], field=f"{source} cy").astype(np.float64)
    k = _frame_index(t, t0, frame_hz)
    mid = t0 + (k + 0.5) * (US / frame_hz)
    dist = np.abs(t - mid)
    order = np.lexsort((dist, tid, k))  # by frame, then id, nearest first
    k, tid, cx, cy = k[order], tid[order], cx[order], cy[order]
    keep = np.ones(k.shape, bool)
    keep[1:] = (k[1:] != k[:-1]) | (tid[1:] != tid[:-1])
    return Tracks(k[keep], tid[keep], cx[keep], cy[keep], source)


@njit(cache=True, nogil=True)
def frame_sums(t, x, y, target, values, threshold, t0, hz_int, hz_f, out_k, out_id, out_n, out_sx, out_sy,
               out_x0, out_y0, out_x1, out_y1):
    """Per (frame, target) sums of the positive events (``values >= threshold`` and ``target > 0``) of a chunk.

    Rows of one frame are contiguous (events are in time order); returns the number of rows written.
    """
    m = 0
    frame_start = 0
    cur = np.int64(-(1 << 62))
    last = 0
    for i in range(t.shape[0]):
        if values[i] < threshold:
            continue
        tg = target[i]
        if tg <= 0:
            continue
        d = t[i] - t0
        if hz_int > 0:
            k = (d * hz_int) // 1000000
        else:
            k = np.int64(np.floor(d * hz_f / 1e6))
        if k != cur:
            cur = k
            frame_start = m
        r = -1
        if frame_start <= last < m and out_id[last] == tg:
            r = last
        else:
            for j in range(frame_start, m):
                if out_id[j] == tg:
                    r = j
                    break
        xi = np.float64(x[i])
        yi = np.float64(y[i])
        if r < 0:
            r = m
            m += 1
            out_k[r] = k
            out_id[r] = tg
            out_n[r] = 0
            out_sx[r] = 0.0
            out_sy[r] = 0.0
            out_x0[r] = xi
            out_y0[r] = yi
            out_x1[r] = xi + 1
            out_y1[r] = yi + 1
        last = r
        out_n[r] += 1
        out_sx[r] += xi
        out_sy[r] += yi
        out_x0[r] = min(out_x0[r], xi)
        out_y0[r] = min(out_y0[r], yi)
        out_x1[r] = max(out_x1[r], xi + 1)
        out_y1[r] = max(out_y1[r], yi + 1)
    return m


class EventTrackAccumulator:
    """Derives per-frame tracks from per-event labels, chunk by chunk (memory: rows = frames x targets)."""

    def __init__(self, *, t0: int, frame_hz: float, source: str) -> None:
        self.t0, self.frame_hz, self.source = int(t0), float(frame_hz), source
        self.hz_int = int(frame_hz) if float(frame_hz).is_integer() else 0
        self.parts: list[tuple[np.ndarray, ...]] = []
        self._buf: tuple[np.ndarray, ...] | None = None

    def update(self, t, x, y, target, values, threshold: float) -> None:
        n = int(t.shape[0])
        if n == 0:
            return
        if self._buf is None or self._buf[0].shape[0] < n:  # scratch rows, reused chunk after chunk
            self._buf = (np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64),
                         *(np.empty(n, np.float64) for _ in range(6)))
        out = self._buf
        from eval.detection import kernel_threshold

        m = frame_sums(t, x, y, target, values, kernel_threshold(values, threshold), np.int64(self.t0),
                       np.int64(self.hz_int),
                       self.frame_hz, *out)
        if m:
            self.parts.append(tuple(a[:m].copy() for a in out))

    def tracks(self) -> Tracks:
        if not self.parts:
            e = np.empty(0)
            return Tracks(e.astype(np.int64), e.astype(np.int64), e, e, self.source)
        k, tid, n, sx, sy, x0, y0, x1, y1 = (np.concatenate(c) for c in zip(*self.parts))
        order = np.lexsort((tid, k))
        k, tid, n, sx, sy = k[order], tid[order], n[order], sx[order], sy[order]
        start = np.ones(k.shape, bool)
        start[1:] = (k[1:] != k[:-1]) | (tid[1:] != tid[:-1])
        idx = np.flatnonzero(start)
        nn = np.add.reduceat(n, idx)
        return Tracks(k[idx], tid[idx], np.add.reduceat(sx, idx) / nn, np.add.reduceat(sy, idx) / nn, self.source)


def mot_accumulator(gt: Tracks, pred: Tracks, *, n_frames: int, gate_px: float = DEFAULT_GATE_PX):
    """A motmetrics accumulator over frames ``0 .. n_frames-1`` (pred points outside them are dropped)."""
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=False)
    _check_sorted(gt.frame)
    _check_sorted(pred.frame)
    # only the frames that hold a gt or pred point: the work and memory follow the points, not the span
    frames = np.union1d(gt.frame, pred.frame)
    frames = frames[(frames >= 0) & (frames < n_frames)]
    g_lo, g_hi = np.searchsorted(gt.frame, frames, "left"), np.searchsorted(gt.frame, frames, "right")
    p_lo, p_hi = np.searchsorted(pred.frame, frames, "left"), np.searchsorted(pred.frame, frames, "right")
    gate2 = float(gate_px) ** 2
    for k, g0, g1, p0, p1 in zip(frames.tolist(), g_lo.tolist(), g_hi.tolist(), p_lo.tolist(), p_hi.tolist()):
        o = np.stack([gt.cx[g0:g1], gt.cy[g0:g1]], 1)
        h = np.stack([pred.cx[p0:p1], pred.cy[p0:p1]], 1)
        d2 = mm.distances.norm2squared_matrix(o, h, max_d2=gate2)
        acc.update(gt.id[g0:g1].tolist(), pred.id[p0:p1].tolist(), np.sqrt(d2), frameid=k)
    return acc


def _check_sorted(frame: np.ndarray) -> None:
    if frame.size and np.any(frame[1:] < frame[:-1]):
        raise AssertionError("tracks must be sorted by frame")


MOT_METRICS = ("mota", "idf1", "recall", "precision", "motp", "num_switches", "num_false_positives",
               "num_misses", "num_objects", "num_predictions", "num_frames", "idtp", "idfp", "idfn")


def mot_metrics(accumulators: list, names: list[str]) -> dict[str, float]:
    """Pooled motmetrics summary (the OVERALL row when there are several sequences)."""
    import motmetrics as mm

    if not accumulators:
        raise EsuavError("no sequences to evaluate")
    mh = mm.metrics.create()
    summary = mh.compute_many(accumulators, names=names, metrics=list(MOT_METRICS), generate_overall=True)
    row = summary.loc["OVERALL"] if "OVERALL" in summary.index else summary.iloc[-1]
    out = {k: float(row[k]) for k in MOT_METRICS}  # motp: mean matched distance, px (Euclidean costs)
    for k in MOT_METRICS:
        if (k.startswith("num_") or k.startswith("id") and k != "idf1") and np.isfinite(out[k]):
            out[k] = int(out[k])
    return out


def identities_per_object(acc) -> dict[int, int]:
    """For each ground-truth id of a motmetrics accumulator, the number of distinct predicted ids matched to
    it (motmetrics' MATCH and SWITCH events) over its life; an id never matched has 0. One identity per
    drone gives 1 for every drone; each identity switch or re-acquisition under a new id adds one."""
    ev = acc.mot_events
    out = {int(o): 0 for o in ev["OId"].dropna().unique()}
    m = ev[ev["Type"].isin(("MATCH", "SWITCH"))]
    for o, n in m.groupby("OId")["HId"].nunique().items():
        out[int(o)] = int(n)
    return out


def identity_summary(per_object: list[dict[int, int]]) -> dict[str, float]:
    """Pooled identity counts of several sequences: ``ids_per_gt`` the mean number of predicted identities
    per ground-truth object matched at least once (NaN when none is), ``ids_per_gt_max`` the largest,
    ``gt_matched`` / ``gt_objects`` how many objects were matched at all / exist."""
    n = [v for d in per_object for v in d.values()]
    hit = [v for v in n if v > 0]
    return {"ids_per_gt": float(np.mean(hit)) if hit else float("nan"),
            "ids_per_gt_max": int(max(hit)) if hit else 0, "gt_matched": len(hit), "gt_objects": len(n)}


def n_frames_of(t_first: int, t_last: int, frame_hz: float) -> int:
    return int(_frame_index(np.array([t_last]), t_first, frame_hz)[0]) + 1
