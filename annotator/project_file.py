"""The project file: read and written through ``tracker.project``, so ``esuav label`` replays it.

The annotator's own state lives in the project's free ``extra`` object::

    extra.annotator = {"targets": [{"id": 1, "name": "UAV 1"}], "next_tracker": 2, "next_target": 2,
                       "recording_info": {"n_events", "width", "height", "t_start_us", "t_end_us"},
                       "session": {"t_us", "window_us", "forward_until_us"},
                       "history": {"done": [[what, spec, spec], ...], "undone": [...]}}   # the undo log

The annotator's trackers are the project's own :class:`tracker.project.TrackerSeed` values, so every field of a
tracker (scales, ``extra``, keys of other tools) survives an edit. :func:`dump` writes the project it loaded
with only the trackers and ``extra.annotator`` replaced: ``params``, the other keys of ``extra``, unknown
top-level keys and the ``uavs`` entries of the UAVs that still have a tracker are written back unchanged.
Saves are atomic (``tracker.project.save_project``) and only of projects that pass :mod:`tracker.schema`.
The review decisions live in ``extra.review`` (:mod:`annotator.review`), written back with the rest of ``extra``.
A file that cannot be read as a project is never overwritten: loading raises an :class:`EsuavError` that says
it was left untouched.
"""

from __future__ import annotations

import os
from pathlib import Path

from dataset.atomic import write_bytes
from dataset.errors import EsuavError
from tracker.project import Project, TrackerSeed, load_project, recording_fingerprint, save_project
from tracker.schema import RecordingBounds, check_bounds, parse_project, parse_tracker
from tracker.uav.edits import parse_auto_edits

from annotator.spec import Spec


def default_project_path(recording: str | os.PathLike) -> Path:
    """``<recording>.esuav.json`` beside the recording."""
    p = Path(recording)
    return p.with_name(p.name + ".esuav.json")


def _tracker_to_json(t: TrackerSeed) -> list | dict:
    # compact list for the common case; the project's tracker object when it carries more
    if t.l1 is None and t.l2 is None and t.vx is None and t.vy is None and not t.extra and not t.other:
        return [t.id, t.target, t.t_us, t.x, t.y, t.end_us, t.start_us]
    return t.to_json()


def _tracker_from_json(v, k: int) -> TrackerSeed:
    if isinstance(v, dict):
        return parse_tracker(v, k)
    a, b, c, x, y, e, s = v
    return TrackerSeed(int(a), int(b), int(c), float(x), float(y), None if e is None else int(e),
                       None if s is None else int(s))


def spec_to_json(spec: Spec) -> dict:
    """A compact JSON form of a spec (used for the undo log)."""
    out = {"trackers": [_tracker_to_json(t) for t in spec.trackers],
           "targets": [[k, n] for k, n in spec.targets], "next": [spec.next_tracker, spec.next_target]}
    if spec.auto_edits:
        out["auto_edits"] = [[k, e.direction, e.spawn_us, e.end_us] for k, e in spec.auto_edits]
    return out


def spec_from_json(d: dict) -> Spec:
    trackers = tuple(_tracker_from_json(v, k) for k, v in enumerate(d["trackers"]))
    edits = []
    for k, v in enumerate(d.get("auto_edits") or []):
        tgt, direction, spawn, end = v
        (e,) = parse_auto_edits([{"direction": direction, "spawn_us": spawn, "end_us": end}],
                                where=f"history auto_edits[{k}]")
        edits.append((int(tgt), e))
    return Spec(trackers, tuple((int(k), str(n)) for k, n in d["targets"]), int(d["next"][0]), int(d["next"][1]),
                tuple(sorted(edits)))


def auto_edits_from_uavs(uavs) -> tuple:
    """The ``auto_edits`` of a project's ``uavs`` entries as a spec's ``((target, AutoEdit), ...)``."""
    out = []
    for u in uavs or []:
        out += [(int(u["target"]), e) for e in parse_auto_edits(u.get("auto_edits"))]
    return tuple(sorted(out))


def spec_from_project(proj: Project) -> Spec:
    ann = (proj.extra or {}).get("annotator") or {}
    trackers = tuple(proj.trackers)
    names = {int(g["id"]): str(g.get("name", f"UAV {g['id']}")) for g in ann.get("targets", [])}
    for t in trackers:
        names.setdefault(t.target, f"UAV {t.target}")
    used = {t.target for t in trackers}
    next_tracker = max([int(ann.get("next_tracker", 1))] + [t.id + 1 for t in trackers])
    next_target = max([int(ann.get("next_target", 1))] + [k + 1 for k in names])
    return Spec(trackers, tuple(sorted((k, n) for k, n in names.items() if k in used)), next_tracker, next_target,
                auto_edits_from_uavs(proj.uavs))


