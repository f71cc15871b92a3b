"""Dataset building: the folder convention, manifest, statistics, plots, dataset card and checks.

``esuav dataset build DIR`` and ``esuav dataset check DIR`` (in :mod:`dataset.build_cli`) are thin shells over
:func:`build_dataset` and :func:`check_dataset`.
"""

from __future__ import annotations

try:
    from importlib.metadata import version as _version

    __version__ = _version("esuav")
except Exception:  # not installed (running from a source tree)
    __version__ = "0.0.0+source"

from dataset.build.build import BuildResult, build_dataset, check_dataset  # noqa: E402
from dataset.build.layout import Sequence, find_sequences  # noqa: E402
from dataset.build.scan import events_sha256, file_sha256  # noqa: E402
from dataset.build.survey import PROBLEM_KINDS, Problem, SequenceReport, survey  # noqa: E402

__all__ = ["BuildResult", "build_dataset", "check_dataset", "Sequence", "find_sequences", "events_sha256",
           "file_sha256", "PROBLEM_KINDS", "Problem", "SequenceReport", "survey"]
