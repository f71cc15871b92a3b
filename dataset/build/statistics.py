"""Dataset statistics as in the ES-UAV dataset figure: target sizes, events per sequence, UAVs, motion types.

Target size: each size sample is the bounding box ``w x h`` px of one target's labelled events in one
33 ms window (:mod:`dataset.build.scan`). Its equivalent side is ``sqrt(w h)`` px; a sample is *under
32x32 px* when ``w h < 32 * 32`` (the COCO "small object" rule); ``share_fits_32`` is the stricter share with
``w <= 32`` and ``h <= 32``.
"""

from __future__ import annotations

import numpy as np

from dataset.build.survey import SequenceReport

SIZE_EDGES_PX = tuple(range(0, 132, 4)) + (float("inf"),)  # equivalent-side bins; the last one is ">= 128"
SMALL_SIDE_PX = 32


def size_samples(reports: list[SequenceReport]) -> np.ndarray:
    """All size samples of the dataset, rows ``(w, h)`` px."""
    parts = [r.labels.sizes[:, 2:4] for r in reports if r.labels is not None and r.labels.sizes.size]
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros((0, 2), np.int64)


def compute_statistics(reports: list[SequenceReport], *, window_us: int, min_events: int) -> dict:
    """Dataset statistics (a JSON-able dict; see the module docstring for the definitions)."""
    wh = size_samples(reports)
    side = np.sqrt(wh[:, 0] * wh[:, 1]) if wh.size else np.zeros(0)
    edges = np.array(SIZE_EDGES_PX, dtype=float)
    counts, _ = np.histogram(side, bins=edges)
    n = int(wh.shape[0])
    small = int(np.count_nonzero(wh[:, 0] * wh[:, 1] < SMALL_SIDE_PX ** 2)) if n else 0
    fits = int(np.count_nonzero((wh[:, 0] <= SMALL_SIDE_PX) & (wh[:, 1] <= SMALL_SIDE_PX))) if n else 0
    per_seq = []
    motion_counts: dict[str, int] = {}
    for r in reports:
        if r.labels is None:
            continue
        s = r.labels.stream
        mt = r.motion
        for m in mt:
            motion_counts[m] = motion_counts.get(m, 0) + 1
        per_seq.append({"name": r.seq.name, "n_events": s.n_events, "n_labelled": r.labels.n_labelled,
                        "duration_s": (s.t_end_us - s.t_start_us) / 1e6 if s.n_events else 0.0,
                        "uav_count": len(r.labels.target_events), "motion": mt,
                        "n_size_samples": int(r.labels.sizes.shape[0])})
    return {
        "size_window_us": int(window_us),
        "size_min_events": int(min_events),
        "n_size_samples": n,
        "share_under_32x32": small / n if n else None,
        "share_fits_32": fits / n if n else None,
        "size_px": {
            "median_side": float(np.median(side)) if n else None,
            "p90_side": float(np.percentile(side, 90)) if n else None,
            "max_w": int(wh[:, 0].max()) if n else None,
            "max_h": int(wh[:, 1].max()) if n else None,
        },
        "size_histogram": {"edges_px": [float(e) for e in edges], "counts": counts.astype(int).tolist()},
        "sequences": per_seq,
        "motion_types": dict(sorted(motion_counts.items(), key=lambda kv: (-kv[1], kv[0]))),
    }
