"""Replay every annotation project of a dataset folder: ``<sequence>/project.json`` -> ``<sequence>/labels.h5``
(docs/dataset.md), one job per sequence, resumable.

A job is a plain dict and :func:`label_job` a top-level function of it that writes its own output, so any
engine of ``esuav bench`` (``eval.bench.engines.map_jobs``: this process, a process pool, Ray, Dask; the command
``esuav dataset label`` picks it) runs it unchanged and the outputs are the same whichever ran it. Each output is written to a temporary name and renamed when complete
(:func:`dataset.atomic.atomic_path`), and carries a stamp in its root attributes: ``project_sha256`` (the
project file's bytes) and ``recording_size`` / ``recording_mtime_ns`` of the recording it was replayed on. A
sequence whose ``labels.h5`` has the stamp of its current project and recording is up to date and skipped
(unless forced): a killed run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

from dataset.errors import EsuavError

PROJECT_NAME = "project.json"
LABELS_NAME = "labels.h5"
STAMP_KEYS = ("project_sha256", "recording_size", "recording_mtime_ns")


def _sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def stamp(project_path: str | os.PathLike) -> dict:
    """The stamp a ``labels.h5`` replayed from this project now would carry.

    Raises:
        EsuavError: the project cannot be read, or its recording does not exist.
    """
    from tracker.project import load_project

    proj = load_project(project_path)
    rec = proj.recording_path()
    if not os.path.isfile(rec):
        raise EsuavError(f"the project's recording {rec} does not exist", path=project_path)
    st = os.stat(rec)
    return {"project_sha256": _sha256(project_path), "recording_size": int(st.st_size),
            "recording_mtime_ns": int(st.st_mtime_ns)}


def read_stamp(labels_path: str | os.PathLike) -> dict | None:
    """The stamp of an existing ``labels.h5`` (None when absent, unreadable or made another way)."""
    import h5py

    try:
        with h5py.File(labels_path, "r") as h:
            out = {}
            for k in STAMP_KEYS:
                if k not in h.attrs:
                    return None
                v = h.attrs[k]
                out[k] = v.decode() if isinstance(v, bytes) else (str(v) if k == "project_sha256" else int(v))
            return out
    except (OSError, ValueError):
        return None


def plan(root: str | os.PathLike, *, force: bool = False, sequences: list[str] | None = None
         ) -> tuple[list[dict], list[dict]]:
    """The jobs of a dataset folder: one per ``<sequence>/project.json`` (name order). Returns ``(jobs,
    skipped)``; a skipped entry is ``{"sequence", "status": "up to date" | "error: ..."}``.

    Raises:
        EsuavError: ``root`` is not a folder, holds no project, or ``sequences`` names an unknown one.
    """
    root = Path(root)
    if not root.is_dir():
        raise EsuavError("not a dataset folder", path=root)
    seqs = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))
                  and (p / PROJECT_NAME).is_file())
    if sequences is not None:
        names = {p.name for p in seqs}
        bad = [s for s in sequences if s not in names]
        if bad:
            raise EsuavError(f"no project for sequence(s) {', '.join(bad)} (a sequence needs "
                             f"<sequence>/{PROJECT_NAME})", path=root)
        seqs = [p for p in seqs if p.name in set(sequences)]
    if not seqs:
        raise EsuavError(f"no sequence with a {PROJECT_NAME} in this folder", path=root)
    jobs, skipped = [], []
    for p in seqs:
        proj, out = p / PROJECT_NAME, p / LABELS_NAME
        try:
            want = stamp(proj)
        except EsuavError as e:
            skipped.append({"sequence": p.name, "status": f"error: {e}"})
            continue
        if not force and out.is_file() and read_stamp(out) == want:
            skipped.append({"sequence": p.name, "status": "up to date"})
            continue
        jobs.append({"sequence": p.name, "project": str(proj.resolve()), "out": str(out.resolve()),
                     "stamp": want})
    return jobs, skipped


def label_job(job: dict) -> dict:
    """Replays one project into its ``labels.h5`` (atomically, with the stamp). Never raises: a failure is the
    result's ``status`` (``"error: ..."``), so one bad sequence does not stop a run."""
    import h5py

    from dataset.atomic import atomic_path
    from tracker.label import replay_labels
    from tracker.project import load_project

    t0 = time.perf_counter()
    res = {"sequence": job["sequence"], "out": job["out"]}
    try:
        proj = load_project(job["project"])
        if os.path.abspath(job["out"]) == os.path.abspath(proj.recording_path()):
            raise EsuavError("the output would overwrite the recording", path=job["out"])
        with atomic_path(job["out"]) as tmp:
            r = replay_labels(proj, out=tmp)
            with h5py.File(tmp, "r+") as h:
                for k, v in job["stamp"].items():
                    h.attrs[k] = v
        res.update(status="ok", n_events=int(r.n_events), n_labelled=int(r.n_labelled),
                   n_trackers=len(proj.trackers), n_uavs=len({t.target for t in proj.trackers}))
    except EsuavError as e:
        res["status"] = f"error: {e}"
    except Exception as e:  # a worker must report, not die
        res["status"] = f"error: {e.__class__.__name__}: {e}"
    res["seconds"] = round(time.perf_counter() - t0, 3)
    return res
