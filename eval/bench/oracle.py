"""The oracle "detector": the ground truth written as a prediction (a sanity row for the tables).

Per-event labels are the ground truth's (``score = label``). The ``uav_tracks`` table is the ground truth's
``gt_drones`` table sampled at the detector's 33.33 ms period (the row nearest each sample time) when the
labelled file has one; otherwise the bounding box of each target's labelled events in each 33.33 ms frame.
"""

from __future__ import annotations

import os

import numpy as np

from dataset.build.scan import boxes_by_key, merge_boxes
from dataset.eventfile import EventFile, EventFileWriter

FRAME_US = 33_333.33
TRACK_COLUMNS = ("t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1")


def run_oracle(src: str | os.PathLike, out: str | os.PathLike, *, frame_us: float = FRAME_US) -> dict:
    """Writes the oracle prediction of the labelled event file ``src`` to ``out`` (atomically)."""
    with EventFile(src) as ef:
        w, h = ef.info.width, ef.info.height
        tables = ef.tables
        boxes: list[np.ndarray] = []
        t0 = int(ef.read(0, 1).t[0]) if ef.n_events else 0
        with EventFileWriter(out, width=w, height=h, labels=("label", "target", "score"),
                             attrs={"detector": "oracle"}) as wr:
            i = 0
            for ev in ef.chunks():
                n = ev.size
                lab = ef.read_labels("label", i, i + n)
                tgt = ef.read_labels("target", i, i + n)
                wr.append(ev, label=lab, target=tgt, score=lab.astype(np.float32))
                sel = (lab == 1) & (tgt >= 1)
                if np.any(sel):  # per-chunk reduction to one box per (target, frame): memory stays small
                    k = np.floor((ev.t[sel] - t0) / frame_us).astype(np.int64)
                    boxes.append(boxes_by_key(tgt[sel], k, ev.x[sel], ev.y[sel]))
                i += n
            if "gt_drones" in tables and len(tables["gt_drones"].get("t_us", [])):
                g = tables["gt_drones"]
                gt_t = np.asarray(g["t_us"], np.int64)
                t_end = int(gt_t.max())
                ks = np.arange(int((t_end - t0) // frame_us) + 1)
                ts = t0 + np.floor((ks + 0.5) * frame_us).astype(np.int64)
                uniq = np.unique(gt_t)
                hi = np.clip(np.searchsorted(uniq, ts), 0, uniq.size - 1)
                lo = np.clip(hi - 1, 0, uniq.size - 1)
                near = np.where(np.abs(uniq[lo] - ts) <= np.abs(uniq[hi] - ts), uniq[lo], uniq[hi])
                keep = np.isin(gt_t, near)
                cols = {c: np.asarray(g[c])[keep] for c in TRACK_COLUMNS}
            else:
                cols = _boxes_table(boxes, t0, frame_us)
            wr.add_table("uav_tracks", cols)
    return {"n_events": ef.n_events, "gflops": 0.0}


def _boxes_table(boxes: list[np.ndarray], t0: int, frame_us: float) -> dict:
    if not boxes:
        return {c: np.zeros(0, np.int64 if c in ("t_us", "target") else np.float64) for c in TRACK_COLUMNS}
    b = merge_boxes(np.concatenate(boxes))  # rows: target, frame, x0, y0, x1, y1, n
    order = np.lexsort((b[:, 0], b[:, 1]))  # by frame, then target
    b = b[order]
    x0, y0, x1, y1 = (b[:, i].astype(float) for i in (2, 3, 4, 5))
    return {"t_us": t0 + np.floor((b[:, 1] + 0.5) * frame_us).astype(np.int64), "target": b[:, 0].astype(np.int32),
            "cx": (x0 + x1) / 2, "cy": (y0 + y1) / 2, "x0": x0, "y0": y0, "x1": x1, "y1": y1}
