"""The dataset folder convention: which files make a sequence.

::

    DATASET/
      <sequence>/
        labels.h5         required: the labelled event file (events + labels/label + labels/target)
        recording.<ext>   optional: the original recording, any supported format (.raw, .dat, .h5, ...)
        project.json      optional: the annotation project the labels were replayed from
        meta.json         optional: {"motion": ["hovering", ...], "scene": "...", "notes": "..."}
      manifest.json  statistics.json  dataset_card.md  plots/     written by ``esuav dataset build``

A sub-folder is a sequence when it holds ``labels.h5`` or a ``recording.*`` file (the second without the first
is a problem ``dataset check`` reports; the annotator's indexed copy ``recording.<ext>.events.h5`` of a recording
is not another one). Folders whose name starts with ``.`` or ``_``, and ``plots/``, are
never sequences. Sequences are taken in name order.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from dataset.atomic import is_temporary
from dataset.errors import EsuavError

LABELS_NAME = "labels.h5"
RECORDING_STEM = "recording"
META_NAME = "meta.json"
PROJECT_NAME = "project.json"
OUTPUT_NAMES = ("manifest.json", "statistics.json", "dataset_card.md", "plots")


@dataclass(frozen=True)
class Sequence:
    """One sequence of a dataset folder.

    Attributes:
        name: the sub-folder name.
        folder: its path.
        labels: path of ``labels.h5`` (None when missing).
        recordings: the ``recording.*`` files found (normally zero or one).
        meta: the parsed ``meta.json`` (empty when absent).
        meta_error: why ``meta.json`` could not be read (None when fine or absent).
    """

    name: str
    folder: Path
    labels: Path | None
    recordings: tuple[Path, ...] = ()
    meta: dict = field(default_factory=dict)
    meta_error: str | None = None

    @property
    def recording(self) -> Path | None:
        """The recording, when exactly one ``recording.*`` file exists."""
        return self.recordings[0] if len(self.recordings) == 1 else None


def find_sequences(root: str | os.PathLike) -> list[Sequence]:
    """Lists the sequences of a dataset folder (see the module docstring).

    Raises:
        EsuavError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise EsuavError("not a dataset folder", path=root)
    out = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        if sub.name.startswith((".", "_")) or sub.name in OUTPUT_NAMES:
            continue
        labels = sub / LABELS_NAME
        recs = tuple(sorted(p for p in sub.iterdir()
                            if p.is_file() and p.name.split(".", 1)[0] == RECORDING_STEM and "." in p.name
                            and not is_temporary(p.name) and not _index_copy(sub, p.name)))
        if not labels.is_file() and not recs:
            continue
        meta, err = {}, None
        mpath = sub / META_NAME
        if mpath.is_file():
            try:
                meta = json.loads(mpath.read_text(encoding="utf-8"))
                if not isinstance(meta, dict):
                    meta, err = {}, "meta.json is not a JSON object"
            except (OSError, ValueError) as e:
                err = f"meta.json is not valid JSON ({e.__class__.__name__})"
        out.append(Sequence(sub.name, sub, labels if labels.is_file() else None, recs, meta, err))
    return out


def _index_copy(folder: Path, name: str) -> bool:
    """``recording.raw.events.h5``: the annotator's indexed copy of ``recording.raw`` (not a recording)."""
    return name.endswith(".events.h5") and (folder / name[:-len(".events.h5")]).is_file()


def motion_types(meta: dict, attrs: dict | None = None) -> list[str]:
    """Motion types of a sequence written down in ``meta.json`` (``motion``) or, failing that, in the event
    file's root attributes (``motion`` / ``motion_types``: a string, a comma list, a JSON list or an array).
    (:mod:`dataset.build.motion` derives them from a truth table when neither has them.)"""
    for source in (meta, attrs or {}):
        for key in ("motion", "motion_types", "motions"):
            if key in source and source[key] is not None:
                return _as_list(source[key])
    return []


def _as_list(v) -> list[str]:
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    if isinstance(v, str):
        s = v.strip()
        if s.startswith("["):
            try:
                return _as_list(json.loads(s))
            except ValueError:
                pass
        return [w.strip() for w in s.split(",") if w.strip()]
    if isinstance(v, dict):
        return sorted({str(x) for x in v.values()})
    try:
        return [str(x.decode() if isinstance(x, bytes) else x) for x in v]
    except TypeError:
        return [str(v)]
