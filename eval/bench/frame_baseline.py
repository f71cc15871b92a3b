"""Event-frame baseline of the representation family: 33 ms event frames, denoising, connected components and
a simple IoU tracker.

For frame ``k`` (events with ``t0 + k F <= t < t0 + (k+1) F``, ``F = frame_us``, ``t0`` the first event):

1. Count image ``C(x, y)`` = number of events (both polarities) at the pixel.
2. Denoising: ``M = [C >= min_count]``, then a pixel is kept only when its 3x3 neighbourhood holds at least
   ``min_neighbours`` other pixels of ``M`` (the frame form of a background-activity filter), then a square
   dilation of ``dilate_px`` joins fragments of one object.
3. 8-connected components of the mask (OpenCV); a component whose box area (px^2) lies in
   ``[min_area, max_area]`` is a detection ``(x0, y0, x1, y1)`` (inclusive pixel bounds).
4. IoU tracker: detections are matched to the live tracks' last boxes by the Hungarian method on ``1 - IoU``,
   with ``IoU >= iou_threshold``; an unmatched detection starts a tentative track; a track is confirmed after
   ``min_hits`` matched frames and ended after ``max_age`` frames without a match.

Output (the detector output contract): every event of frame ``k`` inside the box of a track confirmed and
matched in frame ``k`` gets ``label = 1``, ``target = track id`` and ``score = 1``; other events 0. The
``uav_tracks`` table holds one row per confirmed matched track per frame with ``t_us`` the frame's middle
(rounded down to a microsecond): ``t_us, target, cx, cy, x0, y0, x1, y1`` (px).

Cost per frame: O(W H) for the image operations plus O(events) for counting and labelling.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from dataset.eventfile import EventFile, EventFileWriter
from dataset.errors import EsuavError


@dataclass(frozen=True)
class FrameBaselineParams:
    """Options of :func:`run_frame_baseline` (px, us)."""

    frame_us: float = 33_333.33     # us, frame period (FRED's 33.33 ms)
    min_count: int = 1              # events at a pixel for it to count
    min_neighbours: int = 2         # other active pixels in the 3x3 neighbourhood to survive denoising
    dilate_px: int = 2              # px, half side of the square dilation (0: none)
    min_area: int = 4               # px^2, smallest component box kept
    max_area: int = 128 * 128       # px^2, largest component box kept
    iou_threshold: float = 0.1      # 1, smallest IoU of a match
    min_hits: int = 2               # frames before a track is confirmed
    max_age: int = 3                # frames without a match before a track ends


def detect_frame(x: np.ndarray, y: np.ndarray, width: int, height: int, prm: FrameBaselineParams) -> np.ndarray:
    """Detections of one frame's events: int64 rows ``(x0, y0, x1, y1)``, inclusive px."""
    import cv2

    if x.size == 0:
        return np.zeros((0, 4), np.int64)
    count = np.bincount(y.astype(np.int64) * width + x, minlength=width * height).reshape(height, width)
    mask = (count >= prm.min_count).astype(np.uint8)
    if prm.min_neighbours > 0:
        neigh = cv2.boxFilter(mask, cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
        mask = ((mask > 0) & (neigh.astype(np.int32) - 1 >= prm.min_neighbours)).astype(np.uint8)
    if prm.dilate_px > 0:
        k = 2 * prm.dilate_px + 1
        mask = cv2.dilate(mask, np.ones((k, k), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return np.zeros((0, 4), np.int64)
    s = stats[1:].astype(np.int64)
    area = s[:, 2] * s[:, 3]
    s = s[(area >= prm.min_area) & (area <= prm.max_area)]
    return np.stack([s[:, 0], s[:, 1], s[:, 0] + s[:, 2] - 1, s[:, 1] + s[:, 3] - 1], axis=1)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix of inclusive-pixel boxes ``a`` (n x 4) and ``b`` (m x 4)."""
    if a.size == 0 or b.size == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    ix = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]) + 1
    iy = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]) + 1
    inter = np.clip(ix, 0, None) * np.clip(iy, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0] + 1) * (r[:, 3] - r[:, 1] + 1)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None, :] - inter)


class IouTracker:
    """The simple IoU tracker of step 4 (state: plain arrays of the live tracks)."""

    def __init__(self, prm: FrameBaselineParams) -> None:
        self.prm = prm
        self.ids = np.zeros(0, np.int64)
        self.boxes = np.zeros((0, 4), np.int64)
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.next_id = 1

    def step(self, det: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feeds one frame's detections; returns (ids, boxes) of the confirmed tracks matched in this frame."""
        from scipy.optimize import linear_sum_assignment

        prm = self.prm
        matched_t = np.zeros(self.ids.size, bool)
        matched_d = np.full(det.shape[0], -1, np.int64)
        if self.ids.size and det.shape[0]:
            iou = box_iou(self.boxes, det)
            r, c = linear_sum_assignment(1.0 - iou)
            ok = iou[r, c] >= prm.iou_threshold
            r, c = r[ok], c[ok]
            matched_t[r] = True
            matched_d[c] = r
            self.boxes[r] = det[c]
            self.hits[r] += 1
            self.misses[r] = 0
        self.misses[~matched_t] += 1
        out_mask = matched_t & (self.hits >= prm.min_hits)
        out_ids, out_boxes = self.ids[out_mask].copy(), self.boxes[out_mask].copy()
        keep = self.misses <= prm.max_age
        self.ids, self.boxes, self.hits, self.misses = (self.ids[keep], self.boxes[keep], self.hits[keep],
                                                        self.misses[keep])
        new = det[matched_d < 0]
        if new.shape[0]:
            k = new.shape[0]
            self.ids = np.r_[self.ids, np.arange(self.next_id, self.next_id + k)]
            self.next_id += k
            self.boxes = np.r_[self.boxes, new]
            self.hits = np.r_[self.hits, np.ones(k, np.int64)]
            self.misses = np.r_[self.misses, np.zeros(k, np.int64)]
            if prm.min_hits <= 1:
                out_ids, out_boxes = np.r_[out_ids, self.ids[-k:]], np.r_[out_boxes, new]
        return out_ids, out_boxes


def label_in_boxes(x: np.ndarray, y: np.ndarray, ids: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """int32 target per event: the id of the first box (in order) holding the event, 0 outside every box."""
    tgt = np.zeros(x.size, np.int32)
    for i, b in zip(ids, boxes):
        inside = (tgt == 0) & (x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])
        tgt[inside] = i
    return tgt


def run_frame_baseline(src: str | os.PathLike, out: str | os.PathLike, *,
                       params: FrameBaselineParams = FrameBaselineParams()) -> dict:
    """Runs the baseline over an event file; writes the prediction file ``out`` (atomically).

    Returns:
        ``{"n_events", "n_frames", "n_tracks"}``.
    """
    if params.frame_us <= 0:
        raise EsuavError("frame period must be positive")
    rows: list[np.ndarray] = []
    with EventFile(src) as ef:
        w, h = ef.info.width, ef.info.height
        trk = IouTracker(params)
        n_frames = 0
        with EventFileWriter(out, width=w, height=h, labels=("label", "target", "score"),
                             attrs={"detector": "frame", "source": os.path.basename(os.fspath(src))}) as wr:
            if ef.n_events:
                t0 = int(ef.read(0, 1).t[0])
                t_end = int(ef.read(ef.n_events - 1, ef.n_events).t[0])
                n_frames = int((t_end - t0) // params.frame_us) + 1
                for k in range(n_frames):
                    a = t0 + int(np.floor(k * params.frame_us))
                    b = t0 + int(np.floor((k + 1) * params.frame_us))
                    i0, i1 = ef.index_range(a, b)
                    if k == n_frames - 1:
                        i1 = ef.n_events
                    ev = ef.read(i0, i1)
                    det = detect_frame(ev.x, ev.y, w, h, params)
                    ids, boxes = trk.step(det)
                    tgt = label_in_boxes(ev.x, ev.y, ids, boxes)
                    lab = (tgt > 0).astype(np.uint8)
                    wr.append(ev, label=lab, target=tgt, score=lab.astype(np.float32))
                    if ids.size:
                        tm = a + (b - a) // 2
                        rows.append(np.column_stack([np.full(ids.size, tm), ids, boxes]))
            r = np.concatenate(rows).astype(np.float64) if rows else np.zeros((0, 6))
            wr.add_table("uav_tracks", {
                "t_us": r[:, 0].astype(np.int64), "target": r[:, 1].astype(np.int32),
                "cx": (r[:, 2] + r[:, 4]) / 2, "cy": (r[:, 3] + r[:, 5]) / 2,
                "x0": r[:, 2], "y0": r[:, 3], "x1": r[:, 4], "y1": r[:, 5]})
    return {"n_events": int(ef.n_events), "n_frames": n_frames,
            "n_tracks": int(np.unique(r[:, 1]).size) if r.size else 0}
