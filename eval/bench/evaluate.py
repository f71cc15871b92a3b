"""Evaluation of one (ground truth, prediction) pair into counts that pool over sequences by summation.

The evaluation itself is :func:`eval.evaluate_pair` (what ``esuav eval GT PRED`` runs), so a bench row for
one sequence is exactly that command's output. What is stored per sequence are the integer counts behind
the metrics:

* detection: :class:`eval.detection.DetectionCounts` (TP, FP, FN, (target, bin) pairs, Fa components, bins,
  pixels); Pd, Fa, Acc and IoU of a set of sequences are computed from their sum, which is how EV-UAV pools
  over every event of the test set;
* tracking: motmetrics' counts ``num_objects`` (GT), ``num_misses`` (FN), ``num_false_positives`` (FP),
  ``num_switches`` (IDSW), ``num_predictions``, ``idtp``, ``idfp``, ``idfn``, from which::

      MOTA = 1 - (FN + FP + IDSW) / GT      Rcll = (GT - FN) / GT      Prcn = (GT - FN) / (GT - FN + FP)
      IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN)

  exactly motmetrics' pooled "OVERALL" row over the same sequences.
"""

from __future__ import annotations

import math

from dataset.errors import EsuavError

TRACKING_COUNTS = ("num_objects", "num_misses", "num_false_positives", "num_switches", "num_predictions",
                   "idtp", "idfp", "idfn", "num_frames")
EVAL_OPTIONS = ("threshold", "field", "bin_us", "min_fraction", "bins", "fa", "tracking", "gate_px", "frame_hz",
                "check", "box_t0_us")


def evaluate_pair(gt: str, pred: str, **options) -> dict:
    """``{"n_events", "detection": counts dict, "tracking": counts dict or None, "metrics": dict}``.

    ``options`` are :func:`eval.evaluate`'s (``threshold``, ``bin_us``, ``fa``, ``gate_px``, ...).
    """
    from eval.api import evaluate_pair as _evaluate_pair

    unknown = set(options) - set(EVAL_OPTIONS)
    if unknown:
        raise EsuavError(f"unknown evaluation option(s) {', '.join(sorted(unknown))}")
    res = _evaluate_pair(gt, pred, **options)
    seq = res.sequences[0]
    m = dict(seq.metrics)
    tracking = None
    if options.get("tracking", True):
        tracking = {k: int(round(m[f"mot_{k}"])) for k in TRACKING_COUNTS}
    return {"n_events": seq.counts.events, "detection": dict(seq.counts.__dict__), "tracking": tracking,
            "metrics": m, "tracks_source": seq.tracks_source}


def pool_detection(counts: list[dict]):
    """Sum of detection count dicts as :class:`eval.detection.DetectionCounts`."""
    from eval.detection import DetectionCounts

    total = DetectionCounts()
    for c in counts:
        total = total + DetectionCounts(**c)
    return total


def pool_tracking(counts: list[dict]) -> dict:
    """MOTA, IDF1, Rcll, Prcn of summed tracking counts (see the module docstring; NaN: zero denominator)."""
    s = {k: sum(int(c[k]) for c in counts) for k in TRACKING_COUNTS}
    gt, fn, fp, sw = s["num_objects"], s["num_misses"], s["num_false_positives"], s["num_switches"]
    det = gt - fn
    nan = math.nan
    idd = 2 * s["idtp"] + s["idfp"] + s["idfn"]
    return {"mota": 1.0 - (fn + fp + sw) / gt if gt else nan,
            "idf1": 2 * s["idtp"] / idd if idd else nan,
            "recall": det / gt if gt else nan,
            "precision": det / (det + fp) if det + fp else nan,
            **{f"mot_{k}": v for k, v in s.items()}}
