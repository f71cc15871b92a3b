"""The rules of an annotation project (:mod:`tracker.project`): the one validation of ``esuav label``, the annotator
and ``esuav dataset``.

Two stages, both raising :class:`dataset.errors.EsuavError` with one line that names the field
(``trackers[2].seed.x: ...``):

1. :func:`parse_project` (no recording needed): JSON types, integers where the replay needs int64 / int32
   values, finite numbers, unique tracker ids, ``end_us > seed.t_us >= start_us``, the ``params`` a
   :class:`tracker.params.BlobParams` accepts, the optional ``uavs`` list.
2. :func:`check_recording` (against the recording, :class:`RecordingBounds`): every seed on the sensor
   (``0 <= x <= width - 1``, ``0 <= y <= height - 1``) and inside the recording's time span
   ``[t_start_us, t_end_us]``, scales no larger than the sensor, the fingerprint (file size, head and tail
   hashes, event count) equal to the recording's.

``start_us`` and ``end_us`` are limits: beyond the recording they act like its edge, so they are only bounded by
:data:`TIME_LIMIT_US`. Neither stage changes the file: a caller that refuses a project leaves it untouched.

Per-UAV entries (``uavs``): ``target`` must be the target of at least one tracker and appear once; ``class``
and ``tags`` are checked by :data:`UAV_FIELDS`, the options of the UAV layer by
:class:`tracker.uav.options.UavOptions` (range-checked there), ``auto_edits`` (ends of automatic blobs) by
:func:`tracker.uav.edits.parse_auto_edits` (and each ``spawn_us`` inside the recording in stage 2); every other
key is kept as it is.
A module that defines per-UAV options adds its rule to :data:`UAV_FIELDS`: ``name -> check(value)``, where
``check`` raises ``EsuavError``, ``TypeError`` or ``ValueError`` on a bad value (a validating ``from_dict``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from dataset.errors import EsuavError
from tracker.project import PROJECT_VERSION, Project, TrackerSeed
from tracker.uav.edits import parse_auto_edits

TIME_LIMIT_US = 1 << 53  # |time| bound of every time field, us (285 years; exact in a float64 too)
ID_MAX = (1 << 31) - 1  # tracker ids and targets are stored as int32 in label files
UAV_CLASSES = ("drone", "bird", "other")
TRACKER_KEYS = ("id", "target", "seed", "end_us", "start_us", "l1", "l2", "extra")
SEED_KEYS = ("t_us", "x", "y", "vx", "vy")  # the first three required
TOP_KEYS = ("version", "recording", "recording_fingerprint", "params", "trackers", "uavs", "extra")
_HEX64 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class RecordingBounds:
    """What a project is checked against: sensor size (px), recording time span (us), event count (None:
    unknown). The annotator checks its clicks with the same rules (``annotator.spec.Sensor``)."""

    width: int
    height: int
    t_start_us: int
    t_end_us: int
    n_events: int | None = None

    def point_problem(self, x: float, y: float) -> str | None:
        """Why ``(x, y)`` px cannot be a seed (None: it can)."""
        if 0.0 <= x <= self.width - 1 and 0.0 <= y <= self.height - 1:
            return None
        return f"({x:.1f}, {y:.1f}) px lies outside the {self.width}x{self.height} sensor"

    def time_problem(self, t_us: int) -> str | None:
        """Why ``t_us`` cannot be a seed time (None: it can)."""
        if self.t_start_us <= t_us <= self.t_end_us:
            return None
        return (f"time {t_us} us ({t_us / 1e3:.3f} ms) is outside the recording [{self.t_start_us}, "
                f"{self.t_end_us}] us")

    def check_point(self, t_us: int, x: float, y: float) -> None:
        """Raises for a seed ``(t_us, x, y)`` off the sensor or outside the recording."""
        p = self.point_problem(x, y)
        if p is not None:
            raise EsuavError(f"the point {p}")
        self.check_time(t_us)

    def check_time(self, t_us: int) -> None:
        p = self.time_problem(t_us)
        if p is not None:
            raise EsuavError(p)


# -- field rules -------------------------------------------------------------------------------------------
def _int(v, what: str, path, *, lo: int = -TIME_LIMIT_US, hi: int = TIME_LIMIT_US) -> int:
    if isinstance(v, float) and math.isfinite(v) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int):
        raise EsuavError(f"{what} must be an integer, got {_show(v)}", path=path)
    if not lo <= v <= hi:
        raise EsuavError(f"{what} must lie in [{lo}, {hi}], got {_show(v)}", path=path)
    return int(v)


def _num(v, what: str, path) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise EsuavError(f"{what} must be a finite number, got {_show(v)}", path=path)
    return float(v)


def _obj(v, what: str, path, *, optional: bool = True) -> dict:
    if v is None and optional:
        return {}
    if not isinstance(v, dict):
        raise EsuavError(f"{what} must be an object, got {_show(v)}", path=path)
    return v


def _show(v) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def _uav_class(v) -> None:
    if v not in UAV_CLASSES:
        raise ValueError(f"must be one of {', '.join(UAV_CLASSES)}, got {_show(v)}")


def _uav_tags(v) -> None:
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise ValueError(f"must be a list of strings, got {_show(v)}")


#: Rules of the keys of a ``uavs`` entry (besides ``target``): ``name -> check(value)``.
UAV_FIELDS: dict[str, Callable[[object], object]] = {"class": _uav_class, "tags": _uav_tags}


# -- stage 1: structure ------------------------------------------------------------------------------------
def parse_tracker(t, k: int, path=None) -> TrackerSeed:
    """The tracker ``trackers[k]`` of a parsed project object."""
    where = f"trackers[{k}]"
    if not isinstance(t, dict):
        raise EsuavError(f"{where} must be an object, got {_show(t)}", path=path)
    for key in ("id", "target", "seed"):
        if key not in t:
            raise EsuavError(f"{where}.{key} is missing (a tracker needs 'id', 'target' and 'seed')", path=path)
    tid = _int(t["id"], f"{where}.id", path, lo=0, hi=ID_MAX)
    tgt = t["target"]
    if isinstance(tgt, (int, float)) and not isinstance(tgt, bool) and tgt < 1:
        raise EsuavError(f"{where}.target must be >= 1, got {_show(tgt)}", path=path)
    tgt = _int(tgt, f"{where}.target", path, lo=1, hi=ID_MAX)
    seed = _obj(t["seed"], f"{where}.seed", path, optional=False)
    for key in SEED_KEYS[:3]:  # t_us, x, y (vx, vy are optional)
        if key not in seed:
            raise EsuavError(f"{where}.seed.{key} is missing (a seed needs t_us, x, y)", path=path)
    st = _int(seed["t_us"], f"{where}.seed.t_us", path)
    sx = _num(seed["x"], f"{where}.seed.x", path)
    sy = _num(seed["y"], f"{where}.seed.y", path)
    end = t.get("end_us")
    end = None if end is None else _int(end, f"{where}.end_us", path)
    if end is not None and end <= st:
        raise EsuavError(f"{where}.end_us {end} is not after its seed time {st}", path=path)
    start = t.get("start_us")
    start = None if start is None else _int(start, f"{where}.start_us", path)
    if start is not None and start > st:
        raise EsuavError(f"{where}.start_us {start} is after its seed time {st}", path=path)
    scales = []
    for key in ("l1", "l2"):
        v = t.get(key)
        if v is not None:
            v = _num(v, f"{where}.{key}", path)
            if v <= 0:
                raise EsuavError(f"{where}.{key} must be > 0, got {v}", path=path)
        scales.append(v)
    vel = [None if seed.get(key) is None else _num(seed[key], f"{where}.seed.{key}", path) for key in ("vx", "vy")]
    extra = _obj(t.get("extra"), f"{where}.extra", path)
    other = {key: v for key, v in t.items() if key not in TRACKER_KEYS}
    seed_other = {key: v for key, v in seed.items() if key not in SEED_KEYS}
    if seed_other:
        other["seed"] = seed_other
    return TrackerSeed(tid, tgt, st, sx, sy, end, start, scales[0], scales[1], extra, other, vel[0], vel[1])


def _fingerprint(fp, path) -> dict | None:
    if fp is None:
        return None
    fp = _obj(fp, "recording_fingerprint", path, optional=False)
    for key in ("size", "n_events"):
        if fp.get(key) is not None:
            _int(fp[key], f"recording_fingerprint.{key}", path, lo=0, hi=(1 << 63) - 1)
    for key in ("sha256_head", "sha256_tail"):
        if fp.get(key) is not None and not (isinstance(fp[key], str) and _HEX64.fullmatch(fp[key])):
            raise EsuavError(f"recording_fingerprint.{key} must be 64 lower-case hex digits, got {_show(fp[key])}",
                             path=path)
    return fp


def parse_uavs(uavs, targets: set[int], path=None) -> list[dict] | None:
    """Checks the optional ``uavs`` list against the trackers' targets; returns it unchanged."""
    if uavs is None:
        return None
    if not isinstance(uavs, list):
        raise EsuavError(f"uavs must be a list, got {_show(uavs)}", path=path)
    seen: set[int] = set()
    for k, u in enumerate(uavs):
        where = f"uavs[{k}]"
        u = _obj(u, where, path, optional=False)
        if "target" not in u:
            raise EsuavError(f"{where}.target is missing", path=path)
        tgt = _int(u["target"], f"{where}.target", path, lo=1, hi=ID_MAX)
        if tgt not in targets:
            raise EsuavError(f"{where}.target {tgt} is not the target of any tracker", path=path)
        if tgt in seen:
            raise EsuavError(f"{where}.target {tgt} appears twice in uavs", path=path)
        seen.add(tgt)
        if "auto_edits" in u:  # ends of automatic blobs (tracker.uav.edits)
            try:
                parse_auto_edits(u["auto_edits"], where=f"{where}.auto_edits")
            except EsuavError as e:
                raise EsuavError(str(e), path=path) from None
        for key, v in u.items():
            check = UAV_FIELDS.get(key)
            if check is None:
                continue
            try:
                check(v)
            except (EsuavError, TypeError, ValueError) as e:
                raise EsuavError(f"{where}.{key}: {e}", path=path) from None
    return uavs


