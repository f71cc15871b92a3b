"""The annotation model: a recording, its trackers and UAVs, the edits with undo / redo, propagation, project file.

Plain Python, no viser: the web app (``annotator.app``) only renders this state and forwards clicks, and tests
drive it directly. Every public method is safe to call from several threads (browser tabs): edits are
serialised by one lock, and the state every tab sees is this one object.

After every edit the project file is saved (atomically) and the propagation is resumed in the background up to
where it had reached, starting from the checkpoint before the edit (``annotator.propagation``).
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from dataset.errors import EsuavError
from tracker.replay import run_seed
from tracker.schema import check_recording
from tracker.state import LOST as STATUS_LOST
from tracker.uav.state import auto_target, is_auto_id

from annotator import project_file, spec as S
from annotator.jobs import Job, JobRunner
from annotator.listeners import Listeners
from annotator.propagation import PropagationEngine
from annotator.render import TrackerMark, Viewport, draw_trackers, render_events
from annotator.source import EventSource

DEFAULT_WINDOW_US = 33_000
WINDOW_MIN_US, WINDOW_MAX_US = 100, 2_000_000  # the view window the page offers
TRAIL_US = 300_000


def default_tracker_factory(width: int, height: int, params: dict | None = None,
                            uavs: dict | Callable[[], dict] | None = None) -> Callable[[int], object]:
    """``direction -> tracker`` for this sensor: :func:`tracker.uav.tracker.make_tracker`, the factory
    ``esuav label`` uses (the shared Numba core with the UAV layer). ``uavs``: ``{target: UavOptions}`` for every
    UAV, or a function returning it at the time a tracker is made."""
    from tracker.params import BlobParams
    from tracker.uav.tracker import make_tracker

    prm = BlobParams(**(params or {}))

    def make(direction: int):
        opts = uavs() if callable(uavs) else uavs
        return make_tracker(width=width, height=height, params=prm, direction=direction, uavs=opts, capacity=16)

    return make


def velocity_from_clicks(first: tuple[int, float, float], second: tuple[int, float, float]) -> tuple[float, float]:
    """Image velocity (px/s) of a drone clicked at ``(t_us, x, y)`` twice (two clicks some windows apart)."""
    dt = (int(second[0]) - int(first[0])) * 1e-6
    if abs(dt) < 1e-3:
        raise EsuavError("the two clicks of a velocity must be at least 1 ms apart")
    return (float(second[1]) - float(first[1])) / dt, (float(second[2]) - float(first[2])) / dt


@dataclass
class TrackerRow:
    """One line of the trackers list (times in us; ``status`` at the view time)."""

    id: int
    target: int
    seed_us: int
    first_us: int | None
    last_us: int | None
    end_us: int | None
    status: str  # "not started", "alive", "lost", "ended", "not propagated"
    n_events: int


@dataclass
class UavRow:
    id: int
    name: str
    n_trackers: int
    n_labelled: int
    first_us: int | None
    last_us: int | None


class Annotation:
    """One annotation project on one recording.

    Args:
        source: the opened recording.
        project_path: where the project autosaves (None: never saved).
        make_tracker: ``direction -> tracker`` (default: :func:`default_tracker_factory` with ``params`` and the
            per-UAV options ``uavs``).
        params: BlobParams overrides stored in the project.
        uavs: the project's ``"uavs"`` list (per-UAV options of the UAV layer, ``tracker.uav.options``).
        block_us: checkpoint spacing, us.
    """

    def __init__(self, source: EventSource, *, project_path: str | os.PathLike | None = None,
                 make_tracker: Callable[[int], object] | None = None, params: dict | None = None,
                 block_us: int = 200_000, uavs: list | None = None) -> None:
        self.source = source
        self.sensor = S.Sensor(source.width, source.height, source.t_start_us, source.t_end_us)
        self.project_path = Path(project_path) if project_path is not None else None
        self.params = dict(params or {})
        self.uavs: list[dict] = [dict(e) for e in (uavs or [])]
        self.make_tracker = make_tracker or default_tracker_factory(source.width, source.height, self.params,
                                                                    self.uav_options)
        self._tracker_kind: bool | None = None
        self.lock = threading.RLock()
        self.spec = S.Spec()
        self.log = S.UndoLog()
        self.forward = PropagationEngine(source, self.make_tracker, direction=1, block_us=block_us)
        self.backward = PropagationEngine(source, self.make_tracker, direction=-1, block_us=block_us)
        self.forward_until_us = source.t_start_us  # how far forward the annotator asked to propagate
        self.view_t_us = source.t_start_us
        self.window_us = DEFAULT_WINDOW_US
        self.jobs = JobRunner(on_update=self._job_update)
        self._notify = Listeners()
        self.last_error: str | None = None
        self.notices: list[str] = []  # what opening the project corrected (shown in the page)
        self.project = None  # the loaded tracker.project.Project (its fields the annotator does not own)
        self._fingerprint: dict | None = None
        self.extra_other: dict = {}  # the project's other ``extra`` entries (review decisions, ...), kept as is
        self._gate = 9.21
        try:
            from tracker.params import BlobParams

            self._gate = float(BlobParams(**self.params).support_gate)
        except Exception:
            pass

    # -- opening / saving ------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike, *, project: str | os.PathLike | None = None,
             show_progress: bool | None = None, **kw) -> "Annotation":
        """Opens a recording or a project file (``.json``); resumes the project when it exists.

        Raises:
            EsuavError: unreadable recording; a project that is corrupt or made for another recording (the
                file is left untouched).
        """
        path = Path(path)
        if path.suffix.lower() == ".json":
            d = project_file.load(path)
            rec = project_file.recording_path(path, d)
            if not rec.exists():
                raise EsuavError(f"the project's recording {rec} does not exist", path=path)
            project = project or path
        else:
            rec, d = path, None
            project = Path(project) if project else project_file.default_project_path(path)
            if Path(project).exists():
                d = project_file.load(project)
                named = project_file.recording_path(project, d)
                if named.resolve() != rec.resolve():
                    raise EsuavError(f"this project was made for {named}, not {rec}; it was left untouched",
                                     path=project)
        source = EventSource.open(rec, show_progress=show_progress)
        params = d["project"].params if d is not None else None
        if d is not None:
            kw.setdefault("uavs", d["project"].uavs)
        ann = cls(source, project_path=project, params=params, **kw)
        if d is not None:
            ann._resume(d)
        return ann

    def recording_info(self) -> dict:
        s = self.source
        return {"n_events": s.n_events, "width": s.width, "height": s.height,
                "t_start_us": s.t_start_us, "t_end_us": s.t_end_us}

    def fingerprint(self) -> dict:
        if self._fingerprint is None:
            self._fingerprint = project_file.fingerprint(self.source.recording, self.source.n_events)
        return self._fingerprint

    def _resume(self, d: dict) -> None:
        info = d.get("recording_info") or {}
        mine = self.recording_info()
        bad = [f"{k} {info[k]} != {mine[k]}" for k in mine if k in info and info[k] != mine[k]]
        fp = d["project"].recording_fingerprint
        if fp:
            have = self.fingerprint()
            bad += [f"{k} differs" for k in ("size", "sha256_head", "sha256_tail") if k in fp and fp[k] != have[k]]
        if bad:
            raise EsuavError("this project was made for another recording (" + ", ".join(bad)
                             + "); it was left untouched", path=self.project_path)
        try:
            check_recording(d["project"], self.sensor_bounds(), fingerprint=self.fingerprint() if fp else None)
        except EsuavError as e:
            raise EsuavError(f"{e}; it was left untouched (fix it, or choose another project with --project)") \
                from None
        self.project = d["project"]
        self.spec = d["spec"]
        self.extra_other = dict(d.get("extra_other") or {})
        from annotator.attributes import check_entries

        try:
            self.uavs = check_entries(d["project"].uavs)
        except EsuavError as e:
            raise EsuavError(f"{e}; the project was left untouched", path=self.project_path) from None
        # the ends of automatic blobs are edits: they live in the spec (undo / redo), not in the entries
        self.uavs = [{k: v for k, v in e.items() if k != "auto_edits"} for e in self.uavs]
        hist = d.get("history") or {}
        self.log.done = list(hist.get("done", []))
        self.log.undone = list(hist.get("undone", []))
        self._resume_session(d.get("session"))
        self._push_seeds()
        if self.spec.trackers:  # resume: recompute the labels where the annotator had them
            self._repropagate()

    def sensor_bounds(self):
        """The recording's sensor size, time span and event count (:class:`tracker.schema.RecordingBounds`)."""
        from tracker.schema import RecordingBounds

        s = self.source
        return RecordingBounds(s.width, s.height, s.t_start_us, s.t_end_us, s.n_events)

    def _resume_session(self, sess) -> None:
        """Takes the saved view; values the page cannot show are clamped, with a notice."""
        s = self.source
        if not isinstance(sess, dict):
            if sess:
                self.notices.append("the saved session is not an object; the view starts at the beginning")
            return
        for key, attr, lo, hi, unit in (("t_us", "view_t_us", s.t_start_us, s.t_end_us, "view time"),
                                        ("window_us", "window_us", WINDOW_MIN_US, WINDOW_MAX_US, "window"),
                                        ("forward_until_us", "forward_until_us", s.t_start_us, s.t_end_us,
                                         "forward propagation end")):
            if key not in sess:
                continue
            v = sess[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
                self.notices.append(f"the saved {unit} {v!r} is not a number; kept {getattr(self, attr)} us")
                continue
            c = int(min(max(v, lo), hi))
            if c != v:
                self.notices.append(f"the saved {unit} {v} us lies outside [{lo}, {hi}] us; set to {c} us")
            setattr(self, attr, c)

    def save(self) -> None:
        """Writes the project file atomically (no-op without a project path)."""
        if self.project_path is None:
            return
        with self.lock:
            project_file.dump(
                self.project_path, recording=self.source.recording, recording_info=self.recording_info(),
                spec=self.spec, params=self.params, fingerprint=self.fingerprint(), base=self.project,
                session={"t_us": self.view_t_us, "window_us": self.window_us,
                         "forward_until_us": self.forward_until_us},
                history={"done": self.log.done[-100:], "undone": self.log.undone[-100:]},
                extra_other=self.extra_other, uavs=self.uav_entries())

    def uav_entries(self) -> list[dict]:
        """The project's ``uavs`` entries of the UAVs that still have a tracker, with the spec's ends of automatic
        blobs as ``auto_edits`` (:mod:`tracker.uav.edits`)."""
        used = set(self.spec.target_ids())
        out = [dict(e) for e in self.uavs if e.get("target") in used]
        have = {e["target"] for e in out}
        out += [{"target": t} for t in sorted({t for t, _ in self.spec.auto_edits} - have) if t in used]
        for e in out:
            edits = self.spec.auto_edits_of(e["target"])
            e.pop("auto_edits", None)
            if edits:
                e["auto_edits"] = [x.to_json() for x in edits]
        return out

    def set_uav_attributes(self, target: int, *, cls: str | None = None, tags: list[str] | None = None) -> None:
        """Sets a UAV's class (drone / bird / other) and / or motion tags (``annotator.attributes``); saved."""
        from annotator.attributes import with_attributes

        with self.lock:
            if int(target) not in self.spec.target_ids():
                raise EsuavError(f"there is no UAV {target}")
            self.uavs = with_attributes(self.uavs, int(target), cls=cls, tags=tags)
            self.save()
        self._notify("edit")

    # -- UAV-level propagation -------------------------------------------------------------------
    def uav_options(self) -> dict:
        """``{target: UavOptions}`` for every UAV of the annotation (the defaults where the project names none)."""
        from tracker.uav.options import uav_options_from_project

        return uav_options_from_project(self.uav_entries(), {t.target for t in self.spec.trackers})

    def set_uav_options(self, target: int, **options) -> None:
        """Sets UAV-level options of UAV ``target`` (``enabled=False``: its trackers are plain blob trackers);
        the propagation is recomputed from that UAV's first seed. Raises EsuavError for an unknown option or a
        value out of range (nothing changes then)."""
        from tracker.uav.options import UavOptions

        with self.lock:
            target = int(target)
            mine = [t for t in self.spec.trackers if t.target == target]
            if not mine:
                raise EsuavError(f"UAV {target} has no tracker")
            if "auto_edits" in options:
                raise EsuavError("automatic blobs are ended with end_auto_blob / delete_auto_blob (undoable edits)")
            old = next((e for e in self.uavs if e.get("target") == target), {"target": target})
            new = {**old, **options, "target": target}
            UavOptions.from_dict(new, where=f"UAV {target}")
            self.uavs = [e for e in self.uavs if e.get("target") != target] + [new]
            self.forward.invalidate_from(self.forward.tau_of(min(t.t_us for t in mine)))
            self.backward.invalidate_from(self.backward.tau0)
            self._push_seeds()
            self.save()
            self._notify("edit")
            self._repropagate()

    # -- listeners -------------------------------------------------------------------------------
    def subscribe(self, fn: Callable[[str], None]) -> None:
        """``fn(what)`` is called after every change: "edit", "progress", "job", "view"."""
        self._notify.subscribe(fn)

    # -- edits -----------------------------------------------------------------------------------
    def _edit(self, what: str, fn) -> object:
        with self.lock:
            before = self.spec
            out = fn(before)
            after, result = (out[0], out[2]) if len(out) == 3 else (out[0], None)
            if after == before:
                return result
            self.spec = after
            self.log.record(what, before, after)
            self._after_change()
        return result

    def _after_change(self) -> None:
        self._push_seeds()
        self.save()
        self._notify("edit")
        self._repropagate()

    def add_seed(self, *, t_us: int, x: float, y: float, target: int | None = None, back: bool = False,
                 vx: float | None = None, vy: float | None = None) -> int:
        """A new tracker seeded at ``(t_us, x, y)`` (us, px) for UAV ``target`` (None: a new UAV), optionally
        with an initial velocity ``(vx, vy)`` px/s. Returns its id."""
        return self._edit(f"seed at ({x:.0f}, {y:.0f})",
                          lambda s: S.add_seed(s, self.sensor, t_us=t_us, x=x, y=y, target=target, back=back,
                                               vx=vx, vy=vy))

    def second_click(self, tracker_id: int, *, t_us: int, x: float, y: float) -> tuple[float, float]:
        """The seed of ``tracker_id`` given again at ``(t_us, x, y)`` (a click some windows later, or the end of a
        drag): sets its initial velocity to the motion between the two (px/s). Returns that velocity."""
        from dataclasses import replace

        with self.lock:
            trk = self.spec.tracker(tracker_id)
            self.sensor.check_point(int(t_us), float(x), float(y))
            vx, vy = velocity_from_clicks((trk.t_us, trk.x, trk.y), (t_us, x, y))
            new = replace(trk, vx=vx, vy=vy)
            self._edit(f"velocity of tracker {tracker_id}",
                       lambda s: (replace(s, trackers=tuple(new if t.id == trk.id else t for t in s.trackers)),
                                  trk.t_us))
            return vx, vy

    def edit(self, what: str, fn) -> object:
        """Applies ``fn(spec) -> (spec, t_affected[, result])`` as one undoable edit (several seeds at once, e.g.
        accepted proposals: ``annotator.proposals.add_seeds``); returns ``result``."""
        return self._edit(what, fn)

    def delete_tracker(self, tracker_id: int) -> None:
        self._edit(f"delete tracker {tracker_id}", lambda s: S.delete_tracker(s, tracker_id))

    def delete_from(self, tracker_id: int, t_us: int) -> None:
        """Ends a tracker at ``t_us`` (us)."""
        self._edit(f"delete tracker {tracker_id} from {t_us / 1e3:.1f} ms",
                   lambda s: S.delete_from(s, self.sensor, tracker_id, t_us))

    def reseed(self, tracker_id: int, *, t_us: int, x: float, y: float) -> int:
        """Ends ``tracker_id`` at ``t_us`` and starts a new tracker of the same UAV at ``(x, y)``. Returns its id."""
        return self._edit(f"re-seed tracker {tracker_id}",
                          lambda s: S.reseed(s, self.sensor, tracker_id, t_us=t_us, x=x, y=y))

    def move_tracker(self, tracker_id: int, target: int | None) -> None:
        self._edit(f"move tracker {tracker_id} to UAV {target}", lambda s: S.move_tracker(s, tracker_id, target))

    def merge_uavs(self, keep: int, other: int) -> None:
        self._edit(f"merge UAV {other} into UAV {keep}", lambda s: S.merge_targets(s, keep, other))

    def rename_uav(self, target: int, name: str) -> None:
        self._edit(f"rename UAV {target}", lambda s: S.rename_target(s, target, name))

    # -- automatic blobs (the UAV layer's; named by UAV, direction and spawn tick: tracker.uav.edits) ----------
    def auto_blob_name(self, blob_id: int) -> tuple[int, int, int]:
        """``(target, direction, spawn_us)`` of the automatic blob ``blob_id`` of the current propagation: the
        name an edit of it is stored under. Raises EsuavError when no such blob has been propagated."""
        from tracker.uav.edits import auto_direction, spawn_us_of

        bid = int(blob_id)
        if not is_auto_id(bid):
            raise EsuavError(f"blob {bid} is not an automatic blob")
        direction = auto_direction(bid)
        eng = self.forward if direction == 1 else self.backward
        first = None
        for b in eng.all_blocks():
            smp = b.samples
            if smp and smp["t_us"].size:
                ts = smp["t_us"][smp["blob_id"] == bid]
                if ts.size:
                    first = int(ts.min() if direction == 1 else ts.max())
                    break  # blocks in processing order: the first block with a sample has the first sample
        if first is None:
            raise EsuavError(f"there is no automatic blob {bid} in the propagation")
        return auto_target(bid), direction, spawn_us_of(first, direction)

    def end_auto_blob(self, blob_id: int, t_us: int) -> tuple[int, int, int]:
        """Ends the automatic blob ``blob_id`` at ``t_us`` (us; its events from then on are not that blob's); an
        undoable edit stored in its UAV's ``uavs`` entry. Returns the blob's name (:meth:`auto_blob_name`)."""
        with self.lock:
            tgt, d, spawn = self.auto_blob_name(blob_id)
            end = int(t_us)
            if d * (end - spawn) < 0:  # before it spawned: delete it
                end = spawn
            self._edit(f"end automatic blob of UAV {tgt} at {end / 1e3:.1f} ms",
                       lambda s: S.end_auto_blob(s, tgt, direction=d, spawn_us=spawn, end_us=end))
            return tgt, d, spawn

    def delete_auto_blob(self, blob_id: int) -> tuple[int, int, int]:
        """Deletes the automatic blob ``blob_id`` (ends it at its spawn: it takes no event); undoable."""
        with self.lock:
            tgt, d, spawn = self.auto_blob_name(blob_id)
            self._edit(f"delete automatic blob of UAV {tgt} spawned at {spawn / 1e3:.1f} ms",
                       lambda s: S.end_auto_blob(s, tgt, direction=d, spawn_us=spawn, end_us=spawn))
            return tgt, d, spawn

    def restore_auto_blob(self, target: int, spawn_us: int, *, direction: int = 1) -> None:
        """Removes the edit of the automatic blob UAV ``target`` spawns at ``spawn_us``; undoable."""
        self._edit(f"restore automatic blob of UAV {target} spawned at {spawn_us / 1e3:.1f} ms",
                   lambda s: S.restore_auto_blob(s, target, direction=direction, spawn_us=spawn_us))

    def undo(self) -> str:
        with self.lock:
            what, before, _ = self.log.undo()
            self.spec = before
            self._after_change()
            return what

    def redo(self) -> str:
        with self.lock:
            what, _, after = self.log.redo()
            self.spec = after
            self._after_change()
            return what

    def _push_seeds(self) -> None:
        # the seeds `esuav label` replays (tracker.replay.run_seed: forward over [t_us, end_us), backward over
        # [start_us, t_us))
        kind = bool(self.spec.trackers) and any(o.enabled for o in self.uav_options().values())
        if self._tracker_kind is not None and kind != self._tracker_kind:
            # the replay switches between plain blob trackers and the UAV layer: no checkpoint carries over
            for engine in (self.forward, self.backward):
                engine.invalidate_from(engine.tau0)
                engine.checkpoints.clear()
        self._tracker_kind = kind
        edits = {(t, e.direction, e.spawn_us): e.end_us for t, e in self.spec.auto_edits}
        old = getattr(self, "_pushed_edits", {})
        for engine in (self.forward, self.backward):
            seeds = (run_seed(t, engine.direction) for t in self.spec.trackers)
            engine.set_seeds([s for s in seeds if s is not None])
            # an edit of an automatic blob changes the run from that blob's spawn on
            moved = [k[2] for k in set(edits) | set(old) if k[1] == engine.direction and edits.get(k) != old.get(k)]
            if moved:
                engine.invalidate_from(min(engine.tau_of(t) for t in moved))
        self._pushed_edits = edits

    # -- propagation -----------------------------------------------------------------------------
    def propagate(self, *, until_us: int | None = None, back_to_us: int | None = None) -> Job:
        """Propagates forward up to ``until_us`` (None: the end) and, with ``back_to_us``, the trackers seeded
        after it backward down to it. Runs in the background; returns the job (progress, cancel, wait)."""
        with self.lock:
            end = self.source.t_end_us
            if until_us is None:
                until_us = end
            msg = None
            if until_us > end:
                msg = f"the recording ends at {(end - self.source.t_start_us) / 1e3:.1f} ms; propagation stops there"
                until_us = end
            self.forward_until_us = max(self.forward_until_us, int(until_us))
            if back_to_us is not None:
                back_to_us = max(int(back_to_us), self.source.t_start_us)
                lo = back_to_us
                from dataclasses import replace

                trackers = tuple(
                    t if t.t_us <= lo or (t.start_us is not None and t.start_us <= lo) else replace(t, start_us=lo)
                    for t in self.spec.trackers)
                if trackers != self.spec.trackers:
                    before = self.spec
                    self.spec = replace(before, trackers=trackers)
                    self.log.record(f"propagate backward to {lo / 1e3:.1f} ms", before, self.spec)
                    self._push_seeds()
                    self._notify("edit")
            self.save()
            job = self._repropagate()
            if msg:
                job.message = msg
            return job

    def _repropagate(self) -> Job:
        fwd_stop = self.forward_until_us
        backs = [t.start_us for t in self.spec.trackers if t.start_us is not None]
        bwd_stop = min(backs) if backs else None
        last = [0.0]

        def work(job: Job) -> bool:
            parts = [(self.forward, self.forward.tau_of(fwd_stop))]
            if bwd_stop is not None:
                parts.append((self.backward, self.backward.tau_of(bwd_stop)))
            for i, (eng, tau) in enumerate(parts):
                def prog(f, i=i):
                    job.progress = (i + f) / len(parts)
                    now = time.monotonic()
                    if now - last[0] > 0.1:
                        last[0] = now
                        self._notify("progress")

                for _ in range(3):  # seeds may change under a run; it then stops and starts again
                    if eng.run(tau, progress=prog, cancel=job.cancel_event):
                        break
                    if job.cancel_event.is_set():
                        return False
                else:
                    return False
            return True

        return self.jobs.submit("propagate", work)

    def cancel(self) -> bool:
        """Cancels the running propagation (results up to the last finished block are kept)."""
        return self.jobs.cancel()

    def wait(self, timeout: float | None = None) -> bool:
        job = self.jobs.current
        return True if job is None else job.wait(timeout)

    def _job_update(self, job: Job) -> None:
        if job.state == "failed":
            self.last_error = job.message
        self._notify("job")

    # -- queries ---------------------------------------------------------------------------------
    def labels(self, i0: int, i1: int) -> np.ndarray:
        """UAV id (0 = background) of events ``[i0, i1)`` from the propagation so far (forward wins)."""
        out = np.zeros(max(0, i1 - i0), np.int32)
        for eng in (self.backward, self.forward):
            idx, tgt = eng.labels(i0, i1)
            out[idx - i0] = tgt
        return out

    def window(self, t_us: int, window_us: int):
        """Events of ``[t_us, t_us + window_us)`` and their UAV ids."""
        i0, i1 = self.source.index_range(t_us, t_us + window_us)
        ev = self.source.read(i0, i1)
        return ev, self.labels(i0, i1), (i0, i1)

    def marks(self, t_us: int, window_us: int) -> list[TrackerMark]:
        """Tracker states at the end of the window and their trails of the last 300 ms."""
        t_show = t_us + window_us
        lo = t_show - TRAIL_US
        rows: dict[int, list] = {}
        for eng in (self.forward, self.backward):
            for b in eng.blocks_overlapping(lo, t_show):
                s = b.samples
                if not s:
                    continue
                t = s["t_us"]
                keep = np.nonzero((t >= lo) & (t <= t_show))[0]
                if keep.size == 0:
                    continue
                rows.setdefault(id(eng), []).append({k: np.asarray(v)[keep] for k, v in s.items()})
        out = []
        targets = {t.id: t.target for t in self.spec.trackers}
        for parts in rows.values():
            cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            for bid in np.unique(cat["blob_id"]):
                sel = np.nonzero(cat["blob_id"] == bid)[0]
                sel = sel[np.argsort(cat["t_us"][sel], kind="stable")]
                j = sel[-1]
                auto = is_auto_id(int(bid))
                if int(bid) not in targets and not auto:
                    continue
                last_t = int(cat["t_us"][j])
                lost = int(cat["status"][j]) == STATUS_LOST or last_t < t_show - 20_000
                out.append(TrackerMark(int(bid), auto_target(int(bid)) if auto else targets[int(bid)],
                                       float(cat["x"][j]), float(cat["y"][j]),
                                       float(cat["l1"][j]), float(cat["l2"][j]), float(cat["theta"][j]), lost,
                                       cat["x"][sel].astype(np.float64), cat["y"][sel].astype(np.float64), auto))
        # dedupe (a blob may show in both directions): keep the forward one
        seen, uniq = set(), []
        for m in out:
            if m.id not in seen:
                seen.add(m.id)
                uniq.append(m)
        return uniq

    def render(self, t_us: int | None = None, window_us: int | None = None, *, viewport: Viewport = Viewport(),
               overlay: bool = True, selected: int | None = None) -> np.ndarray:
        """The view image (sensor resolution, RGB uint8) of ``[t_us, t_us + window_us)``."""
        t_us = self.view_t_us if t_us is None else int(t_us)
        window_us = self.window_us if window_us is None else int(window_us)
        ev, tgt, _ = self.window(t_us, window_us)
        img = render_events(ev.x, ev.y, ev.p, tgt, width=self.source.width, height=self.source.height,
                            viewport=viewport)
        if overlay:
            draw_trackers(img, self.marks(t_us, window_us), viewport=viewport, gate=self._gate, selected=selected)
        return img

    def render_indexed(self, t_us: int | None = None, window_us: int | None = None, *,
                       viewport: Viewport = Viewport(), overlay: bool = True, selected: int | None = None,
                       out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`render` as palette indices (``annotator.indexed``: one byte per pixel, same picture)."""
        from annotator.indexed import draw_trackers_indexed, render_indexed

        t_us = self.view_t_us if t_us is None else int(t_us)
        window_us = self.window_us if window_us is None else int(window_us)
        ev, tgt, _ = self.window(t_us, window_us)
        img = render_indexed(ev.x, ev.y, ev.p, tgt, width=self.source.width, height=self.source.height,
                             viewport=viewport, out=out)
        if overlay:
            draw_trackers_indexed(img, self.marks(t_us, window_us), viewport=viewport, gate=self._gate,
                                  selected=selected)
        return img

    def set_view(self, t_us: int, window_us: int | None = None) -> None:
        with self.lock:
            self.view_t_us = int(min(max(t_us, self.source.t_start_us), self.source.t_end_us))
            if window_us is not None:
                self.window_us = int(min(max(WINDOW_MIN_US, window_us), WINDOW_MAX_US))

    def tracker_rows(self, t_us: int | None = None) -> list[TrackerRow]:
        """The trackers list: time span, status at ``t_us`` (default: the view time) and events taken."""
        t_us = self.view_t_us if t_us is None else int(t_us)
        spans: dict[int, list] = {}
        counts: dict[int, int] = {}
        last_status: dict[int, int] = {}
        for eng in (self.forward, self.backward):
            for b in eng.all_blocks():
                for bid, n in b.blob_events.items():
                    counts[bid] = counts.get(bid, 0) + n
                s = b.samples
                if not s or s["t_us"].size == 0:
                    continue
                for bid in np.unique(s["blob_id"]).tolist():
                    sel = s["blob_id"] == bid
                    ts = s["t_us"][sel]
                    sp = spans.setdefault(bid, [int(ts.min()), int(ts.max())])
                    sp[0], sp[1] = min(sp[0], int(ts.min())), max(sp[1], int(ts.max()))
                    if eng.direction == 1:
                        last_status[bid] = int(s["status"][sel][-1])
        fr = self.forward.valid_t_range
        rows = []
        for t in self.spec.trackers:
            sp = spans.get(t.id)
            if t.end_us is not None and t_us >= t.end_us:
                status = "ended"
            elif t_us < t.t_us and (t.start_us is None or t_us < t.start_us):
                status = "not started"
            elif fr is None or t_us >= fr[1]:
                status = "not propagated"
            elif sp is not None and sp[0] <= t_us <= sp[1] and not (last_status.get(t.id) == STATUS_LOST and t_us >= sp[1]):
                status = "alive"
            else:
                status = "lost"
            rows.append(TrackerRow(t.id, t.target, t.t_us, sp[0] if sp else None, sp[1] if sp else None,
                                   t.end_us, status, counts.get(t.id, 0)))
        return rows

    def auto_rows(self) -> list[TrackerRow]:
        """The blobs the UAV layer spawned (not in the project: a replay of the seeds makes them), one row each,
        sorted by UAV then first sample; ``seed_us`` is the tick it was spawned at (its name with the UAV and the
        direction, :mod:`tracker.uav.edits`), ``end_us`` the end the project sets for it, ``status`` "auto"."""
        spans: dict[int, list] = {}
        counts: dict[int, int] = {}
        for eng in (self.forward, self.backward):
            for b in eng.all_blocks():
                for bid, n in b.blob_events.items():
                    if is_auto_id(int(bid)):
                        counts[bid] = counts.get(bid, 0) + n
                s = b.samples
                if not s or s["t_us"].size == 0:
                    continue
                auto = is_auto_id(s["blob_id"])
                for bid in np.unique(s["blob_id"][auto]).tolist():
                    ts = s["t_us"][s["blob_id"] == bid]
                    sp = spans.setdefault(bid, [int(ts.min()), int(ts.max())])
                    sp[0], sp[1] = min(sp[0], int(ts.min())), max(sp[1], int(ts.max()))
        from tracker.uav.edits import auto_direction, spawn_us_of

        rows = []
        for bid, sp in spans.items():
            d = auto_direction(bid)
            spawn = spawn_us_of(sp[0] if d == 1 else sp[1], d)
            ed = {(e.direction, e.spawn_us): e.end_us for e in self.spec.auto_edits_of(auto_target(int(bid)))}
            rows.append(TrackerRow(int(bid), auto_target(int(bid)), spawn, sp[0], sp[1], ed.get((d, spawn)), "auto",
                                   counts.get(bid, 0)))
        return sorted(rows, key=lambda r: (r.target, r.first_us, r.id))

    def uav_rows(self) -> list[UavRow]:
        """Per-UAV statistics: trackers, labelled events and their time span."""
        n_lab: dict[int, int] = {}
        first: dict[int, int] = {}
        last: dict[int, int] = {}
        for eng in (self.forward, self.backward):
            for b in eng.all_blocks():
                if b.lab_tgt.size == 0:
                    continue
                ids, n = np.unique(b.lab_tgt, return_counts=True)
                for k, c in zip(ids.tolist(), n.tolist()):
                    n_lab[k] = n_lab.get(k, 0) + c
        for r in self.tracker_rows():
            if r.first_us is not None:
                first[r.target] = min(first.get(r.target, r.first_us), r.first_us)
                last[r.target] = max(last.get(r.target, r.last_us), r.last_us)
        return [UavRow(k, name, len(self.spec.trackers_of(k)), n_lab.get(k, 0), first.get(k), last.get(k))
                for k, name in self.spec.targets]

    def total_labelled(self) -> int:
        return sum(int(b.lab_idx.size) for eng in (self.forward, self.backward) for b in eng.all_blocks())

    def close(self) -> None:
        self.jobs.cancel()
        self.wait(5.0)
        self.source.close()
