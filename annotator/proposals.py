"""Proposals: UAV tracks found by a detector (or read from another tool's box file) that the person can accept
as tracker seeds or reject. Plain Python, no viser.

A proposal is one track of a ``uav_tracks``-like table (columns ``t_us, target, cx, cy, x0, y0, x1, y1[,
score]``; us, px): its rows of one ``target``, in time order. Sources:

* the ASUMOT detector (:class:`tracker.detector.pipeline.Detector`, docs/detector.md) run over the recording in
  a background job with progress and cancel (:meth:`Proposals.detect`);
* a box file of another tool, MOT text or FRED ``coordinates.txt``, read by :func:`eval.predictions.load_prediction`
  (frame ``f`` covers ``t0 + (f - 1) P <= t < t0 + f P``, ``P`` = 33.33 ms, ``t0`` the recording's first event;
  a track row sits at its frame's middle) (:meth:`Proposals.load_boxes`).

Accepting a proposal adds one tracker seed (an ordinary annotation edit, undoable, saved with the project)
at its first row's centre ``(t_us[0], cx[0], cy[0])``, for a new UAV or an existing one; where the seed type
takes an initial velocity (``vx, vy`` px/s), it is the displacement to the next row over their time difference.
Rejecting hides it. Neither touches the labels: only an accepted proposal's seed does, through propagation.

The proposals and the decisions are cached beside the project in ``<project>.proposals.json`` (written
atomically), keyed by the recording's identity (:func:`tracker.project.recording_fingerprint`: size and
SHA-256 of its first and last MiB) and the source (detector configuration, or the box file's path, size and
mtime). A cache made for another recording or source is ignored and rebuilt on the next run.
"""

from __future__ import annotations

import inspect
import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from dataset.atomic import write_text
from dataset.errors import EsuavError

from annotator.jobs import Job, JobRunner
from annotator.listeners import Listeners

CACHE_VERSION = 1
COLUMNS = ("t_us", "cx", "cy", "x0", "y0", "x1", "y1", "score")
OPEN, ACCEPTED, REJECTED = "open", "accepted", "rejected"
DETECT_CHUNK = 1 << 18


@dataclass(frozen=True)
class Proposal:
    """One proposed UAV track: rows in time order (``t_us`` us; centre and box px; score 0..1).

    ``state`` is ``open`` / ``accepted`` / ``rejected``; an accepted one names the UAV and tracker it seeded.
    """

    id: int
    t_us: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    score: np.ndarray
    state: str = OPEN
    uav: int | None = None
    tracker: int | None = None

    @property
    def t_first(self) -> int:
        return int(self.t_us[0])

    @property
    def t_last(self) -> int:
        return int(self.t_us[-1])

    def at(self, t_us: int, *, tolerance_us: int = 40_000) -> int | None:
        """Row index nearest to ``t_us`` when one lies within ``tolerance_us``, else None."""
        i = int(np.searchsorted(self.t_us, t_us))
        best = None
        for j in (i - 1, i):
            if 0 <= j < self.t_us.size and abs(int(self.t_us[j]) - t_us) <= tolerance_us:
                if best is None or abs(int(self.t_us[j]) - t_us) < abs(int(self.t_us[best]) - t_us):
                    best = j
        return best

    def spans(self, *, gap_us: int = 100_000) -> list[tuple[int, int]]:
        """Time spans (us) of the rows, split where two rows are more than ``gap_us`` apart."""
        t = self.t_us
        cut = np.flatnonzero(np.diff(t) > gap_us)
        starts = np.r_[0, cut + 1]
        ends = np.r_[cut, t.size - 1]
        return [(int(t[a]), int(t[b])) for a, b in zip(starts, ends)]

    def seed(self, *, t_start_us: int, t_end_us: int, width: int, height: int) -> dict:
        """The seed an accepted proposal gives: ``{"t_us", "x", "y", "vx", "vy"}`` (us, px, px/s; the velocity
        None for a single-row proposal), clipped onto the sensor and the recording."""
        t = int(min(max(int(self.t_us[0]), t_start_us), t_end_us))
        x = float(min(max(float(self.cx[0]), 0.0), width - 1))
        y = float(min(max(float(self.cy[0]), 0.0), height - 1))
        vx = vy = None
        if self.t_us.size >= 2 and self.t_us[1] > self.t_us[0]:
            dt = (int(self.t_us[1]) - int(self.t_us[0])) * 1e-6
            vx = float(self.cx[1] - self.cx[0]) / dt
            vy = float(self.cy[1] - self.cy[0]) / dt
        return {"t_us": t, "x": x, "y": y, "vx": vx, "vy": vy}


