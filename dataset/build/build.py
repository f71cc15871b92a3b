"""``build_dataset``: survey a dataset folder and write its manifest, statistics, plots and card."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dataset.atomic import write_json, write_text
from dataset.build.card import dataset_card
from dataset.build.manifest import build_manifest
from dataset.build.plots import write_plots
from dataset.build.scan import SIZE_MIN_EVENTS, SIZE_WINDOW_US
from dataset.build.statistics import compute_statistics
from dataset.build.survey import Problem, problems, survey
from dataset.errors import EsuavError


@dataclass(frozen=True)
class BuildResult:
    """What :func:`build_dataset` wrote and found."""

    manifest: dict
    statistics: dict
    problems: list[Problem]
    written: list[Path]


def build_dataset(root: str | os.PathLike, *, out: str | os.PathLike | None = None, plots: bool = True,
                  window_us: int = SIZE_WINDOW_US, min_events: int = SIZE_MIN_EVENTS, title: str | None = None,
                  on_sequence=None) -> BuildResult:
    """Surveys ``root`` and writes ``manifest.json``, ``statistics.json``, ``plots/*.png`` and
    ``dataset_card.md`` into ``out`` (default: ``root``). Every file is written atomically.

    Args:
        root: the dataset folder (layout in :mod:`dataset.build.layout`).
        out: output folder (created when missing).
        plots: write the PNG plots.
        window_us: window of a target size sample, us.
        min_events: fewest labelled events in a window for a size sample.
        title: card title (default: the folder name).

    Raises:
        EsuavError: ``root`` is not a folder or holds no sequence.
    """
    root = Path(root)
    if window_us <= 0 or min_events <= 0:
        raise EsuavError("the size window and the minimum event count must be positive")
    reports = survey(root, window_us=window_us, min_events=min_events, on_sequence=on_sequence)
    if not reports:
        raise EsuavError("no sequence found (expected sub-folders holding labels.h5)", path=root)
    out = Path(out) if out is not None else root
    out.mkdir(parents=True, exist_ok=True)
    manifest = build_manifest(root, reports)
    stats = compute_statistics(reports, window_us=window_us, min_events=min_events)
    written = []
    plot_paths = write_plots(stats, out / "plots") if plots else []
    written += plot_paths
    write_json(out / "statistics.json", stats)
    written.append(out / "statistics.json")
    rel = [os.path.relpath(p, out).replace(os.sep, "/") for p in plot_paths]
    write_text(out / "dataset_card.md", dataset_card(manifest, stats, title=title or root.resolve().name, plots=rel))
    written.append(out / "dataset_card.md")
    write_json(out / "manifest.json", manifest)  # last: its presence means the build completed
    written.append(out / "manifest.json")
    return BuildResult(manifest, stats, problems(reports), written)


def check_dataset(root: str | os.PathLike, *, use_manifest: bool = True) -> list[Problem]:
    """The problems of a dataset folder (empty when it is consistent); writes nothing.

    Raises:
        EsuavError: ``root`` is not a folder or holds no sequence.
    """
    reports = survey(root, use_manifest=use_manifest)
    if not reports:
        raise EsuavError("no sequence found (expected sub-folders holding labels.h5)", path=root)
    return problems(reports)
