"""Predictions of external detectors (published methods) placed in the same tables.

An ``external:NAME=PATH`` detector reads, for each sequence, one prediction file that another program wrote:

* ``PATH`` with ``{sequence}`` in it is a pattern: ``/preds/dfine/{sequence}.txt``;
* otherwise ``PATH`` is a folder holding ``<sequence>.<ext>`` (the one file with that stem) or
  ``<sequence>/`` with a single prediction file inside.

Any format :func:`eval.load_prediction` reads is accepted, which is what ``esuav eval`` reads: an event file
with per-event ``labels/score`` or ``labels/label`` (optionally ``labels/target`` and a ``uav_tracks`` table),
per-event ``.npy`` / ``.npz`` arrays row-aligned with the sequence's events, or per-frame boxes (MOT text,
FRED ``coordinates.txt`` / ``interpolated_coordinates.txt``), projected onto the events they contain. The file is
evaluated where it is (never copied, never deleted); its GFLOPs come from a ``gflops`` entry of an optional
``PATH/gflops.json`` (``{"gflops": 6.5}``) when the method's paper reports one.
"""

from __future__ import annotations

import json
import os

from dataset.errors import EsuavError


def find_external(path: str, sequence: str) -> str:
    """The prediction file of ``sequence`` under an external spec's ``path``.

    Raises:
        EsuavError: no file, or several candidates.
    """
    if "{sequence}" in path:
        f = path.replace("{sequence}", sequence)
        if not os.path.isfile(f):
            raise EsuavError(f"no prediction for sequence {sequence!r}", path=f)
        return f
    if not os.path.isdir(path):
        raise EsuavError("external predictions: not a folder (and no {sequence} pattern)", path=path)
    sub = os.path.join(path, sequence)
    if os.path.isdir(sub):
        files = sorted(f for f in os.listdir(sub) if not f.startswith(".") and os.path.isfile(os.path.join(sub, f)))
        if len(files) == 1:
            return os.path.join(sub, files[0])
        raise EsuavError(f"expected one prediction file in the folder, found {len(files)}", path=sub)
    cands = sorted(f for f in os.listdir(path) if not f.startswith(".") and f.split(".", 1)[0] == sequence
                   and os.path.isfile(os.path.join(path, f)))
    if len(cands) == 1:
        return os.path.join(path, cands[0])
    if not cands:
        raise EsuavError(f"no prediction file {sequence}.* for sequence {sequence!r}", path=path)
    raise EsuavError(f"several prediction files for sequence {sequence!r}: {', '.join(cands)}", path=path)


def external_gflops(path: str) -> float | None:
    """GFLOPs of an external method from ``gflops.json`` beside its predictions (None when absent)."""
    folder = path if os.path.isdir(path) else os.path.dirname(path.split("{sequence}", 1)[0].rstrip("/") + "/x")
    f = os.path.join(folder, "gflops.json")
    if not os.path.isfile(f):
        return None
    try:
        v = json.load(open(f, encoding="utf-8")).get("gflops")
        return None if v is None else float(v)
    except (OSError, ValueError, AttributeError, TypeError):
        raise EsuavError("gflops.json must be a JSON object with a number 'gflops'", path=f) from None