def parse_project(d, *, path=None) -> Project:
    """A :class:`Project` from a parsed JSON object, after every check that needs no recording."""
    if not isinstance(d, dict):
        raise EsuavError("project must be a JSON object", path=path)
    if not isinstance(d.get("recording"), str) or not d["recording"]:
        raise EsuavError("recording: the project has no recording path", path=path)
    ver = d.get("version", PROJECT_VERSION)
    if isinstance(ver, bool) or ver != PROJECT_VERSION:
        raise EsuavError(f"version: unsupported project version {_show(ver)} (this toolkit reads "
                         f"{PROJECT_VERSION})", path=path)
    trs = d.get("trackers")
    if not isinstance(trs, list):
        raise EsuavError("trackers: the project has no 'trackers' list", path=path)
    out: list[TrackerSeed] = []
    seen: set[int] = set()
    for k, t in enumerate(trs):
        seed = parse_tracker(t, k, path)
        if seed.id in seen:
            raise EsuavError(f"trackers[{k}].id: duplicate tracker id {seed.id}", path=path)
        seen.add(seed.id)
        out.append(seed)
    fp = _fingerprint(d.get("recording_fingerprint"), path)
    params = d.get("params")
    if params is not None and not isinstance(params, dict):
        raise EsuavError(f"params must be an object, got {_show(params)}", path=path)
    extra = _obj(d.get("extra"), "extra", path)
    uavs = parse_uavs(d.get("uavs"), {t.target for t in out}, path)
    other = {k: v for k, v in d.items() if k not in TOP_KEYS}
    proj = Project(d["recording"], out, fp, params, extra, path, uavs, other)
    proj.blob_params()  # validates params
    proj.uav_options()  # validates the per-UAV options of the UAV layer (tracker.uav.options)
    return proj


