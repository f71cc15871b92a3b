"""The markdown dataset card: what the dataset holds, its statistics and plots, and its check result."""

from __future__ import annotations


def _n(v: int | None) -> str:
    return "-" if v is None else f"{v:,}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f}%"


def dataset_card(manifest: dict, stats: dict, *, title: str, plots: list[str]) -> str:
    """Markdown text of the dataset card (``plots`` are paths relative to the card)."""
    seqs = manifest["sequences"]
    first = next((s for s in seqs if "width" in s), None)
    res = f"{first['width']}x{first['height']}" if first else "-"
    lines = [
        f"# {title}",
        "",
        "Event-camera UAV dataset with per-event labels (label 1 = the event belongs to a UAV, target = its",
        "identity). Built by `esuav dataset build`; the manifest (`manifest.json`) holds every count and hash.",
        "",
        "| | |",
        "|---|---|",
        f"| sequences | {manifest['n_sequences']} |",
        f"| events | {_n(manifest['n_events'])} |",
        f"| labelled events | {_n(manifest['n_labelled'])} "
        f"({_pct(manifest['n_labelled'] / manifest['n_events'] if manifest['n_events'] else None)}) |",
        f"| duration | {manifest['duration_s']:.3f} s |",
        f"| UAV tracks (targets, summed over sequences) | {manifest['uav_count']} |",
        f"| resolution | {res} px |",
        f"| target size samples | {_n(stats['n_size_samples'])} "
        f"({stats['size_window_us'] / 1000:.1f} ms windows, >= {stats['size_min_events']} events) |",
        f"| targets under 32x32 px (w h < 1024) | {_pct(stats['share_under_32x32'])} |",
        f"| targets within 32 px on both sides | {_pct(stats['share_fits_32'])} |",
        f"| median equivalent side | {'n/a' if stats['size_px']['median_side'] is None else format(stats['size_px']['median_side'], '.1f') + ' px'} |",
        "",
        "## Sequences",
        "",
        "| sequence | events | labelled | duration (s) | UAVs | motion | recording |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    for s in seqs:
        rec = s.get("recording")
        rec_s = f"`{rec['path']}` ({rec['format']})" if rec else "-"
        if "n_events" in s:
            lines.append(f"| {s['name']} | {_n(s['n_events'])} | {_n(s['n_labelled'])} | {s['duration_s']:.3f} | "
                         f"{s['uav_count']} | {', '.join(s['motion']) or '-'} | {rec_s} |")
        else:
            lines.append(f"| {s['name']} | - | - | - | - | - | {rec_s} |")
    if stats["motion_types"]:
        lines += ["", "## Motion types", "", "| motion | sequences |", "|---|---:|"]
        lines += [f"| {k} | {v} |" for k, v in stats["motion_types"].items()]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{p.rsplit('/', 1)[-1][:-4].replace('_', ' ')}]({p})" for p in plots]
    probs = [p for s in seqs for p in s["problems"]]
    lines += ["", "## Check", ""]
    if probs:
        lines += [f"{len(probs)} problem(s) found by `esuav dataset check`:", "", "```"] + probs + ["```"]
    else:
        lines.append("`esuav dataset check` found no problem: labels aligned with their recordings (count and "
                     "events hash), time non-decreasing, label == 1 iff target >= 1.")
    lines += ["", "## Hashes", "", "| sequence | labels.h5 sha256 | events sha256 | recording sha256 |",
              "|---|---|---|---|"]
    for s in seqs:
        lab, rec = s.get("labels") or {}, s.get("recording") or {}
        lines.append(f"| {s['name']} | `{(lab.get('file_sha256') or '-')[:16]}` | "
                     f"`{(lab.get('events_sha256') or '-')[:16]}` | `{(rec.get('file_sha256') or '-')[:16]}` |")
    lines.append("")
    return "\n".join(lines)
