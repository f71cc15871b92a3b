"""Replay of an annotation project into per-event labels (``esuav label``): deterministic, streamed.

1. Every check against the recording runs first (:func:`validate_project`, the rules of :mod:`tracker.schema`):
   it exists, matches the project's fingerprint (file size and hashes, event count), the seeds lie on the sensor
   and inside the recording's time span. Nothing is written before they pass.
2. Backward pass, only for trackers with ``start_us``: one backward :class:`BlobTracker` over the events in
   ``[start_us, seed)``, read in reverse blocks through the event file's time index (a recording in another
   format is first copied to a temporary event file). Its labels are kept sparse (index, target): they are few.
3. Forward pass over the whole recording in chunks: trackers are seeded when the stream reaches their seed
   time (so the active capacity stays small), each handles ``[seed, end_us)`` until lost. An event's label comes
   from the forward pass, or from the backward pass where the forward pass gave none.
   Both passes run the tracker of :func:`tracker.uav.tracker.make_tracker` (the UAV layer with the project's
   ``uavs`` options; plain blob trackers when every UAV has it off) and feed events through
   :class:`tracker.replay.SeededRun`, the same code the annotator's block-wise propagation uses: it fixes where each seed enters the stream and that a pass starts at its first seed, so
   that the annotator's labels equal these exactly.
4. Output: the event file with ``labels/label`` and ``labels/target`` and the table ``/tracks/blob_tracks``
   (one row per tracker per millisecond: ``blob_id, target, t_us, x, y, vx, vy, l1, l2, theta, status,
   direction``), written atomically.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field

import numpy as np

from dataset.atomic import make_work_dir, remove_stale_temporaries, remove_stale_work_dirs
from dataset.errors import EsuavError
from dataset.eventfile import EventFile, EventFileWriter
from dataset.events import Events
from dataset.progress import progress
from dataset.readers import open_recording
from dataset.recording import DEFAULT_CHUNK
from tracker.project import Project, recording_fingerprint
from tracker.replay import SeededRun, direction_seeds
from tracker.schema import RecordingBounds, check_bounds, check_fingerprint
from tracker.uav.state import auto_target, is_auto_id
from tracker.uav.tracker import make_tracker

WORK_PREFIX = ".esuav-label-"  # scratch folders: .esuav-label-<pid>-<hex>
TRACK_COLUMNS = ("blob_id", "target", "t_us", "x", "y", "vx", "vy", "l1", "l2", "theta", "status", "direction")


@dataclass
class LabelResult:
    """What a replay produced.

    Attributes:
        n_events, n_labelled: counts. label, target: per-event arrays (only when replayed in memory).
        tracks: the blob_tracks table. assigned: events that updated each tracker (id -> count, both passes).
        path: the written event file (None in memory).
    """

    n_events: int
    n_labelled: int
    tracks: dict
    assigned: dict = field(default_factory=dict)
    label: np.ndarray | None = None
    target: np.ndarray | None = None
    path: str | None = None


def _span(rec) -> tuple[int | None, int | None, int | None]:
    info = rec.info
    if info.n_events is not None and info.t_start_us is not None and info.t_end_us is not None:
        return info.n_events, info.t_start_us, info.t_end_us
    from dataset.scan import scan

    sc = scan(rec)
    return sc["n_events"], sc["t_start_us"], sc["t_end_us"]


def validate_project(proj: Project, rec=None):
    """Checks a project against its recording (:func:`tracker.schema.check_recording`); returns
    ``(rec, n_events, t_start_us, t_end_us)``.

    Raises:
        EsuavError: missing, empty or different recording, a field the recording does not allow.
    """
    rpath = proj.recording_path()
    if rec is None:
        if not os.path.exists(rpath):
            raise EsuavError(f"recording: the project's recording {rpath} does not exist", path=proj.path)
        rec = open_recording(rpath)
    have = recording_fingerprint(rpath) if proj.recording_fingerprint and os.path.isfile(rpath) else None
    check_fingerprint(proj, fingerprint=have)  # before the scan: a different file is refused at once
    n, t0, t1 = _span(rec)
    check_fingerprint(proj, n_events=n)
    if not n:
        raise EsuavError(f"recording {rpath} holds no events", path=proj.path)
    check_bounds(proj, RecordingBounds(rec.info.width, rec.info.height, t0, t1, n))
    return rec, n, t0, t1


def _samples_table(parts: list[tuple[dict, int]], targets: dict[int, int]) -> dict:
    cols = {c: [] for c in TRACK_COLUMNS}
    for smp, direction in parts:
        n = smp["t_us"].shape[0]
        if n == 0:
            continue
        for c in TRACK_COLUMNS:
            if c == "target":
                cols[c].append(np.array([targets.get(int(b), auto_target(b) if is_auto_id(int(b)) else 0)
                                         for b in smp["blob_id"]], np.int32) if n else np.empty(0, np.int32))
            elif c == "direction":
                cols[c].append(np.full(n, direction, np.int8))
            else:
                cols[c].append(smp[c])
    dtypes = {"blob_id": np.int64, "target": np.int32, "t_us": np.int64, "status": np.int8, "direction": np.int8}
    out = {c: (np.concatenate(v) if v else np.empty(0, dtypes.get(c, np.float32))) for c, v in cols.items()}
    order = np.lexsort((out["t_us"], out["blob_id"]))
    return {c: v[order] for c, v in out.items()}


def _count(assigned: dict, a: np.ndarray) -> None:
    ids, cnt = np.unique(a[a >= 0], return_counts=True)
    for i, c in zip(ids.tolist(), cnt.tolist()):
        assigned[i] = assigned.get(i, 0) + c


def _backward(proj: Project, ef: EventFile, params, chunk_size: int, assigned: dict, uavs: dict):
    """Backward pass: sparse labels (global index, target) and samples."""
    seeds = direction_seeds(proj.trackers, -1)
    back = [t for t in proj.trackers if t.start_us is not None and t.start_us < t.t_us]
    w, h = ef.info.width, ef.info.height
    run = SeededRun(make_tracker(width=w, height=h, params=params, capacity=max(1, len(seeds)), direction=-1,
                                 uavs=uavs), seeds)
    trk = run.tracker
    i0, _ = ef.index_range(min(t.start_us for t in back), min(t.start_us for t in back) + 1)
    i1, _ = ef.index_range(max(t.t_us for t in back), max(t.t_us for t in back) + 1)
    idx_parts, tgt_parts, smp_parts = [], [], []
    stop = i1
    while stop > i0:
        start = max(i0, stop - chunk_size)
        ev = ef.read(start, stop)
        rev = Events(*(a[::-1] for a in ev))
        res = run.feed(rev)
        hit = np.flatnonzero(res.label)
        idx_parts.append(stop - 1 - hit)
        tgt_parts.append(res.target[hit])
        _count(assigned, res.assign)
        smp_parts.append(trk.samples(clear=True))
        stop = start
    idx = np.concatenate(idx_parts) if idx_parts else np.empty(0, np.int64)
    tgt = np.concatenate(tgt_parts) if tgt_parts else np.empty(0, np.int32)
    order = np.argsort(idx, kind="stable")
    smp = {k: np.concatenate([p[k] for p in smp_parts]) for k in smp_parts[0]} if smp_parts else None
    return idx[order], tgt[order], smp


def remove_leftovers(out: str | os.PathLike) -> list[tuple[str, int]]:
    """Removes what killed runs left beside ``out``: scratch folders and output temporaries of processes that
    no longer run. Returns ``(path, bytes)`` of each."""
    folder = os.path.dirname(os.path.abspath(out))
    return remove_stale_work_dirs(folder, WORK_PREFIX) + remove_stale_temporaries(folder)


def replay_labels(proj: Project, *, out: str | os.PathLike | None = None, chunk_size: int = DEFAULT_CHUNK,
                  show_progress: bool = False, compression: str | None = "lzf") -> LabelResult:
    """Replays ``proj`` on its recording.

    Args:
        out: event file to write (labels + blob_tracks table), atomically; None keeps the labels in memory.
        chunk_size: events per streamed chunk.
    """
    rec, n_total, _, _ = validate_project(proj)
    params = proj.blob_params()
    uavs = proj.uav_options()
    w, h = rec.info.width, rec.info.height
    out = None if out is None else os.fspath(out)
    if out is not None and not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        raise EsuavError("output folder does not exist", path=os.path.dirname(os.path.abspath(out)))
    targets = {t.id: t.target for t in proj.trackers}
    assigned: dict[int, int] = {}
    tmpdir = None
    b_idx = np.empty(0, np.int64)
    b_tgt = np.empty(0, np.int32)
    parts: list[tuple[dict, int]] = []
    try:
        if any(t.start_us is not None and t.start_us < t.t_us for t in proj.trackers):
            if isinstance(rec, EventFile):
                ef = rec
            else:  # random access for the reverse reads
                tmpdir = make_work_dir(os.path.dirname(os.path.abspath(out or ".")), WORK_PREFIX)
                tmp = os.path.join(tmpdir, "events.h5")
                with EventFileWriter(tmp, width=w, height=h, compression=None) as wr:
                    for c in rec.chunks(chunk_size):
                        wr.append(c)
                ef = EventFile(tmp)
            b_idx, b_tgt, bsmp = _backward(proj, ef, params, chunk_size, assigned, uavs)
            if bsmp is not None:
                parts.append((bsmp, -1))
            if ef is not rec:
                ef.close()

        run = SeededRun(make_tracker(width=w, height=h, params=params, capacity=16, direction=1, uavs=uavs),
                        direction_seeds(proj.trackers, 1))
        trk = run.tracker
        offset = 0
        n_lab = 0
        labels_mem, targets_mem = [], []
        writer = (EventFileWriter(out, width=w, height=h, labels=("label", "target"), compression=compression,
                                  attrs={"labelled_by": "esuav label",
                                         "project": os.path.abspath(proj.path) if proj.path else "",
                                         "tracker_params": json.dumps(params.to_dict())})
                  if out is not None else None)
        ctx = writer if writer is not None else _Null()
        with ctx:
            for c in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="label"):
                n = c.size
                if n == 0:
                    continue
                res = run.feed(c)
                label, target = res.label, res.target
                lo, hi = np.searchsorted(b_idx, [offset, offset + n])
                if hi > lo:
                    rows = b_idx[lo:hi] - offset
                    free = label[rows] == 0
                    label[rows[free]] = 1
                    target[rows[free]] = b_tgt[lo:hi][free]
                _count(assigned, res.assign)
                n_lab += int(np.count_nonzero(label))
                if writer is not None:
                    writer.append(c, label=label, target=target)
                else:
                    labels_mem.append(label)
                    targets_mem.append(target)
                parts.append((trk.samples(clear=True), 1))
                offset += n
            tracks = _samples_table(parts, targets)
            if writer is not None:
                writer.add_table("blob_tracks", tracks)
    finally:
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)
    res = LabelResult(offset, n_lab, tracks, assigned, path=out)
    if out is None:
        res.label = np.concatenate(labels_mem) if labels_mem else np.empty(0, np.uint8)
        res.target = np.concatenate(targets_mem) if targets_mem else np.empty(0, np.int32)
    return res


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
