"""Dataset mode: the recordings of a dataset folder (docs/dataset.md) with their annotation status, opened one
after the other; plain Python, no viser (``annotator.dataset_app`` shows it).

A sequence ``DIR/<sequence>/`` is annotated on its ``recording.<ext>`` with the project ``project.json`` beside
it; exporting writes ``labels.h5`` (the labelled event file, ``annotator.exports.export_event_file``) and
``meta.json`` (the UAV attributes, :func:`annotator.attributes.meta_of`, merged into what the file already
holds) where ``esuav dataset build`` reads them.

Listing reads only small files (each ``project.json``, and stats): no recording is opened, so a folder of many
sequences lists at once. The status of a sequence:

* ``not started``: no project, or a project without trackers;
* ``reviewed``: the project's review summary (``extra.review_status``, written by :func:`summarise` on export and
  when the annotator leaves the recording) says every problem of the review queue was reviewed or dismissed,
  and the trackers were not edited since (``trackers_sha256``, :func:`trackers_digest`, matches);
* ``in progress``: otherwise.

Labelled events come from the last export (``extra.export.n_labelled``; none before the first), the UAV count
from the project's trackers. A sequence that cannot be annotated (no recording, several, a project that does
not parse) is listed with its problem; the others still open.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from dataset.errors import EsuavError

PROJECT_NAME = "project.json"
LABELS_NAME = "labels.h5"
META_NAME = "meta.json"
RECORDING_STEM = "recording"
NOT_STARTED, IN_PROGRESS, REVIEWED = "not started", "in progress", "reviewed"
INDEX_SUFFIX = ".events.h5"  # annotator.source's converted copy of a non-HDF5 recording


@dataclass(frozen=True)
class Entry:
    """One sequence of the folder as the list shows it."""

    name: str
    folder: Path
    recording: Path | None
    status: str
    n_uavs: int = 0
    n_trackers: int = 0
    n_labelled: int | None = None
    problem: str | None = None

    @property
    def project(self) -> Path:
        return self.folder / PROJECT_NAME

    @property
    def openable(self) -> bool:
        return self.problem is None and self.recording is not None


def _recordings(folder: Path) -> list[Path]:
    out = []
    names = {p.name for p in folder.iterdir()}
    for p in sorted(folder.iterdir()):
        n = p.name
        if not p.is_file() or n.split(".", 1)[0] != RECORDING_STEM or "." not in n or ".tmp" in n:
            continue
        if n.endswith(INDEX_SUFFIX) and n[:-len(INDEX_SUFFIX)] in names:
            continue  # the indexed copy of another recording
        if n.endswith(".esuav.json"):
            continue
        out.append(p)
    return out


def trackers_digest(trackers: list) -> str:
    """SHA-256 of a project's ``trackers`` list (JSON, sorted keys): what the review summary was made on."""
    import hashlib

    return hashlib.sha256(json.dumps(trackers, sort_keys=True).encode()).hexdigest()


def entry(folder: str | os.PathLike) -> Entry:
    """The list entry of one sequence folder (never raises: a problem is the entry's ``problem``)."""
    folder = Path(folder)
    recs = _recordings(folder)
    problem = None
    rec = recs[0] if len(recs) == 1 else None
    if not recs:
        problem = ("no recording.<ext> to annotate (labels.h5 alone)" if (folder / LABELS_NAME).is_file()
                   else "no recording.<ext>")
    elif len(recs) > 1:
        problem = f"several recordings ({', '.join(p.name for p in recs)})"
    status, n_uavs, n_trk, n_lab = NOT_STARTED, 0, 0, None
    pj = folder / PROJECT_NAME
    if pj.is_file():
        try:
            try:
                d = json.loads(pj.read_text(encoding="utf-8"))
            except ValueError as e:
                raise EsuavError(f"not valid JSON ({e})") from None
            from tracker.project import project_from_json

            proj = project_from_json(d, path=str(pj))
            n_trk = len(proj.trackers)
            n_uavs = len({t.target for t in proj.trackers})
            extra = proj.extra or {}
            exp = extra.get("export") or {}
            if isinstance(exp.get("n_labelled"), int):
                n_lab = exp["n_labelled"]
            if n_trk:
                st = extra.get("review_status") or {}
                fresh = st.get("trackers_sha256") == trackers_digest(d.get("trackers") or [])
                status = REVIEWED if fresh and st.get("done") else IN_PROGRESS
            if rec is not None and Path(proj.recording_path()).resolve() != rec.resolve():
                problem = problem or f"project.json names another recording ({proj.recording})"
        except (OSError, ValueError, EsuavError) as e:
            msg = str(e)
            if msg.startswith(str(pj) + ": "):
                msg = msg[len(str(pj)) + 2:]
            problem = problem or f"project.json: {msg}"
    return Entry(folder.name, folder, rec, status, n_uavs, n_trk, n_lab, problem)


