"""Python API: evaluate many (ground truth, prediction) pairs, streaming, with metrics pooled over all of them.

::

    from eval import evaluate
    result = evaluate([("gt/seq1.h5", "pred/seq1.h5"), ("gt/seq2.h5", "pred/seq2.npy")])
    result.metrics["pd"], result.metrics["fa"], result.metrics["mota"]

Every pair is read chunk by chunk in lockstep (ground truth events and labels, prediction values, and, for
event-file predictions, their x, y, t to prove they are the same events), so memory is one chunk plus the
O(W*H) pixel grid of the Fa counter, whatever the sequence length.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import h5py
import numpy as np

from dataset import validate
from dataset.errors import EsuavError
from dataset.eventfile import EventFile
from dataset.events import Events
from dataset.progress import progress
from dataset.recording import DEFAULT_CHUNK
from eval.detection import (BIN_CONVENTIONS, DEFAULT_BIN_US, DEFAULT_MIN_FRACTION, DetectionCounter,
                            DetectionCounts)
from eval.fa import check_variant
from eval.predictions import BoxPrediction, EventFilePrediction, Prediction, load_prediction
from eval.tracking import (DEFAULT_FRAME_HZ, DEFAULT_GATE_PX, TRACK_TABLES, EventTrackAccumulator,
                           mot_accumulator, mot_metrics, n_frames_of, tracks_from_table,
                           identities_per_object, identity_summary)

METRIC_KEYS = ("pd", "fa", "acc", "iou", "mota", "idf1", "recall", "precision")


@dataclass
class SequenceResult:
    gt: str
    pred: str
    counts: DetectionCounts
    metrics: dict
    tracks_source: dict


@dataclass
class EvalResult:
    """Pooled metrics (``metrics``: pd, fa, acc, iou, mota, idf1, recall, precision and extras), the pooled
    integer counts, the options used and one :class:`SequenceResult` per pair."""

    metrics: dict
    counts: DetectionCounts
    options: dict
    sequences: list[SequenceResult] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready: NaN becomes None."""
        return _jsonable({
            **self.metrics,
            "counts": self.counts.__dict__,
            "options": self.options,
            "sequences": [{"gt": s.gt, "pred": s.pred, "tracks_source": s.tracks_source, **s.metrics,
                           "counts": s.counts.__dict__} for s in self.sequences],
        })


def evaluate(
    pairs: Iterable[tuple[str | os.PathLike, str | os.PathLike | Prediction]],
    *,
    threshold: float | None = None,
    field: str = "auto",
    bin_us: int = DEFAULT_BIN_US,
    min_fraction: float = DEFAULT_MIN_FRACTION,
    bins: str = "esuav",
    fa: str = "evuav",
    tracking: bool = True,
    gate_px: float = DEFAULT_GATE_PX,
    frame_hz: float = DEFAULT_FRAME_HZ,
    check: str = "full",
    box_t0_us: int | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    show_progress: bool | None = False,
) -> EvalResult:
    """Evaluates (ground-truth event file, prediction) pairs; metrics are pooled over every event / frame.

    Args:
        pairs: ``(gt.h5, prediction)``; a prediction is a path (event file, .npy, .npz, MOT / FRED text) or a
            :class:`~eval.predictions.Prediction`.
        threshold: score threshold (None: 0.9). field: ``auto`` / ``score`` / ``label``.
        bin_us: Pd / Fa bin, us (50 ms). min_fraction: Pd's per-(target, bin) fraction (1e-4).
        bins: ``esuav`` or ``evuav-official`` bin edges (see eval.detection). fa: reported Fa variant
            (``evuav``, ``evuav-official``, ``event-rate``; all three are in the extras).
        tracking: also compute MOTA, IDF1, Rcll, Prcn. gate_px: centre-distance gate, px (100).
        frame_hz: tracking frame rate, Hz (30). check: ``full`` (compare x, y, t) or ``count``.
        box_t0_us: time origin of box predictions, us (None: each sequence's first event).
        chunk_size: events per chunk. show_progress: progress bar on stderr (None: when it is a terminal).
    """
    check_variant(fa)
    if bins not in BIN_CONVENTIONS:
        raise EsuavError(f"unknown bin convention {bins!r} (choose from {', '.join(BIN_CONVENTIONS)})")
    if gate_px <= 0 or frame_hz <= 0 or chunk_size <= 0:
        raise EsuavError("gate_px, frame_hz and chunk_size must be positive")
    options = dict(threshold=0.9 if threshold is None else float(threshold), field=field, bin_us=int(bin_us),
                   min_fraction=float(min_fraction), bins=bins, fa=fa, tracking=bool(tracking),
                   gate_px=float(gate_px), frame_hz=float(frame_hz), check=check)
    total = DetectionCounts()
    seqs: list[SequenceResult] = []
    accs, names = [], []
    per_obj: list[dict[int, int]] = []
    for gt_path, pred_in in pairs:
        counts, acc, src, gt_name, pred_name = _one(
            gt_path, pred_in, threshold=threshold, field=field, bin_us=bin_us, min_fraction=min_fraction,
            bins=bins, tracking=tracking, gate_px=gate_px, frame_hz=frame_hz, check=check,
            box_t0_us=box_t0_us, chunk_size=chunk_size, show_progress=show_progress)
        m = counts.metrics(fa=fa)
        if acc is not None:
            m.update(_mot_public(mot_metrics([acc], [gt_name])))
            per_obj.append(identities_per_object(acc))
            m.update(identity_summary(per_obj[-1:]))
            accs.append(acc)
            names.append(f"{len(names)}:{gt_name}")
        seqs.append(SequenceResult(gt_name, pred_name, counts, m, src))
        total = total + counts
    if not seqs:
        raise EsuavError("no (ground truth, prediction) pairs to evaluate")
    metrics = total.metrics(fa=fa)
    if tracking:
        metrics.update(_mot_public(mot_metrics(accs, names)))
        metrics.update(identity_summary(per_obj))
    else:
        metrics.update({k: float("nan") for k in ("mota", "idf1", "recall", "precision")})
    metrics["fa_variant"] = fa
    metrics["bins"] = bins
    return EvalResult(metrics, total, options, seqs)


