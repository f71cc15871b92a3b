"""Reporting: the detector's UAV track table sampled on a frame clock, the per-frame boxes, the run's counters.

Every ``frame_us`` (33.33 ms) of event time, frame times t_f = floor(t_0 / 1 ms) 1 ms + n ``frame_us`` (t_0 the
first event; each rounded to the us), one row per UAV with at least one VALID blob: its blobs' centres
predicted to t_f, c_i = x_i + (t_f - t_pred,i) v_i, and the union of their 2-sigma ellipse boxes::

    h_x,i = 2 sqrt((l1 cos theta)^2 + (l2 sin theta)^2),   h_y,i = 2 sqrt((l1 sin theta)^2 + (l2 cos theta)^2)
    x0 = max(0, min_i c_x,i - h_x,i),   x1 = min(W - 1, max_i c_x,i + h_x,i)        (y0, y1 alike, H - 1)
    row = (t_f, target, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2, x0, y0, x1, y1, score)

A frame's rows are written at the first control step at or after t_f (the blobs as they are then). The table
keeps the identities whose rows span at least ``min_span_us`` (track confirmation: max t_f - min t_f over the
identity's rows; ``DetectorConfig.track_min_span_us``), with all of their rows from the first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.state import BlobState, VALID

TABLE_COLUMNS = ("t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1", "score")


def box_half_sizes(l1, l2, theta) -> tuple[np.ndarray, np.ndarray]:
    """Half-width and half-height (px) of the axis-aligned box around a blob's 2-sigma ellipse (scales ``l1``,
    ``l2`` px, orientation ``theta`` rad): 2 sqrt((l1 cos)^2 + (l2 sin)^2), 2 sqrt((l1 sin)^2 + (l2 cos)^2)."""
    c, s = np.cos(theta), np.sin(theta)
    return 2.0 * np.sqrt((l1 * c) ** 2 + (l2 * s) ** 2), 2.0 * np.sqrt((l1 * s) ** 2 + (l2 * c) ** 2)


@dataclass
class DetectorStats:
    """Counters of one run (for docs and benchmarks)."""

    events: int = 0
    steps: int = 0
    mce_calls: int = 0
    candidates: int = 0
    promoted: int = 0
    rejected: int = 0
    failed: int = 0               # candidates that left CANDIDATE without promotion (the clutter map's count)
    patches: int = 0
    unstable_groups: int = 0      # MCC groups with omega <= tau_omega (not UAV measurements), summed over steps
    unconfirmed_groups: int = 0   # stable groups whose label the GM-PHD did not extract, summed over steps
    uav_tracks: set = field(default_factory=set)


class TrackTable:
    """The ``uav_tracks`` rows of a run (the module's rule) for a ``width`` x ``height`` px sensor."""

    def __init__(self, *, frame_us: float, width: int, height: int) -> None:
        self.frame_us = frame_us
        self.width, self.height = int(width), int(height)
        self._next: float | None = None
        self._rows: dict[str, list] = {k: [] for k in TABLE_COLUMNS + ("vx", "vy")}

    @property
    def rows(self) -> dict[str, list]:
        """The rows written so far, in frame order: the columns of :data:`TABLE_COLUMNS` and ``vx``, ``vy``, the
        mean velocity of the UAV's VALID blobs at the row (px/s; not in :meth:`table`)."""
        return self._rows

    def start(self, t_us: int) -> None:
        """Starts the frame clock at the first event time ``t_us`` (first frame one ``frame_us`` after its ms)."""
        self._next = float(int(t_us) // 1000 * 1000) + self.frame_us

    def emit_until(self, t_b: int, s: BlobState, blobs: dict[int, np.ndarray], score: dict[int, float]) -> None:
        """Writes the rows of every frame due at ``t_b`` us: UAV label -> slots ``blobs``, label -> ``score``."""
        while self._next is not None and self._next <= t_b:
            self.add_frame(int(round(self._next)), s, blobs, score)
            self._next += self.frame_us

    def add_frame(self, t_f: int, s: BlobState, blobs: dict[int, np.ndarray], score: dict[int, float]) -> None:
        """The rows of frame time ``t_f`` us."""
        r = self._rows
        for lab, idx in blobs.items():
            idx = idx[s.status[idx] == VALID]
            if idx.size == 0:
                continue
            dt = (t_f - s.t_pred[idx]) * 1e-6
            cx = s.x[idx, 0] + dt * s.x[idx, 2]
            cy = s.x[idx, 1] + dt * s.x[idx, 3]
            hx, hy = box_half_sizes(s.x[idx, 4], s.x[idx, 5], s.x[idx, 6])
            x0, x1 = float(np.min(cx - hx)), float(np.max(cx + hx))
            y0, y1 = float(np.min(cy - hy)), float(np.max(cy + hy))
            x0, y0 = max(0.0, x0), max(0.0, y0)
            x1, y1 = min(self.width - 1.0, x1), min(self.height - 1.0, y1)
            r["t_us"].append(t_f); r["target"].append(lab)
            r["cx"].append(0.5 * (x0 + x1)); r["cy"].append(0.5 * (y0 + y1))
            r["x0"].append(x0); r["y0"].append(y0); r["x1"].append(x1); r["y1"].append(y1)
            r["score"].append(score.get(lab, 0.0))
            r["vx"].append(float(np.mean(s.x[idx, 2]))); r["vy"].append(float(np.mean(s.x[idx, 3])))

    def table(self, *, min_span_us: float = 0.0) -> dict[str, np.ndarray]:
        """The ``uav_tracks`` table: ``t_us`` int64, ``target`` int32, the other columns float32; only the
        identities whose rows span at least ``min_span_us`` us (0: all)."""
        r = self._rows
        t = np.asarray(r["t_us"], np.int64)
        target = np.asarray(r["target"], np.int32)
        keep = np.ones(t.size, np.bool_)
        if min_span_us > 0 and t.size:
            ids, inv = np.unique(target, return_inverse=True)
            first = np.full(ids.size, np.iinfo(np.int64).max)
            last = np.full(ids.size, np.iinfo(np.int64).min)
            np.minimum.at(first, inv, t)
            np.maximum.at(last, inv, t)
            keep = (last - first >= min_span_us)[inv]
        return {"t_us": t[keep], "target": target[keep],
                **{k: np.asarray(r[k], np.float32)[keep] for k in TABLE_COLUMNS[2:]}}


def boxes_table(tracks: dict, frame_us: float) -> dict:
    """Per-frame boxes of a ``uav_tracks`` table: ``frame`` (0-based on the frame grid of the tracks,
    round((t_us - min t_us) / frame_us)), ``t_us``, ``id`` (the target), corners px, ``score``."""
    t = tracks["t_us"]
    if t.size == 0:
        return {k: np.zeros(0, np.float32) for k in ("frame", "id", "x0", "y0", "x1", "y1", "score")}
    frame = np.rint((t - t.min()) / frame_us).astype(np.int64)
    return {"frame": frame, "t_us": t, "id": tracks["target"], "x0": tracks["x0"], "y0": tracks["y0"],
            "x1": tracks["x1"], "y1": tracks["y1"], "score": tracks["score"]}
