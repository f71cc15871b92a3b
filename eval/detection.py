"""Event-level detection metrics of EV-UAV: IoU, Acc, Pd and Fa, pooled over all events of all sequences.

Per event ``i`` the ground truth gives ``g_i = labels/label`` (1 = UAV) and ``k_i = labels/target`` (UAV identity,
0 = background); the prediction is positive when ``s_i >= threshold`` (``labels/score``, threshold 0.9) or,
without scores, when ``labels/label == 1``. Pooled over every event of every sequence::

    IoU = TP / (TP + FP + FN)            foreground class only (EV-UAV's "mIoU" has a single class)
    Acc = TP / (TP + FN)                 correctly predicted target events / labelled target events
    Pd  = D / O                          O = (target, bin) pairs that hold events of the target,
                                         D = those pairs where  hits / n >= min_fraction  (1e-4)
    Fa                                   see eval.fa (evuav, evuav-official, event-rate)

with ``n`` the target's events in the bin and ``hits`` how many of them are predicted positive (EV-UAV's
``num_correct``), so with the default 1e-4 one detected event is enough. There is no spatial criterion.
Scores are compared with the threshold in their own precision (float32 scores with float32(0.9)), as the
official torch code does.

Time bins (``bins=``):

``"esuav"`` (default)
    Half-open bins from the sequence's first event: bin ``b = floor((t - t_first) / bin_us)`` holds
    ``t_first + b*bin_us <= t < t_first + (b+1)*bin_us``. Every event is in exactly one bin. The number of
    bins (Fa's denominator) is ``floor((t_last - t_first) / bin_us) + 1``, i.e. every bin the events span,
    including the last, partial one, whose false positives are counted too.
``"evuav-official"``
    The official code's edges: bins from timestamp 0 (not from the first event), both edges strict
    (``b*T < t < (b+1)*T``: events exactly on a multiple of ``T``, and any ``t <= 0``, are in no bin), only
    bins ``b = 0 .. floor((t_max - t_min)/T)`` exist (events after that are in no bin when ``t_min > 0``), and
    Fa's frame count is ``floor((t_max - t_min)/T)`` although that loop runs one bin more. IoU and Acc still
    use every event. (EV-UAV's timestamps are voxel indices, about 0.98 ms each; for a bit-exact replay store
    that unit in ``t`` and set ``bin_us=50``.)

Streaming: a sequence is fed chunk by chunk in file order (timestamps non-decreasing); the bin in progress,
its per-target counters and its false-positive pixels carry over chunk boundaries, so memory is one chunk plus
O(W*H) for the pixel grid, whatever the sequence length.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from dataset.errors import EsuavError
from eval.fa import FA_SUM, FA_SUM_O, check_variant, fa_add_event, fa_close_bin, fa_value, new_fa_state

BIN_CONVENTIONS = ("esuav", "evuav-official")
DEFAULT_THRESHOLD = 0.9
DEFAULT_BIN_US = 50_000
DEFAULT_MIN_FRACTION = 1e-4

# scalar state slots
ST_BIN, ST_NACT, ST_TP, ST_FP, ST_FN, ST_TN, ST_OBJ, ST_DET, ST_BAD, ST_UNSORTED, ST_LAST_T, ST_HAVE_BIN = range(12)
ST_NFIELDS = 12
# configuration slots
CF_BIN, CF_ORIGIN, CF_OFFICIAL, CF_NLOOP, CF_W, CF_H = range(6)


@njit(cache=True, nogil=True)
def _close_bin(st, act_n, act_hit, min_fraction, sc, count, touched):
    for s in range(st[ST_NACT]):
        st[ST_OBJ] += 1
        if act_hit[s] / act_n[s] >= min_fraction:
            st[ST_DET] += 1
    st[ST_NACT] = 0
    fa_close_bin(sc, count, touched)


@njit(cache=True, nogil=True)
def detection_chunk(x, y, t, gt_label, gt_target, pred, threshold, min_fraction, start, cfg, st,
                    act_id, act_n, act_hit, sc, count, parent, parent_o, touched):
    """Adds events ``[start, n)`` of a chunk to a sequence's counters.

    ``pred`` is a score (positive when ``>= threshold``) or a 0/1 label (pass ``threshold = 1``).
    Returns the index where it stopped: ``n`` when done, or the first event whose target did not fit in
    ``act_id`` (the caller grows the per-bin target table and calls again from there).
    """
    n = t.shape[0]
    T = cfg[CF_BIN]
    origin = cfg[CF_ORIGIN]
    official = cfg[CF_OFFICIAL] != 0
    n_loop = cfg[CF_NLOOP]
    width = cfg[CF_W]
    height = cfg[CF_H]
    cap = act_id.shape[0]
    last_slot = 0
    k = st[ST_BIN]
    lo = np.int64(0)
    hi = np.int64(0)
    if st[ST_HAVE_BIN] != 0:  # the bin in progress: [lo, hi) (official: (lo, hi))
        lo = (origin if not official else 0) + k * T
        hi = lo + T
    for i in range(start, n):
        ti = t[i]
        tg = gt_target[i]
        # -- which bin (the division only runs when an event leaves the bin in progress) --
        inbin = True
        if st[ST_HAVE_BIN] != 0 and ti >= lo and ti < hi:
            if official and ti == lo:
                inbin = False
        else:
            if official:
                k = ti // T
                if ti <= 0 or ti == k * T or k >= n_loop:
                    inbin = False
            else:
                k = (ti - origin) // T
            if inbin:
                if st[ST_HAVE_BIN] == 0:
                    st[ST_HAVE_BIN] = 1
                elif k != st[ST_BIN]:
                    _close_bin(st, act_n, act_hit, min_fraction, sc, count, touched)
                st[ST_BIN] = k
                lo = (origin if not official else 0) + k * T
                hi = lo + T
        # -- per-target slot of the bin (may stop here; nothing of event i is counted yet) --
        slot = -1
        if inbin and tg > 0:
            nact = st[ST_NACT]
            if last_slot < nact and act_id[last_slot] == tg:
                slot = last_slot
            else:
                for s in range(nact):
                    if act_id[s] == tg:
                        slot = s
                        break
                if slot < 0:
                    if nact == cap:
                        return i
                    slot = nact
                    act_id[slot] = tg
                    act_n[slot] = 0
                    act_hit[slot] = 0
                    st[ST_NACT] = nact + 1
            last_slot = slot
        # -- counts --
        if ti < st[ST_LAST_T]:
            st[ST_UNSORTED] += 1
        st[ST_LAST_T] = ti
        g = gt_label[i] != 0
        pp = pred[i] >= threshold
        if g:
            if pp:
                st[ST_TP] += 1
            else:
                st[ST_FN] += 1
        else:
            if tg > 0:
                st[ST_BAD] += 1
            if pp:
                st[ST_FP] += 1
            else:
                st[ST_TN] += 1
        if slot >= 0:
            act_n[slot] += 1
            if pp:
                act_hit[slot] += 1
        if inbin and pp and not g:
            fa_add_event(sc, count, parent, parent_o, touched, width, height, np.int64(x[i]), np.int64(y[i]))
    return n


@njit(cache=True, nogil=True)
def _finish(st, act_n, act_hit, min_fraction, sc, count, touched):
    if st[ST_HAVE_BIN] != 0:
        _close_bin(st, act_n, act_hit, min_fraction, sc, count, touched)
        st[ST_HAVE_BIN] = 0


@dataclass(frozen=True)
class DetectionCounts:
    """Pooled integer counts behind the detection metrics (add two with ``+`` to pool sequences)."""

    events: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    objects: int = 0  # (target, bin) pairs
    detected: int = 0  # of those, detected
    components: int = 0  # sum over bins of FP components (evuav)
    components_official: int = 0  # sum over FP events of the running component count (evuav-official)
    bins: int = 0  # equivalent frames, this toolkit's convention (see module doc)
    frames_official: int = 0  # floor((t_max - t_min) / T): the official code's frame count
    pixel_bins: int = 0  # sum of bins * W * H
    pixel_frames_official: int = 0  # sum of frames_official * W * H
    sequences: int = 0

    def __add__(self, other: "DetectionCounts") -> "DetectionCounts":
        return DetectionCounts(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    def metrics(self, *, fa: str = "evuav") -> dict[str, float]:
        """``pd, fa, acc, iou`` (NaN where a denominator is zero) plus every Fa variant by name."""
        check_variant(fa)
        kw = dict(components=self.components, components_official=self.components_official,
                  pixel_bins=self.pixel_bins, pixel_frames=self.pixel_frames_official, fp_events=self.fp,
                  background_events=self.fp + self.tn)
        nan = float("nan")
        return {
            "pd": self.detected / self.objects if self.objects else nan,
            "fa": fa_value(fa, **kw),
            "acc": self.tp / (self.tp + self.fn) if self.tp + self.fn else nan,
            "iou": self.tp / (self.tp + self.fp + self.fn) if self.tp + self.fp + self.fn else nan,
            "fa_evuav": fa_value("evuav", **kw),
            "fa_evuav_official": fa_value("evuav-official", **kw),
            "fa_event_rate": fa_value("event-rate", **kw),
        }


class DetectionCounter:
    """Streams one sequence's events (with ground truth and prediction) into :class:`DetectionCounts`.

    Args:
        width, height: the recording's resolution, px (Fa is per pixel of this grid).
        bin_us: Pd / Fa time bin, us (50 ms).
        min_fraction: a (target, bin) is detected when at least this fraction of its events is predicted (1e-4).
        bins: ``"esuav"`` or ``"evuav-official"`` (see the module doc).
        t_range_us: ``(t_min, t_max)`` of the sequence; needed by ``bins="evuav-official"``.
    """

    def __init__(self, *, width: int, height: int, bin_us: int = DEFAULT_BIN_US,
                 min_fraction: float = DEFAULT_MIN_FRACTION, bins: str = "esuav",
                 t_range_us: tuple[int, int] | None = None) -> None:
        if bins not in BIN_CONVENTIONS:
            raise EsuavError(f"unknown bin convention {bins!r} (choose from {', '.join(BIN_CONVENTIONS)})")
        if int(bin_us) <= 0:
            raise EsuavError(f"time bin must be positive, got {bin_us} us")
        if not (0.0 <= float(min_fraction) <= 1.0):
            raise EsuavError(f"min_fraction must be in [0, 1], got {min_fraction}")
        if bins == "evuav-official" and t_range_us is None:
            raise EsuavError("bins='evuav-official' needs the sequence's time range (t_range_us)")
        self.width, self.height = int(width), int(height)
        self.bin_us = int(bin_us)
        self.min_fraction = float(min_fraction)
        self.bins = bins
        self.t_range_us = t_range_us
        self.cfg = np.zeros(6, np.int64)
        self.cfg[CF_BIN] = self.bin_us
        self.cfg[CF_OFFICIAL] = 1 if bins == "evuav-official" else 0
        if t_range_us is not None:
            self.cfg[CF_NLOOP] = (int(t_range_us[1]) - int(t_range_us[0])) // self.bin_us + 1
        self.cfg[CF_W], self.cfg[CF_H] = self.width, self.height
        self.st = np.zeros(ST_NFIELDS, np.int64)
        self.st[ST_LAST_T] = np.iinfo(np.int64).min
        self._act = (np.zeros(16, np.int32), np.zeros(16, np.int64), np.zeros(16, np.int64))
        self.fa = new_fa_state(self.width, self.height)
        self.n = 0
        self.t_first: int | None = None
        self.t_last: int | None = None

    def update(self, x: np.ndarray, y: np.ndarray, t: np.ndarray, gt_label: np.ndarray, gt_target: np.ndarray,
               pred: np.ndarray, *, threshold: float) -> None:
        """Adds a chunk: coordinates px, ``t`` us, and row-aligned ground truth and prediction arrays."""
        n = int(t.shape[0])
        if n == 0:
            return
        if int(x.max()) >= self.width or int(y.max()) >= self.height:
            raise EsuavError(f"event coordinates outside the {self.width}x{self.height} sensor")
        if self.t_first is None:
            self.t_first = int(t[0])
            self.cfg[CF_ORIGIN] = self.t_first
        sc, count, parent, parent_o, touched = self.fa
        threshold = kernel_threshold(pred, threshold)
        i = 0
        while True:
            act_id, act_n, act_hit = self._act
            i = detection_chunk(x, y, t, gt_label, gt_target, pred, threshold, self.min_fraction, i,
                                self.cfg, self.st, act_id, act_n, act_hit, sc, count, parent, parent_o, touched)
            if i >= n:
                break
            m = act_id.shape[0]  # the per-bin target table is full: double it and resume at event i
            self._act = tuple(np.concatenate([a, np.zeros(m, a.dtype)]) for a in self._act)
        self.n += n
        self.t_last = int(t[-1])

    def finish(self) -> DetectionCounts:
        """Closes the last bin and returns the sequence's counts."""
        st = self.st
        if self.n == 0:
            raise EsuavError("empty sequence: no events to evaluate")
        if st[ST_UNSORTED]:
            raise EsuavError(f"timestamps decrease {int(st[ST_UNSORTED])} times; events must be in time order")
        if st[ST_BAD]:
            raise EsuavError(f"{int(st[ST_BAD])} ground-truth events have a target id but label 0 "
                             "(labels/target and labels/label disagree)")
        sc, count, parent, parent_o, touched = self.fa
        act_id, act_n, act_hit = self._act
        _finish(st, act_n, act_hit, self.min_fraction, sc, count, touched)
        wh = self.width * self.height
        if self.t_range_us is not None:
            t_min, t_max = int(self.t_range_us[0]), int(self.t_range_us[1])
        else:
            t_min, t_max = self.t_first, self.t_last
        n_bins = (self.t_last - self.t_first) // self.bin_us + 1
        frames = (t_max - t_min) // self.bin_us
        return DetectionCounts(
            events=self.n, tp=int(st[ST_TP]), fp=int(st[ST_FP]), fn=int(st[ST_FN]), tn=int(st[ST_TN]),
            objects=int(st[ST_OBJ]), detected=int(st[ST_DET]), components=int(sc[FA_SUM]),
            components_official=int(sc[FA_SUM_O]), bins=int(n_bins), frames_official=int(frames),
            pixel_bins=int(n_bins) * wh, pixel_frames_official=int(frames) * wh, sequences=1,
        )


