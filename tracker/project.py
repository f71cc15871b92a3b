"""The annotation project file: tracker seeds and edits; labels are its deterministic replay.

Schema (JSON object; only ``recording`` and ``trackers`` are required, every other field is optional)::

    version                int, 1
    recording              str, path of the recording, relative to the project file's folder or absolute
    recording_fingerprint  {"size": bytes, "sha256_head": hex, "sha256_tail": hex, "n_events": int | null}
                           (sha256 of the first and of the last MiB of the file)
    params                 {BlobParams field: value}: tracker settings the replay must use
    trackers               [{"id": int >= 0, "target": int >= 1,
                             "seed": {"t_us": int, "x": px, "y": px,
                                      "vx": px/s, "vy": px/s   (optional: initial velocity, e.g. from two clicks)},
                             "end_us": int | null      (tracker deleted there: handles t < end_us)
                             "start_us": int | null    (also propagate backwards from the seed to start_us)
                             "l1", "l2": px | null     (initial blob scales)
                             "extra": {}}]
    uavs                   [{"target": int (a target of some tracker), "class": "drone" | "bird" | "other",
                             "tags": [str], UavOptions field: value, ...,
                             "auto_edits": [{"spawn_us", "end_us", "direction"}]}]   per-UAV attributes, the options
                           of the UAV layer (tracker.uav.options; a UAV not listed gets the defaults, the layer on)
                           and the ends of its automatic blobs (tracker.uav.edits)
    extra                  free dict (annotator state: edits, history, review, ...), kept as is

Keys this toolkit does not know (at the top level, in a tracker, in its ``seed``) are kept in ``other``, and
``uavs`` entries are kept whole, so that reading and writing a project never drops a field.

:class:`TrackerSeed` is the one tracker type of every layer: the project file, the annotator's edits
(``annotator.spec``) and the replay (``tracker.replay.run_seed`` derives its processing-time view). The rules
every field must follow are in :mod:`tracker.schema` (:func:`load_project` applies those that need no
recording).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field

from dataset.atomic import write_text
from dataset.errors import EsuavError
from tracker.params import BlobParams

PROJECT_VERSION = 1
FINGERPRINT_BYTES = 1 << 20


@dataclass(frozen=True)
class TrackerSeed:
    """One seeded blob tracker, with the project file's field names.

    Attributes:
        id: tracker id (unique in a project, >= 0). target: UAV id (>= 1).
        t_us, x, y: the seed (``seed`` object of the file): time us, position px.
        end_us: end, exclusive (us; None: runs to the end or until lost).
        start_us: backward limit, inclusive (us; None: no backward part).
        l1, l2: initial blob scales, px (None: the tracker's defaults).
        extra: the tracker's free ``extra`` object. other: keys of the tracker object this toolkit does not
            know (``other["seed"]``: unknown keys of its ``seed`` object), written back as they are.

    ``extra`` and ``other`` are never modified in place (the annotator keeps snapshots of seeds for undo).
    """

    id: int
    target: int
    t_us: int
    x: float
    y: float
    end_us: int | None = None
    start_us: int | None = None
    l1: float | None = None
    l2: float | None = None
    extra: dict = field(default_factory=dict, hash=False)
    other: dict = field(default_factory=dict, hash=False)
    vx: float | None = None  # seed velocity, px/s (a seed given twice); None: at rest / the UAV's velocity
    vy: float | None = None

    def to_json(self) -> dict:
        seed = {"t_us": self.t_us, "x": self.x, "y": self.y, **self.other.get("seed", {})}
        if self.vx is not None or self.vy is not None:
            seed["vx"] = float(self.vx or 0.0)
            seed["vy"] = float(self.vy or 0.0)
        d = {"id": self.id, "target": self.target, "seed": seed, "end_us": self.end_us}
        for k in ("start_us", "l1", "l2"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.extra:
            d["extra"] = self.extra
        d.update({k: v for k, v in self.other.items() if k != "seed"})
        return d


@dataclass
class Project:
    """An annotation project. ``path`` is where it was loaded from (resolves a relative ``recording``);
    ``uavs`` is the optional per-UAV list (None: the file has none); ``other`` holds unknown top-level keys."""

    recording: str
    trackers: list[TrackerSeed] = field(default_factory=list)
    recording_fingerprint: dict | None = None
    params: dict | None = None
    extra: dict = field(default_factory=dict)
    path: str | None = None
    uavs: list[dict] | None = None
    other: dict = field(default_factory=dict)

    def recording_path(self) -> str:
        if os.path.isabs(self.recording) or self.path is None:
            return self.recording
        return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(self.path)), self.recording))

    def blob_params(self) -> BlobParams:
        try:
            return BlobParams.from_dict(self.params or {})
        except (TypeError, EsuavError) as e:
            raise EsuavError(f"params: {e}", path=self.path) from None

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
        d.update(self.other)
        return d


def project_from_json(d, *, path: str | None = None) -> Project:
    """Validates a parsed project object (no recording access; :func:`tracker.schema.parse_project`)."""
    from tracker.schema import parse_project  # the schema builds the types defined here

    return parse_project(d, path=path)


def load_project(path: str | os.PathLike) -> Project:
    """Reads and validates a project file (the checks that need no recording)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise EsuavError("no such project file", path=path)
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise EsuavError(f"not valid JSON ({e})", path=path) from None
    except RecursionError:
        raise EsuavError("not valid JSON (nested too deeply)", path=path) from None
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