def from_tracks(tracks: dict, *, min_rows: int = 1) -> list[Proposal]:
    """One proposal per ``target`` of a ``uav_tracks``-like table (ids 1.. in order of first appearance)."""
    if tracks is None or "t_us" not in tracks or np.asarray(tracks["t_us"]).size == 0:
        return []
    t = np.asarray(tracks["t_us"], np.int64)
    n = t.size
    cols = {}
    for c in COLUMNS[1:]:
        if c in tracks:
            cols[c] = np.asarray(tracks[c], np.float64)
        elif c == "score":
            cols[c] = np.ones(n)
        else:
            raise EsuavError(f"the track table has no {c!r} column")
    tgt = np.asarray(tracks["target"], np.int64)
    out: list[tuple[int, Proposal]] = []
    for k in np.unique(tgt).tolist():
        sel = np.flatnonzero(tgt == k)
        sel = sel[np.argsort(t[sel], kind="stable")]
        if sel.size < min_rows:
            continue
        out.append((int(t[sel[0]]), Proposal(0, t[sel], *(cols[c][sel] for c in COLUMNS[1:]))))
    out.sort(key=lambda p: p[0])
    return [replace(p, id=i) for i, (_, p) in enumerate(out, 1)]


def cache_path(project_path: str | os.PathLike) -> Path:
    """``<project>.proposals.json`` beside the project (``project.json`` -> ``project.proposals.json``)."""
    p = Path(project_path)
    return p.with_name((p.name[:-5] if p.name.endswith(".json") else p.name) + ".proposals.json")


def recording_key(recording: str | os.PathLike) -> dict:
    """The recording's identity: size and SHA-256 of its first and last MiB (not its path: a moved folder keeps
    its proposals)."""
    from tracker.project import recording_fingerprint

    fp = recording_fingerprint(recording)
    return {k: fp[k] for k in ("size", "sha256_head", "sha256_tail")}


def boxes_key(path: str | os.PathLike) -> dict:
    st = os.stat(path)
    return {"kind": "boxes", "path": os.path.abspath(path), "size": int(st.st_size), "mtime_ns": int(st.st_mtime_ns)}


def _to_json(p: Proposal) -> dict:
    d = {"id": p.id, "state": p.state, "uav": p.uav, "tracker": p.tracker}
    d["t_us"] = p.t_us.astype(np.int64).tolist()
    for c in COLUMNS[1:]:
        d[c] = [round(float(v), 3) for v in getattr(p, c)]
    return d


def _from_json(d: dict) -> Proposal:
    t = np.asarray(d["t_us"], np.int64)
    cols = [np.asarray(d[c], np.float64) for c in COLUMNS[1:]]
    if t.ndim != 1 or t.size == 0 or any(c.shape != t.shape for c in cols) or np.any(np.diff(t) < 0):
        raise ValueError("bad proposal rows")
    state = str(d.get("state", OPEN))
    if state not in (OPEN, ACCEPTED, REJECTED):
        raise ValueError(f"bad state {state!r}")
    uav, trk = d.get("uav"), d.get("tracker")
    return Proposal(int(d["id"]), t, *cols, state, None if uav is None else int(uav), None if trk is None else int(trk))