# -- stage 2: against the recording ------------------------------------------------------------------------
def check_recording(proj: Project, bounds: RecordingBounds, *, fingerprint: dict | None = None) -> None:
    """Checks ``proj`` against its recording: :func:`check_fingerprint` then :func:`check_bounds`."""
    check_fingerprint(proj, fingerprint=fingerprint, n_events=bounds.n_events)
    check_bounds(proj, bounds)


def check_fingerprint(proj: Project, *, fingerprint: dict | None = None, n_events: int | None = None) -> None:
    """Checks the project's ``recording_fingerprint`` against the recording file's ``fingerprint``
    (:func:`tracker.project.recording_fingerprint`) and its event count (None: not known)."""
    rpath = proj.recording_path()
    fp = proj.recording_fingerprint or {}
    if fp and fingerprint is not None:
        for key in ("size", "sha256_head", "sha256_tail"):
            if fp.get(key) is not None and fp[key] != fingerprint[key]:
                raise EsuavError(f"recording_fingerprint.{key}: recording {rpath} differs from the one annotated "
                                 f"({key} {fingerprint[key]} != {fp[key]})", path=proj.path)
    if fp.get("n_events") is not None and n_events is not None and int(fp["n_events"]) != n_events:
        raise EsuavError(f"recording_fingerprint.n_events: recording {rpath} has {n_events} events, the project "
                         f"was annotated on {fp['n_events']}", path=proj.path)


def check_bounds(proj: Project, bounds: RecordingBounds) -> None:
    """Checks every tracker against the sensor size and the recording's time span, and every automatic-blob
    edit's ``spawn_us`` against the time span."""
    size = max(bounds.width, bounds.height)
    for k, u in enumerate(proj.uavs or []):
        for m, e in enumerate(parse_auto_edits(u.get("auto_edits"), where=f"uavs[{k}].auto_edits")):
            p = bounds.time_problem(e.spawn_us)
            if p is not None:
                raise EsuavError(f"uavs[{k}].auto_edits (UAV {u.get('target')}): spawn_us: {p}", path=proj.path)
    for k, t in enumerate(proj.trackers):
        where = f"trackers[{k}] (tracker {t.id})"
        p = bounds.point_problem(t.x, t.y)
        if p is not None:
            raise EsuavError(f"{where}.seed: seed {p}", path=proj.path)
        p = bounds.time_problem(t.t_us)
        if p is not None:
            raise EsuavError(f"{where}.seed.t_us: seed {p}", path=proj.path)
        for key in ("l1", "l2"):
            v = getattr(t, key)
            if v is not None and v > size:
                raise EsuavError(f"{where}.{key}: scale {v} px is larger than the {bounds.width}x{bounds.height} "
                                 f"sensor", path=proj.path)