def evaluate_pair(gt: str | os.PathLike, pred: str | os.PathLike | Prediction, **options) -> EvalResult:
    """:func:`evaluate` on one pair."""
    return evaluate([(gt, pred)], **options)


def _mot_public(m: dict) -> dict:
    out = {"mota": m["mota"], "idf1": m["idf1"], "recall": m["recall"], "precision": m["precision"]}
    out.update({f"mot_{k}": v for k, v in m.items() if k not in out})
    return out


def _open_gt(path) -> EventFile:
    gt = EventFile(path)
    if "label" not in gt.label_names and "target" not in gt.label_names:
        gt.close()
        raise EsuavError("ground truth has no labels/label (nor labels/target) array", path=path)
    if gt.n_events == 0:
        gt.close()
        raise EsuavError("empty sequence: the ground truth has no events", path=path)
    return gt


def _one(gt_path, pred_in, *, threshold, field, bin_us, min_fraction, bins, tracking, gate_px, frame_hz, check,
         box_t0_us, chunk_size, show_progress):
    gt = _open_gt(gt_path)
    pred = pred_in if isinstance(pred_in, Prediction) else load_prediction(
        pred_in, threshold=threshold, field=field, check=check, frame_hz=frame_hz, box_t0_us=box_t0_us)
    try:
        pred.check_length(gt.n_events, gt.path)
        info = gt.info
        t_first, t_last = int(info.t_start_us), int(info.t_end_us)
        if isinstance(pred, BoxPrediction):
            pred.set_origin(t_first)
        if isinstance(pred, EventFilePrediction) and check == "full":
            pred.attach_gt(gt.path, gt.t_offset)
        has_label = "label" in gt.label_names
        has_target = "target" in gt.label_names
        counter = DetectionCounter(width=info.width, height=info.height, bin_us=bin_us, min_fraction=min_fraction,
                                   bins=bins, t_range_us=(t_first, t_last))
        src: dict = {}
        gt_tracks = pred_tracks = None
        gt_acc = pred_acc = None
        if tracking:
            tables = gt.tables
            for name in TRACK_TABLES:
                if name in tables:
                    gt_tracks = tracks_from_table(tables[name], t0=t_first, frame_hz=frame_hz,
                                                  source=f"ground truth /tracks/{name}")
                    break
            else:
                gt_acc = EventTrackAccumulator(t0=t_first, frame_hz=frame_hz, source=(
                    "ground truth labels/target" if has_target else "ground truth labels/label (one target)"))
            if pred.tracks is not None:
                pred_tracks = tracks_from_table(pred.tracks, t0=t_first, frame_hz=frame_hz, source=pred.tracks_source)
            else:
                pred_acc = EventTrackAccumulator(t0=t_first, frame_hz=frame_hz, source=(
                    f"prediction {pred.kind} + labels/target" if pred.has_target
                    else f"prediction {pred.kind} (one target)"))
        i0 = 0
        for ev in progress(_xyt_chunks(gt, chunk_size), gt, enabled=show_progress, desc="eval"):
            i1 = i0 + ev.size
            if has_label:
                label = validate.label_column(gt.read_labels("label", i0, i1), field="labels/label", row0=i0,
                                              path=gt.path)
            target = (validate.target_column(gt.read_labels("target", i0, i1), field="labels/target", row0=i0,
                                             path=gt.path) if has_target else None)
            if not has_label:
                label = (target > 0).astype(np.uint8)
            if target is None:
                target = label.astype(np.int32)  # one target: every UAV event is target 1
            b = pred.block(i0, i1, ev)
            if b.values.shape[0] != ev.size:
                raise EsuavError(f"prediction gave {b.values.shape[0]} values for events {i0}..{i1}",
                                 path=pred.source)
            counter.update(ev.x, ev.y, ev.t, label, target, b.values, threshold=b.threshold)
            if gt_acc is not None:
                gt_acc.update(ev.t, ev.x, ev.y, target, label, 1.0)
            if pred_acc is not None:
                ptg = b.target if b.target is not None else np.ones(ev.size, np.int32)
                pred_acc.update(ev.t, ev.x, ev.y, ptg, b.values, b.threshold)
            i0 = i1
        try:
            counts = counter.finish()
        except EsuavError as e:
            raise EsuavError(str(e), path=gt.path) from None
        acc = None
        if tracking:
            gt_tracks = gt_tracks if gt_tracks is not None else gt_acc.tracks()
            pred_tracks = pred_tracks if pred_tracks is not None else pred_acc.tracks()
            src = {"gt": gt_tracks.source, "pred": pred_tracks.source}
            acc = mot_accumulator(gt_tracks, pred_tracks, n_frames=n_frames_of(t_first, t_last, frame_hz),
                                  gate_px=gate_px)
        return counts, acc, src, gt.path, pred.source
    finally:
        gt.close()
        pred.close()


