"""The annotation project file (design §2.3): tracker seeds and edits; labels are its deterministic replay.

Schema (JSON object; only ``recording`` and ``trackers`` are required, every other field is optional)::

    version                int, 1
    recording              str, path of the recording, relative to the project file's folder or absolute
    recording_fingerprint  {"size": bytes, "sha256_head": hex, "sha256_tail": hex, "n_events": int | null}
                           (sha256 of the first and of the last MiB of the file)
    params                 {BlobParams field: value}: tracker settings the replay must use
    trackers               [{"id": int, "target": int >= 1,
                             "seed": {"t_us": int, "x": px, "y": px,
                                      "vx": px/s, "vy": px/s   (optional: initial velocity, e.g. from two clicks)},
                             "end_us": int | null      (tracker deleted there: handles t < end_us)
                             "start_us": int | null    (also propagate backwards from the seed to start_us)
                             "l1", "l2": px | null     (initial blob scales)
                             "extra": {}}]
    uavs                   [{"target": int, UavOptions field: value}]: per-UAV options of the UAV layer
                           (tracker.uav.options; a UAV not listed gets the defaults, the layer on)
    extra                  free dict (annotator state: edits, history, review, ...), kept as is

:func:`load_project` validates everything that needs no recording; :func:`tracker.label.validate_project` adds
the checks against the recording itself.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field

from dataset.atomic import write_text
from dataset.errors import EsuavError
from tracker.params import BlobParams

PROJECT_VERSION = 1
FINGERPRINT_BYTES = 1 << 20


@dataclass
class TrackerSpec:
    """One seeded blob tracker: id (unique), target (UAV id >= 1), seed time us and position px, optional end
    (exclusive, us), backward limit ``start_us`` (inclusive, us), initial scales px and a free ``extra`` dict."""

    id: int
    target: int
    seed_t_us: int
    seed_x: float
    seed_y: float
    end_us: int | None = None
    start_us: int | None = None
    l1: float | None = None
    l2: float | None = None
    extra: dict = field(default_factory=dict)
    seed_vx: float | None = None
    seed_vy: float | None = None

    def to_json(self) -> dict:
        d = {"id": self.id, "target": self.target,
             "seed": {"t_us": self.seed_t_us, "x": self.seed_x, "y": self.seed_y}, "end_us": self.end_us}
        if self.seed_vx is not None or self.seed_vy is not None:
            d["seed"]["vx"] = float(self.seed_vx or 0.0)
            d["seed"]["vy"] = float(self.seed_vy or 0.0)
        for k in ("start_us", "l1", "l2"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.extra:
            d["extra"] = self.extra
        return d


@dataclass
class Project:
    """An annotation project. ``path`` is where it was loaded from (resolves a relative ``recording``)."""

    recording: str
    trackers: list[TrackerSpec] = field(default_factory=list)
    recording_fingerprint: dict | None = None
    params: dict | None = None
    extra: dict = field(default_factory=dict)
    path: str | None = None
    uavs: list | None = None

    def recording_path(self) -> str:
        if os.path.isabs(self.recording) or self.path is None:
            return self.recording
        return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(self.path)), self.recording))

    def blob_params(self) -> BlobParams:
        try:
            return BlobParams.from_dict(self.params or {})
        except (TypeError, EsuavError) as e:
            raise EsuavError(f"bad 'params': {e}", path=self.path) from None

    def uav_options(self) -> dict:
        """``{target: tracker.uav.options.UavOptions}`` for every target with a seed (validated)."""
        from tracker.uav.options import uav_options_from_project

        try:
            return uav_options_from_project(self.uavs, {t.target for t in self.trackers})
        except EsuavError as e:
            raise EsuavError(str(e), path=self.path) from None

    def to_json(self) -> dict:
        d = {"version": PROJECT_VERSION, "recording": self.recording}
        if self.recording_fingerprint is not None:
            d["recording_fingerprint"] = self.recording_fingerprint
        if self.params:
            d["params"] = self.params
        d["trackers"] = [t.to_json() for t in self.trackers]
        if self.uavs is not None:
            d["uavs"] = self.uavs
        d["extra"] = self.extra
        return d


def _int(v, what: str, path) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            return int(v)
        raise EsuavError(f"{what} must be an integer, got {v!r}", path=path)
    return int(v)


def _num(v, what: str, path) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise EsuavError(f"{what} must be a finite number, got {v!r}", path=path)
    return float(v)


def project_from_json(d, *, path: str | None = None) -> Project:
    """Validates a parsed project object (no recording access)."""
    if not isinstance(d, dict):
        raise EsuavError("project must be a JSON object", path=path)
    if not isinstance(d.get("recording"), str) or not d["recording"]:
        raise EsuavError("project has no 'recording' path", path=path)
    ver = d.get("version", PROJECT_VERSION)
    if ver != PROJECT_VERSION:
        raise EsuavError(f"unsupported project version {ver!r} (this toolkit reads {PROJECT_VERSION})", path=path)
    trs = d.get("trackers")
    if not isinstance(trs, list):
        raise EsuavError("project has no 'trackers' list", path=path)
    out: list[TrackerSpec] = []
    seen: set[int] = set()
    for k, t in enumerate(trs):
        where = f"trackers[{k}]"
        if not isinstance(t, dict):
            raise EsuavError(f"{where} is not an object", path=path)
        if "id" not in t or "target" not in t or "seed" not in t:
            raise EsuavError(f"{where} needs 'id', 'target' and 'seed'", path=path)
        tid = _int(t["id"], f"{where}.id", path)
        if tid in seen:
            raise EsuavError(f"duplicate tracker id {tid}", path=path)
        seen.add(tid)
        tgt = _int(t["target"], f"{where}.target", path)
        if tgt < 1:
            raise EsuavError(f"tracker {tid}: target must be >= 1, got {tgt}", path=path)
        seed = t["seed"]
        if not isinstance(seed, dict) or not all(key in seed for key in ("t_us", "x", "y")):
            raise EsuavError(f"tracker {tid}: seed needs t_us, x, y", path=path)
        st = _int(seed["t_us"], f"tracker {tid} seed.t_us", path)
        sx = _num(seed["x"], f"tracker {tid} seed.x", path)
        sy = _num(seed["y"], f"tracker {tid} seed.y", path)
        svx = None if seed.get("vx") is None else _num(seed["vx"], f"tracker {tid} seed.vx", path)
        svy = None if seed.get("vy") is None else _num(seed["vy"], f"tracker {tid} seed.vy", path)
        end = t.get("end_us")
        end = None if end is None else _int(end, f"tracker {tid} end_us", path)
        if end is not None and end <= st:
            raise EsuavError(f"tracker {tid}: end_us {end} is not after its seed time {st}", path=path)
        start = t.get("start_us")
        start = None if start is None else _int(start, f"tracker {tid} start_us", path)
        if start is not None and start > st:
            raise EsuavError(f"tracker {tid}: start_us {start} is after its seed time {st}", path=path)
        ls = []
        for key in ("l1", "l2"):
            v = t.get(key)
            if v is not None:
                v = _num(v, f"tracker {tid} {key}", path)
                if v <= 0:
                    raise EsuavError(f"tracker {tid}: {key} must be > 0", path=path)
            ls.append(v)
        extra = t.get("extra") or {}
        if not isinstance(extra, dict):
            raise EsuavError(f"tracker {tid}: extra must be an object", path=path)
        out.append(TrackerSpec(tid, tgt, st, sx, sy, end, start, ls[0], ls[1], extra, svx, svy))
    fp = d.get("recording_fingerprint")
    if fp is not None and not isinstance(fp, dict):
        raise EsuavError("recording_fingerprint must be an object", path=path)
    params = d.get("params")
    if params is not None and not isinstance(params, dict):
        raise EsuavError("params must be an object", path=path)
    extra = d.get("extra") or {}
    if not isinstance(extra, dict):
        raise EsuavError("extra must be an object", path=path)
    proj = Project(d["recording"], out, fp, params, extra, path, d.get("uavs"))
    proj.blob_params()  # validates params
    proj.uav_options()  # validates the per-UAV options
    return proj


def load_project(path: str | os.PathLike) -> Project:
    """Reads and validates a project file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise EsuavError("no such project file", path=path)
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise EsuavError(f"not valid JSON ({e})", path=path) from None
    return project_from_json(d, path=path)


def save_project(path: str | os.PathLike, proj: Project) -> None:
    """Writes the project atomically (temporary file beside it, then rename)."""
    path = os.fspath(path)
    write_text(path, json.dumps(proj.to_json(), indent=2) + "\n")
    proj.path = path


def recording_fingerprint(path: str | os.PathLike, n_events: int | None = None) -> dict:
    """Size and sha256 of the first and last MiB of a file (cheap, whatever its size)."""
    path = os.fspath(path)
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = hashlib.sha256(f.read(FINGERPRINT_BYTES)).hexdigest()
        f.seek(max(0, size - FINGERPRINT_BYTES))
        tail = hashlib.sha256(f.read(FINGERPRINT_BYTES)).hexdigest()
    return {"size": int(size), "sha256_head": head, "sha256_tail": tail,
            "n_events": None if n_events is None else int(n_events)}