#: Fixed-lag smoothing of the proposals' detector, us (tracker/detector/smoothing.py): a proposal starts where the
#: drone's events start, up to this long before the detector's causal UAV track (docs/annotator.md, "Proposals";
#: the lag recommended for files from the detector's validation scenes, docs/detector.md "Fixed-lag smoothing").
PROPOSAL_LAG_US = 300_000


def proposal_config(*, lag_us: int = PROPOSAL_LAG_US):
    """The detector configuration of the proposals: the defaults with a smoothing lag (us)."""
    from tracker.detector.config import DetectorConfig

    return DetectorConfig(lag_us=int(lag_us))


def default_detector(width: int, height: int, *, lag_us: int = PROPOSAL_LAG_US):
    """The ASUMOT detector with the proposals' configuration (the packaged verifier); only its tracks are used."""
    from tracker.detector.pipeline import Detector
    from tracker.detector.smoothing import LaggedDetector

    cfg = proposal_config(lag_us=lag_us)
    return LaggedDetector(Detector(width=width, height=height, config=cfg), lag_us=cfg.lag_us)


def detector_key(*, lag_us: int = PROPOSAL_LAG_US) -> dict:
    try:
        cfg = repr(proposal_config(lag_us=lag_us))
    except Exception as e:  # the detector is missing: the run will say so
        cfg = f"unavailable ({e.__class__.__name__})"
    return {"kind": "detector", "detector": "ASUMOT", "config": cfg}


