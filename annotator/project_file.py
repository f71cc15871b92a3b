"""The project file: read and written through ``tracker.project`` (design §2.3), so ``esuav label`` replays it.

The annotator's own state lives in the project's free ``extra`` object::

    extra.annotator = {"targets": [{"id": 1, "name": "UAV 1"}], "next_tracker": 2, "next_target": 2,
                       "recording_info": {"n_events", "width", "height", "t_start_us", "t_end_us"},
                       "session": {"t_us", "window_us", "forward_until_us"},
                       "history": {"done": [[what, spec, spec], ...], "undone": [...]}}   # the undo log

A tracker's backward extent is the project's ``start_us``. Saves are atomic (``tracker.project.save_project``).
A file that cannot be read as a project is never overwritten: loading raises an :class:`EsuavError` that says
it was left untouched.
"""

from __future__ import annotations

import os
from pathlib import Path

from dataset.atomic import write_bytes
from dataset.errors import EsuavError
from tracker.project import Project, TrackerSpec as ProjTracker, load_project, recording_fingerprint, save_project

from annotator.spec import Spec, TrackerSpec


def default_project_path(recording: str | os.PathLike) -> Path:
    """``<recording>.esuav.json`` beside the recording."""
    p = Path(recording)
    return p.with_name(p.name + ".esuav.json")


def spec_to_json(spec: Spec) -> dict:
    """A compact JSON form of a spec (used for the undo log)."""
    return {"trackers": [[t.id, t.target, t.t_us, t.x, t.y, t.end_us, t.back_us]
                         + ([t.vx, t.vy] if t.vx is not None or t.vy is not None else []) for t in spec.trackers],
            "targets": [[k, n] for k, n in spec.targets], "next": [spec.next_tracker, spec.next_target]}


def spec_from_json(d: dict) -> Spec:
    trackers = tuple(TrackerSpec(int(a), int(b), int(c), float(x), float(y), None if e is None else int(e),
                                 None if s is None else int(s),
                                 *(None if v is None else float(v) for v in (rest + [None, None])[:2]))
                     for a, b, c, x, y, e, s, *rest in d["trackers"])
    return Spec(trackers, tuple((int(k), str(n)) for k, n in d["targets"]), int(d["next"][0]), int(d["next"][1]))


def spec_from_project(proj: Project) -> Spec:
    ann = (proj.extra or {}).get("annotator") or {}
    trackers = tuple(TrackerSpec(t.id, t.target, t.seed_t_us, t.seed_x, t.seed_y, t.end_us, t.start_us,
                                 t.seed_vx, t.seed_vy) for t in proj.trackers)
    names = {int(g["id"]): str(g.get("name", f"UAV {g['id']}")) for g in ann.get("targets", [])}
    for t in trackers:
        names.setdefault(t.target, f"UAV {t.target}")
    used = {t.target for t in trackers}
    next_tracker = max([int(ann.get("next_tracker", 1))] + [t.id + 1 for t in trackers])
    next_target = max([int(ann.get("next_target", 1))] + [k + 1 for k in names])
    return Spec(trackers, tuple(sorted((k, n) for k, n in names.items() if k in used)), next_tracker, next_target)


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
    except (ValueError, KeyError, TypeError, IndexError) as e:
        raise EsuavError(f"corrupt annotator state in the project file ({e.__class__.__name__}: {e}); it was left "
                         f"untouched (fix it, or choose another project with --project)", path=path) from None
    return {"project": proj, "spec": spec, "history": history, "session": ann.get("session") or {},
            "recording_info": ann.get("recording_info") or {}}


def _strip(e: EsuavError, path: Path) -> str:
    s = str(e)
    for p in (str(path), os.fspath(path)):
        if s.startswith(p + ": "):
            return s[len(p) + 2:]
    return s


def dump(path: str | os.PathLike, *, recording: str | os.PathLike, recording_info: dict, spec: Spec,
         params: dict | None = None, session: dict | None = None, history: dict | None = None,
         fingerprint: dict | None = None, uavs: list | None = None) -> None:
    """Writes the project atomically; ``recording`` is stored relative to the project's folder when possible."""
    path = Path(path)
    rec = Path(recording).resolve()
    try:
        rec_s = os.path.relpath(rec, path.resolve().parent)
    except ValueError:  # another drive
        rec_s = str(rec)
    extra = {"annotator": {
        "targets": [{"id": k, "name": n} for k, n in spec.targets],
        "next_tracker": spec.next_tracker, "next_target": spec.next_target,
        "recording_info": recording_info, "session": dict(session or {}),
        "history": {k: [[w, spec_to_json(a), spec_to_json(b)] for w, a, b in v] for k, v in (history or {}).items()},
    }}
    trackers = [ProjTracker(t.id, t.target, t.t_us, t.x, t.y, t.end_us, t.back_us, seed_vx=t.vx, seed_vy=t.vy)
                for t in spec.trackers]
    save_project(path, Project(rec_s, trackers, fingerprint, dict(params) if params else None, extra,
                               uavs=list(uavs) if uavs else None))


def fingerprint(recording: str | os.PathLike, n_events: int | None) -> dict:
    return recording_fingerprint(recording, n_events)


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Writes bytes to ``path`` through a temporary file in the same folder (:func:`dataset.atomic.write_bytes`)."""
    write_bytes(path, data)


def recording_path(project_path: str | os.PathLike, loaded: dict) -> Path:
    """The recording a loaded project names, resolved against the project's folder."""
    return Path(loaded["project"].recording_path())


def safe_child(folder: str | os.PathLike, name: str) -> Path:
    """``folder / name`` for a file name typed in the browser, refusing anything that would leave ``folder``."""
    base = Path(folder).resolve()
    name = str(name).strip()
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\x00" in name or name.startswith("."):
        raise EsuavError(f"{name!r} is not a plain file name")
    p = (base / name).resolve()
    if p.parent != base:
        raise EsuavError(f"{name!r} would leave the project folder")
    return p
