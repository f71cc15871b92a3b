"""PNG plots of the dataset statistics (matplotlib's Agg canvas directly: no pyplot, no global backend)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dataset.atomic import atomic_path

PLOT_NAMES = ("target_sizes.png", "events_per_sequence.png", "uavs_and_motion.png", "statistics.png")


def _figure(w: float, h: float, ncols: int = 1, nrows: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes.ravel()


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})


def draw_sizes(ax, stats: dict) -> None:
    hist = stats["size_histogram"]
    edges = [e if e is not None else float("inf") for e in hist["edges_px"]]
    counts = np.asarray(hist["counts"], float)
    left = np.asarray(edges[:-1])
    width = np.diff(np.asarray(edges[:-1] + [edges[-2] + 4.0]))
    ax.bar(left, counts, width=width, align="edge", color="#4c72b0", edgecolor="white", linewidth=0.5)
    ax.axvline(32, color="#c44e52", linestyle="--", linewidth=1.2)
    share = stats["share_under_32x32"]
    label = "n/a" if share is None else f"{100 * share:.1f}%"
    ax.set_title(f"Target size (under 32x32 px: {label})")
    ax.set_xlabel("equivalent side sqrt(w h), px (last bin: >= 128)")
    ax.set_ylabel(f"samples ({stats['size_window_us'] / 1000:.1f} ms windows)")


def draw_events(ax, stats: dict) -> None:
    seqs = stats["sequences"]
    names = [s["name"] for s in seqs]
    x = np.arange(len(seqs))
    ev = np.array([s["n_events"] for s in seqs], float)
    lab = np.array([s["n_labelled"] for s in seqs], float)
    ax.bar(x - 0.2, ev, width=0.4, label="events", color="#4c72b0")
    ax.bar(x + 0.2, np.maximum(lab, 0), width=0.4, label="labelled events", color="#dd8452")
    if len(seqs) and ev.max() > 0:
        ax.set_yscale("log")
    ax.set_xticks(x, names, rotation=45 if len(names) > 4 else 0, ha="right" if len(names) > 4 else "center",
                  fontsize=8)
    ax.set_title("Events per sequence")
    ax.legend(fontsize=8)


def draw_uavs(ax, stats: dict) -> None:
    seqs = stats["sequences"]
    counts = np.array([s["uav_count"] for s in seqs], int)
    if counts.size:
        values, freq = np.unique(counts, return_counts=True)
        ax.bar(values, freq, color="#55a868")
        ax.set_xticks(values)
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("UAVs per sequence")
    ax.set_xlabel("UAV count")
    ax.set_ylabel("sequences")


def draw_motion(ax, stats: dict) -> None:
    mt = stats["motion_types"]
    if mt:
        names = list(mt)
        ax.barh(np.arange(len(names)), [mt[k] for k in names], color="#8172b2")
        ax.set_yticks(np.arange(len(names)), names, fontsize=8)
        ax.invert_yaxis()
    else:
        ax.text(0.5, 0.5, "no motion types recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_yticks([])
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("Motion types")
    ax.set_xlabel("sequences")


def write_plots(stats: dict, folder: str | os.PathLike) -> list[Path]:
    """Writes the PNG plots into ``folder`` (created when missing); returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, draw, size in (("target_sizes.png", draw_sizes, (6, 4)),
                             ("events_per_sequence.png", draw_events, (max(6, 0.5 * len(stats["sequences"])), 4))):
        fig, (ax,) = _figure(*size)
        draw(ax, stats)
        _save(fig, folder / name)
        out.append(folder / name)
    fig, axes = _figure(10, 4, ncols=2)
    draw_uavs(axes[0], stats)
    draw_motion(axes[1], stats)
    _save(fig, folder / "uavs_and_motion.png")
    out.append(folder / "uavs_and_motion.png")
    fig, axes = _figure(12, 8, ncols=2, nrows=2)
    for ax, draw in zip(axes, (draw_sizes, draw_events, draw_uavs, draw_motion)):
        draw(ax, stats)
    fig.suptitle("Dataset statistics")
    _save(fig, folder / "statistics.png")
    out.append(folder / "statistics.png")
    return out