@dataclass
class Proposals:
    """The proposals of one annotation (an :class:`annotator.model.Annotation`), their cache and their job.

    Args:
        ann: the annotation.
        make_detector: ``(width, height) -> detector`` with ``process(events)`` and ``finish() -> uav_tracks``
            (default: :func:`default_detector`).
        key: identity of the detector's results (default: :func:`detector_key`).
    """

    ann: object
    make_detector: Callable[[int, int], object] = default_detector
    key: dict | None = None
    items: list[Proposal] = field(default_factory=list)
    source: dict | None = None
    message: str = ""
    version: int = 0

    def __post_init__(self) -> None:
        self._notify = Listeners()
        self.jobs = JobRunner(on_update=self._job_update)
        self._rec_key = None
        self.load_cache()

    # -- cache -----------------------------------------------------------------------------------
    @property
    def cache_file(self) -> Path | None:
        pp = self.ann.project_path
        return None if pp is None else cache_path(pp)

    def recording_key(self) -> dict:
        if self._rec_key is None:
            self._rec_key = recording_key(self.ann.source.recording)
        return self._rec_key

    def load_cache(self) -> bool:
        """Loads the cached proposals when the cache was made for this recording; returns whether it did.
        A cache for another recording, or one that cannot be read, is ignored (the next run rewrites it)."""
        path = self.cache_file
        if path is None or not path.is_file():
            return False
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            if d.get("version") != CACHE_VERSION or d.get("recording") != self.recording_key():
                self.message = "the proposal cache was made for another recording: ignored (run again)"
                return False
            items = [_from_json(x) for x in d["proposals"]]
            source = dict(d["source"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            self.message = f"the proposal cache is unreadable ({e.__class__.__name__}): ignored (run again)"
            return False
        self.items, self.source = items, source
        self._changed()
        return True

    def save_cache(self) -> None:
        path = self.cache_file
        if path is None or self.source is None:
            return
        d = {"version": CACHE_VERSION, "recording": self.recording_key(), "source": self.source,
             "proposals": [_to_json(p) for p in self.items]}
        write_text(path, json.dumps(d) + "\n")

    # -- listeners -------------------------------------------------------------------------------
    def subscribe(self, fn: Callable[[str], None]) -> None:
        """``fn(what)`` after a change: ``"proposals"`` (new set or decision), ``"progress"``, ``"job"``."""
        self._notify.subscribe(fn)

    def _changed(self) -> None:
        self.version += 1
        self._notify("proposals")

    def _job_update(self, job: Job) -> None:
        if job.state == "failed":
            self.message = f"the detector failed: {job.message}; the labels are unchanged"
        elif job.state == "cancelled":
            self.message = "the detector run was cancelled; the proposals are unchanged"
        self._notify("job")

    # -- sources ---------------------------------------------------------------------------------
    def _set(self, items: list[Proposal], source: dict) -> None:
        self.items, self.source = items, source
        self.save_cache()
        self._changed()

    def detect(self, *, chunk: int = DETECT_CHUNK, force: bool = False) -> Job:
        """Runs the detector over the whole recording in the background (progress 0..1, cancel); on success its
        UAV tracks replace the proposals. A cached result of the same detector on this recording is reused
        unless ``force``. A failure leaves the proposals and the labels as they were (``message`` says why)."""
        key = self.key or detector_key()
        src = self.ann.source
        if not force and self.source == key and self.items:
            def cached(job: Job) -> bool:
                self.message = f"{len(self.items)} proposals (cached)"
                return True

            return self.jobs.submit("detect", cached)

        def work(job: Job) -> bool:
            det = self.make_detector(src.width, src.height)
            last = 0.0
            for i0 in range(0, src.n_events, chunk):
                if job.cancel_event.is_set():
                    return False
                i1 = min(src.n_events, i0 + chunk)
                det.process(src.read(i0, i1))
                job.progress = i1 / src.n_events
                now = time.monotonic()
                if now - last > 0.1:
                    last = now
                    self._notify("progress")
            items = from_tracks(det.finish())
            self._set(items, key)
            self.message = f"the detector proposes {len(items)} UAV track(s)"
            return True

        self.message = "running the detector ..."
        return self.jobs.submit("detect", work)

    def load_boxes(self, path: str | os.PathLike, *, frame_hz: float = 30.0, box_format: str = "auto") -> int:
        """Reads a MOT text or FRED ``coordinates.txt`` box file as proposals (replacing the current ones).
        Returns how many. Raises :class:`EsuavError` for a missing or malformed file (nothing changes)."""
        from eval.predictions import BoxPrediction, load_prediction

        path = os.fspath(path)
        if not path.lower().endswith((".txt", ".csv")):
            raise EsuavError("a box file is MOT or FRED text (.txt)", path=path)
        pred = load_prediction(path, frame_hz=frame_hz, box_format=box_format)
        try:
            if not isinstance(pred, BoxPrediction):
                raise EsuavError("not a box file (MOT text or FRED coordinates.txt)", path=path)
            pred.set_origin(self.ann.source.t_start_us)
            items = from_tracks(pred.tracks)
        finally:
            pred.close()
        self._set(items, boxes_key(path) | {"format": pred.format, "frame_hz": float(frame_hz)})
        self.message = f"{len(items)} proposal(s) from {os.path.basename(path)}"
        return len(items)

    # -- decisions -------------------------------------------------------------------------------
    def get(self, pid: int) -> Proposal:
        for p in self.items:
            if p.id == pid:
                return p
        raise EsuavError(f"there is no proposal {pid}")

    def open(self) -> list[Proposal]:
        """The proposals still to decide, in order of first appearance."""
        return [p for p in self.items if p.state == OPEN]

    def visible(self) -> list[Proposal]:
        """What the views show: every proposal not rejected."""
        return [p for p in self.items if p.state != REJECTED]

    def _replace(self, new: list[Proposal]) -> None:
        by = {p.id: p for p in new}
        self.items = [by.get(p.id, p) for p in self.items]
        self.save_cache()
        self._changed()

    def accept(self, pids: list[int] | int, *, target: int | None = None) -> list[int]:
        """Accepts proposals: one seed each, all in one undoable edit. ``target`` None gives each proposal a new
        UAV; an id puts every seed into that UAV. Returns the new tracker ids."""
        pids = [pids] if isinstance(pids, int) else list(pids)
        props = [self.get(k) for k in pids]
        if not props:
            raise EsuavError("no proposal to accept")
        if target is not None and int(target) not in self.ann.spec.target_ids():
            raise EsuavError(f"there is no UAV {target}")
        done = [p for p in props if p.state == ACCEPTED]
        if done:
            raise EsuavError(f"proposal {done[0].id} was already accepted (UAV {done[0].uav})")
        src = self.ann.source
        seeds = [p.seed(t_start_us=src.t_start_us, t_end_us=src.t_end_us, width=src.width, height=src.height)
                 for p in props]
        ids = add_seeds(self.ann, seeds, target=target, what=f"accept proposal(s) {', '.join(map(str, pids))}")
        spec = self.ann.spec
        self._replace([replace(p, state=ACCEPTED, tracker=tid, uav=spec.tracker(tid).target)
                       for p, tid in zip(props, ids)])
        return ids

    def accept_all(self) -> list[int]:
        """Accepts every open proposal, each as a new UAV."""
        pids = [p.id for p in self.open()]
        if not pids:
            raise EsuavError("no open proposal to accept")
        return self.accept(pids)

    def reject(self, pid: int) -> None:
        """Hides a proposal (an accepted one keeps its seed: delete the tracker for that)."""
        self._replace([replace(self.get(pid), state=REJECTED)])

    def reopen(self, pid: int) -> None:
        self._replace([replace(self.get(pid), state=OPEN, uav=None, tracker=None)])

    def near(self, t_us: int, x: float, y: float, *, radius_px: float = 30.0) -> Proposal | None:
        """The visible proposal whose row nearest in time to ``t_us`` has its box (grown by ``radius_px``)
        around ``(x, y)``, nearest centre first."""
        best, dbest = None, None
        for p in self.visible():
            j = p.at(t_us)
            if j is None:
                continue
            if not (p.x0[j] - radius_px <= x <= p.x1[j] + radius_px and p.y0[j] - radius_px <= y <= p.y1[j] + radius_px):
                continue
            d = (p.cx[j] - x) ** 2 + (p.cy[j] - y) ** 2
            if dbest is None or d < dbest:
                best, dbest = p, d
        return best

    def boxes_at(self, t_us: int, window_us: int) -> list[tuple[Proposal, int]]:
        """``(proposal, row)`` of each visible proposal with a row in ``[t_us, t_us + window_us]`` (the last one)."""
        out = []
        for p in self.visible():
            i = int(np.searchsorted(p.t_us, t_us + window_us, side="right")) - 1
            if i >= 0 and p.t_us[i] >= t_us - 34_000:
                out.append((p, i))
        return out

    def cancel(self) -> bool:
        return self.jobs.cancel()

    def close(self) -> None:
        self.jobs.cancel()
        job = self.jobs.current
        if job is not None:
            job.wait(10.0)


def _takes_velocity() -> bool:
    from annotator import spec as S

    try:
        return "vx" in inspect.signature(S.add_seed).parameters
    except (TypeError, ValueError):
        return False


def add_seeds(ann, seeds: list[dict], *, target: int | None = None, what: str = "seeds") -> list[int]:
    """Adds several seeds to an annotation as one undoable edit (each a new UAV when ``target`` is None).
    A seed's ``vx, vy`` (px/s) are passed on when the annotation's seed type takes a velocity."""
    from annotator import spec as S

    vel = _takes_velocity()

    def fn(spec):
        t_aff, ids = S.NO_TIME, []
        for s in seeds:
            kw = {"t_us": s["t_us"], "x": s["x"], "y": s["y"], "target": target}
            if vel and s.get("vx") is not None:
                kw.update(vx=s["vx"], vy=s["vy"])
            spec, t, tid = S.add_seed(spec, ann.sensor, **kw)
            t_aff, ids = min(t_aff, t), ids + [tid]
        return spec, t_aff, ids

    return ann.edit(what, fn)