def load(path: str | os.PathLike) -> dict:
    """Reads a project file. Returns ``{"project", "spec", "history", "session", "recording_info"}``."""
    path = Path(path)
    try:
        proj = load_project(path)
        spec = spec_from_project(proj)
        ann = (proj.extra or {}).get("annotator") or {}
        hist = ann.get("history") or {}
        history = {k: [(str(w), spec_from_json(a), spec_from_json(b)) for w, a, b in hist.get(k, [])]
                   for k in ("done", "undone")}
    except EsuavError as e:
        raise EsuavError(f"cannot use this project file: {_strip(e, path)}; it was left untouched, nothing was "
                         f"overwritten (fix it, or choose another project with --project)", path=path) from None
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
        raise EsuavError(f"corrupt annotator state in the project file ({e.__class__.__name__}: {e}); it was left "
                         f"untouched (fix it, or choose another project with --project)", path=path) from None
    return {"project": proj, "spec": spec, "history": history, "session": ann.get("session") or {},
            "recording_info": ann.get("recording_info") or {},
            "extra_other": {k: v for k, v in (proj.extra or {}).items() if k != "annotator"}}


def _strip(e: EsuavError, path: Path) -> str:
    s = str(e)
    for p in (str(path), os.fspath(path)):
        if s.startswith(p + ": "):
            return s[len(p) + 2:]
    return s


def dump(path: str | os.PathLike, *, recording: str | os.PathLike, recording_info: dict, spec: Spec,
         params: dict | None = None, session: dict | None = None, history: dict | None = None,
         fingerprint: dict | None = None, base: Project | None = None,
         extra_other: dict | None = None, uavs: list | None = None) -> Project:
    """Writes the project atomically and returns it.

    ``base`` (the project that was loaded, None: a new one) gives every field the annotator does not own; its
    ``recording`` string is kept when it names ``recording``, else ``recording`` is stored relative to the
    project's folder when possible. ``fingerprint`` is used when ``base`` has none. ``extra_other``: ``extra``
    entries the annotator changed (``review``, ...), written over ``base``'s. ``uavs``: the per-UAV entries as the
    annotator holds them (``annotator.attributes``; None: ``base``'s); entries of UAVs without a tracker are dropped.

    Raises:
        EsuavError: the result would not be a valid project on this recording (nothing is written).
    """
    path = Path(path)
    rec = Path(recording).resolve()
    if base is not None and Path(base.recording_path()).resolve() == rec:
        rec_s = base.recording
    else:
        try:
            rec_s = os.path.relpath(rec, path.resolve().parent)
        except ValueError:  # another drive
            rec_s = str(rec)
    annotator = {
        "targets": [{"id": k, "name": n} for k, n in spec.targets],
        "next_tracker": spec.next_tracker, "next_target": spec.next_target,
        "recording_info": recording_info, "session": dict(session or {}),
        "history": {k: [[w, spec_to_json(a), spec_to_json(b)] for w, a, b in v] for k, v in (history or {}).items()},
    }
    old_extra = base.extra if base is not None else {}
    extra = {**old_extra, **{k: v for k, v in (extra_other or {}).items() if k != "annotator"},
             "annotator": annotator}
    if uavs is None and base is not None:
        uavs = base.uavs
    if uavs is not None:
        have = {t.target for t in spec.trackers}
        uavs = [dict(u) for u in uavs if u.get("target") in have] or None
    fp = base.recording_fingerprint if base is not None and base.recording_fingerprint else fingerprint
    other = dict(base.other) if base is not None else {}
    proj = Project(rec_s, list(spec.trackers), fp, dict(params) if params else None, extra, None, uavs, other)
    # the schema's checks on what is about to be written: the annotator never saves a project it would refuse
    parse_project(proj.to_json(), path=path)
    info = recording_info or {}
    if all(info.get(k) is not None for k in ("width", "height", "t_start_us", "t_end_us")):
        check_bounds(proj, RecordingBounds(int(info["width"]), int(info["height"]), int(info["t_start_us"]),
                                           int(info["t_end_us"]), info.get("n_events")))
    save_project(path, proj)
    return proj


def fingerprint(recording: str | os.PathLike, n_events: int | None) -> dict:
    return recording_fingerprint(recording, n_events)


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Writes bytes to ``path`` through a temporary file in the same folder (:func:`dataset.atomic.write_bytes`)."""
    write_bytes(path, data)


def recording_path(project_path: str | os.PathLike, loaded: dict) -> Path:
    """The recording a loaded project names, resolved against the project's folder."""
    return Path(loaded["project"].recording_path())


MAX_NAME_BYTES = 200  # file systems allow 255 bytes; the atomic writer's temporary adds a suffix


def safe_child(folder: str | os.PathLike, name: str) -> Path:
    """``folder / name`` for a file name typed in the browser, refusing anything that would leave ``folder``."""
    base = Path(folder).resolve()
    name = str(name).strip()
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\x00" in name or name.startswith("."):
        raise EsuavError(f"{name!r} is not a plain file name")
    if len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        raise EsuavError(f"the file name is {len(name.encode('utf-8', 'surrogatepass'))} bytes long; at most "
                         f"{MAX_NAME_BYTES} fit (with room for a temporary's suffix)")
    p = (base / name).resolve()
    if p.parent != base:
        raise EsuavError(f"{name!r} would leave the project folder")
    return p