def _xyt_chunks(ef: EventFile, chunk_size: int):
    """Chunks of x, y, t only (the metrics never read the polarity), t with the file's offset, us."""
    with h5py.File(ef.path, "r") as h:
        try:
            ev = h["events"]
            dx, dy, dt = ev["x"], ev["y"], ev["t"]
        except (KeyError, OSError, RuntimeError) as err:
            raise EsuavError(f"cannot read events/ ({err.__class__.__name__})", path=ef.path) from None
        if any(d.dtype != np.dtype(k) for d, k in ((dx, np.uint16), (dy, np.uint16), (dt, np.int64))):
            # not the contract's dtypes (a DSEC-style file): the event file reader checks every value
            for s in range(0, ef.n_events, chunk_size):
                ev = ef.read(s, min(s + chunk_size, ef.n_events))
                yield Events(ev.x, ev.y, ev.t, np.zeros(0, np.uint8))
            return
        for s in range(0, ef.n_events, chunk_size):
            e = min(s + chunk_size, ef.n_events)
            try:
                t = np.asarray(dt[s:e], dtype=np.int64)
                x = np.asarray(dx[s:e], dtype=np.uint16)
                y = np.asarray(dy[s:e], dtype=np.uint16)
            except (OSError, ValueError, RuntimeError) as err:
                raise EsuavError(f"cannot read events {s}..{e} ({err.__class__.__name__}: "
                                 f"{str(err).splitlines()[0] if str(err) else ''}): a corrupt HDF5 chunk?",
                                 path=ef.path) from None
            if ef.t_offset:
                t = t + ef.t_offset
            yield Events(x, y, t, np.zeros(0, np.uint8))


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return None if not math.isfinite(v) else v
    return v


def pair_directories(gt_dir: str, pred_dir: str) -> list[tuple[str, str]]:
    """Pairs ``gt_dir/NAME.h5`` with the prediction file of the same stem in ``pred_dir`` (any extension)."""
    gts = sorted(f for f in os.listdir(gt_dir) if f.endswith(".h5"))
    if not gts:
        raise EsuavError("no .h5 ground-truth files", path=gt_dir)
    preds = {}
    for f in sorted(os.listdir(pred_dir)):
        preds.setdefault(os.path.splitext(f)[0], f)
    pairs = []
    for g in gts:
        stem = os.path.splitext(g)[0]
        if stem not in preds:
            raise EsuavError(f"no prediction for {g}", path=pred_dir)
        pairs.append((os.path.join(gt_dir, g), os.path.join(pred_dir, preds[stem])))
    return pairs


__all__: Sequence[str] = ("evaluate", "evaluate_pair", "EvalResult", "SequenceResult", "METRIC_KEYS",
                          "pair_directories")