def count_arrays(x, y, t, gt_label, gt_target, pred, *, width: int, height: int, threshold: float | None = None,
                 chunk_size: int = 1 << 20, **options) -> DetectionCounts:
    """Counts of one in-memory sequence (``threshold`` None: 0.9 for float scores, labels otherwise)."""
    x, y, t = (np.ascontiguousarray(a) for a in (x, y, t))
    gt_label = np.ascontiguousarray(gt_label, dtype=np.uint8)
    gt_target = np.ascontiguousarray(gt_target, dtype=np.int32)
    pred, thr = binarizable(np.asarray(pred), threshold)
    if t.size and "t_range_us" not in options:
        options["t_range_us"] = (int(t.min()), int(t.max()))
    c = DetectionCounter(width=width, height=height, **options)
    for s in range(0, t.shape[0], chunk_size):
        e = s + chunk_size
        c.update(x[s:e], y[s:e], t[s:e], gt_label[s:e], gt_target[s:e], pred[s:e], threshold=thr)
    return c.finish()


def kernel_threshold(pred: np.ndarray, threshold: float):
    """The threshold in the scores' own precision: a float32 score is compared with float32(threshold), as
    EV-UAV's torch code does (a score stored as float32(0.9) is positive)."""
    if pred.dtype.kind == "f":
        return pred.dtype.type(threshold)
    return float(threshold)


def binarizable(pred: np.ndarray, threshold: float | None) -> tuple[np.ndarray, float]:
    """The prediction array in a kernel dtype and the threshold that makes it binary."""
    if pred.dtype.kind == "f":
        return np.ascontiguousarray(pred, dtype=np.float32), DEFAULT_THRESHOLD if threshold is None else float(threshold)
    if pred.dtype.kind in "biu":
        return np.ascontiguousarray(pred != 0, dtype=np.uint8) if pred.dtype != np.uint8 else np.ascontiguousarray(pred), 1.0
    raise EsuavError(f"prediction array has dtype {pred.dtype}; expected float scores or 0/1 labels")