def list_dataset(root: str | os.PathLike) -> list[Entry]:
    """Every sequence of a dataset folder, in name order: sub-folders holding a ``recording.*``, a
    ``labels.h5`` or a ``project.json`` (not ``.``- / ``_``-folders, not ``plots/``).

    Raises:
        EsuavError: ``root`` is not a folder, or holds no sequence.
    """
    root = Path(root)
    if not root.is_dir():
        raise EsuavError("not a dataset folder", path=root)
    out = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        if sub.name.startswith((".", "_")) or sub.name == "plots":
            continue
        names = os.listdir(sub)
        if not any(n.startswith(RECORDING_STEM + ".") or n in (LABELS_NAME, PROJECT_NAME) for n in names):
            continue
        out.append(entry(sub))
    if not out:
        raise EsuavError("no sequence in this folder (a sequence is <sequence>/recording.<ext>)", path=root)
    return out


def is_dataset(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder with at least one sequence sub-folder."""
    try:
        list_dataset(path)
        return True
    except EsuavError:
        return False


def open_entry(e: Entry, **kw):
    """Opens a sequence in the annotator model (project ``<sequence>/project.json``, created on first save)."""
    from annotator.model import Annotation

    if not e.openable:
        raise EsuavError(f"cannot open {e.name}: {e.problem}", path=e.folder)
    return Annotation.open(e.recording, project=e.project, **kw)


def summarise(ann) -> dict:
    """Recomputes the review queue of an opened sequence and stores its summary in the project
    (``extra.review_status``: open / reviewed / dismissed / total / done, and the digest of the trackers it was
    made on); saves the project. Waits for a running propagation first."""
    from annotator.review import ReviewQueue

    ann.wait()
    q = ReviewQueue(ann)
    q.refresh(force=True)
    st = dict(q.status())
    with ann.lock:
        ann.save()
        d = json.loads(Path(ann.project_path).read_text(encoding="utf-8"))
        st["trackers_sha256"] = trackers_digest(d.get("trackers") or [])
        ann.extra_other["review_status"] = st
        ann.save()
    return st


def export_entry(ann, e: Entry) -> dict:
    """Writes ``<sequence>/labels.h5`` and ``meta.json`` (UAV attributes merged into the existing keys) and
    saves the project with the export summary. Returns ``{"labels", "meta", "n_labelled", "n_uavs"}``."""
    import numpy as np

    from annotator import exports
    from annotator.attributes import meta_of
    from dataset.atomic import write_json

    if ann.jobs.busy():
        ann.wait()
    if ann.project_path is None or Path(ann.project_path).resolve() != e.project.resolve():
        raise EsuavError("this annotation is not the sequence's project.json", path=e.folder)
    out = exports.export_event_file(ann, e.folder / LABELS_NAME)
    n_lab = 0
    n_uav = set()
    for i0 in range(0, ann.source.n_events, 1 << 20):
        tgt = ann.labels(i0, min(ann.source.n_events, i0 + (1 << 20)))
        n_lab += int(np.count_nonzero(tgt))
        n_uav |= set(np.unique(tgt[tgt > 0]).tolist())
    meta_path = e.folder / META_NAME
    meta = {}
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            if not isinstance(meta, dict):
                meta = {}
        except ValueError:
            meta = {}
    meta.update(meta_of(getattr(ann, "uavs", [])))
    write_json(meta_path, meta)
    with ann.lock:
        ann.extra_other["export"] = {"labels": LABELS_NAME, "n_labelled": n_lab, "n_uavs": len(n_uav)}
    summarise(ann)
    return {"labels": out, "meta": meta_path, "n_labelled": n_lab, "n_uavs": len(n_uav)}


class DatasetSession:
    """The dataset being annotated: its list, the open sequence, next / previous."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.entries = list_dataset(self.root)
        self.current: str | None = None

    def refresh(self) -> list[Entry]:
        self.entries = list_dataset(self.root)
        return self.entries

    def get(self, name: str) -> Entry:
        for e in self.entries:
            if e.name == name:
                return e
        raise EsuavError(f"there is no sequence {name!r}", path=self.root)

    def neighbour(self, k: int) -> Entry:
        """The next (``k = +1``) or previous (``-1``) openable sequence from the current one."""
        ok = [e for e in self.entries if e.openable]
        if not ok:
            raise EsuavError("no sequence of this folder can be opened", path=self.root)
        names = [e.name for e in ok]
        if self.current not in names:
            return ok[0] if k > 0 else ok[-1]
        i = names.index(self.current) + k
        if not 0 <= i < len(ok):
            raise EsuavError("this is the " + ("last" if k > 0 else "first") + " sequence")
        return ok[i]
