"""Exports of an annotation: the labelled event file, an EV-UAV-style ``.npz``, and MOT boxes per frame.

* Event file (:mod:`dataset.eventfile`): the recording's events with ``labels/label`` and ``labels/target`` row-aligned,
  plus ``/tracks/blobs`` (trajectory samples, one row per tracker per ms) and ``/tracks/boxes`` (the MOT boxes).
* ``.npz`` like EV-UAV's per-sequence files: columns ``x, y, t`` (us), ``p`` (+1 / -1), ``label`` (0 / 1),
  ``id`` (UAV identity, 0 = background), one row per event (holds the whole recording in memory).
* MOT text: ``frame,id,x,y,w,h,conf,-1,-1,-1`` with frames of 33.33 ms from the recording start (frame 1
  first), the box being the bounding box (px) of the UAV's labelled events in that frame.

All are written to a temporary name and renamed when complete. Events beyond the propagated range are
background (label 0).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from dataset.eventfile import EventFileWriter

from annotator.project_file import write_atomic

FRAME_US = 100_000 / 3  # 33.33 ms
CHUNK = 1 << 20


def _labelled_chunks(ann, chunk: int = CHUNK):
    src = ann.source
    for i0 in range(0, src.n_events, chunk):
        i1 = min(i0 + chunk, src.n_events)
        yield i0, src.read(i0, i1), ann.labels(i0, i1)


def mot_boxes(ann, *, frame_us: float = FRAME_US) -> dict[str, np.ndarray]:
    """Per-frame boxes of every UAV: columns frame (1-based), id, x, y, w, h (px), n (events)."""
    t_start = ann.source.t_start_us
    acc: dict[tuple[int, int], list[int]] = {}
    for _, ev, tgt in _labelled_chunks(ann):
        sel = np.nonzero(tgt > 0)[0]
        if sel.size == 0:
            continue
        fr = ((ev.t[sel] - t_start) / frame_us).astype(np.int64)
        tg = tgt[sel].astype(np.int64)
        x = ev.x[sel].astype(np.int64)
        y = ev.y[sel].astype(np.int64)
        key = fr * (1 << 20) + tg
        order = np.argsort(key, kind="stable")
        key, x, y = key[order], x[order], y[order]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        x0, x1 = np.minimum.reduceat(x, starts), np.maximum.reduceat(x, starts)
        y0, y1 = np.minimum.reduceat(y, starts), np.maximum.reduceat(y, starts)
        n = np.diff(np.r_[starts, key.size])
        for k, a, b, c, d, m in zip(key[starts].tolist(), x0.tolist(), x1.tolist(), y0.tolist(), y1.tolist(),
                                    n.tolist()):
            kk = (k >> 20, k & ((1 << 20) - 1))
            if kk in acc:
                e = acc[kk]
                e[0], e[1], e[2], e[3], e[4] = min(e[0], a), max(e[1], b), min(e[2], c), max(e[3], d), e[4] + m
            else:
                acc[kk] = [a, b, c, d, m]
    keys = sorted(acc)
    rows = np.array([[f + 1, t, e[0], e[2], e[1] - e[0] + 1, e[3] - e[2] + 1, e[4]]
                     for (f, t), e in ((k, acc[k]) for k in keys)], np.int64).reshape(-1, 7)
    return {"frame": rows[:, 0], "id": rows[:, 1], "x": rows[:, 2], "y": rows[:, 3], "w": rows[:, 4],
            "h": rows[:, 5], "n": rows[:, 6]}


def export_mot(ann, path: str | os.PathLike, *, frame_us: float = FRAME_US) -> Path:
    """MOT text boxes (``frame,id,x,y,w,h,conf,-1,-1,-1``), one frame every ``frame_us`` us."""
    b = mot_boxes(ann, frame_us=frame_us)
    lines = [f"{f},{i},{x},{y},{w},{h},1,-1,-1,-1"
             for f, i, x, y, w, h in zip(b["frame"], b["id"], b["x"], b["y"], b["w"], b["h"])]
    write_atomic(path, ("\n".join(lines) + ("\n" if lines else "")).encode())
    return Path(path)


def _samples_table(ann) -> dict[str, np.ndarray]:
    parts = [b.samples for eng in (ann.forward, ann.backward) for b in eng.all_blocks() if b.samples]
    parts = [p for p in parts if p["t_us"].size]
    if not parts:
        return {"blob_id": np.empty(0, np.int64), "t_us": np.empty(0, np.int64)}
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    targets = {t.id: t.target for t in ann.spec.trackers}
    cat["target"] = np.array([targets.get(int(b), 0) for b in cat["blob_id"]], np.int32)
    order = np.lexsort((cat["t_us"], cat["blob_id"]))
    return {k: v[order] for k, v in cat.items()}


def export_event_file(ann, path: str | os.PathLike) -> Path:
    """The labelled event file (:mod:`dataset.eventfile`) with blob trajectories and boxes as track tables."""
    src = ann.source
    with EventFileWriter(path, width=src.width, height=src.height, labels=("label", "target"),
                         attrs={"source": str(src.recording), "annotation": str(ann.project_path or "")}) as w:
        for _, ev, tgt in _labelled_chunks(ann):
            w.append(ev, label=(tgt > 0).astype(np.uint8), target=tgt)
        w.add_table("blobs", _samples_table(ann))
        w.add_table("boxes", mot_boxes(ann), frame_us=FRAME_US)
    return Path(path)


def export_npz(ann, path: str | os.PathLike) -> Path:
    """EV-UAV-style columns x, y, t (us), p (+1/-1), label (0/1), id (UAV, 0 = background)."""
    xs, ys, ts, ps, ls, ids = [], [], [], [], [], []
    for _, ev, tgt in _labelled_chunks(ann):
        xs.append(ev.x)
        ys.append(ev.y)
        ts.append(ev.t)
        ps.append(ev.p.astype(np.int8) * 2 - 1)
        ls.append((tgt > 0).astype(np.uint8))
        ids.append(tgt.astype(np.int32))
    cat = lambda a, dt: np.concatenate(a) if a else np.empty(0, dt)  # noqa: E731
    buf = io.BytesIO()
    np.savez_compressed(buf, x=cat(xs, np.uint16), y=cat(ys, np.uint16), t=cat(ts, np.int64),
                        p=cat(ps, np.int8), label=cat(ls, np.uint8), id=cat(ids, np.int32),
                        width=np.int32(ann.source.width), height=np.int32(ann.source.height))
    write_atomic(path, buf.getvalue())
    return Path(path)


def export_all(ann, folder: str | os.PathLike, stem: str) -> dict[str, Path]:
    """All three exports into ``folder`` as ``<stem>.labels.h5``, ``<stem>.labels.npz``, ``<stem>.mot.txt``."""
    folder = Path(folder)
    return {
        "h5": export_event_file(ann, folder / f"{stem}.labels.h5"),
        "npz": export_npz(ann, folder / f"{stem}.labels.npz"),
        "mot": export_mot(ann, folder / f"{stem}.mot.txt"),
    }
