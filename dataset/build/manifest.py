"""The dataset manifest: sequences, event counts, durations, labelled event counts, source hashes."""

from __future__ import annotations

import os
from pathlib import Path

from dataset.build.survey import SequenceReport, problems

MANIFEST_FORMAT = "esuav-dataset-manifest"
MANIFEST_VERSION = 1


def sequence_entry(root: Path, r: SequenceReport) -> dict:
    """The manifest entry of one sequence (paths relative to the dataset folder)."""
    seq, lab = r.seq, r.labels
    e: dict = {"name": seq.name}
    if seq.labels is not None:
        e["labels"] = {"path": os.path.relpath(seq.labels, root), "bytes": r.labels_bytes,
                       "file_sha256": r.labels_sha256,
                       "events_sha256": lab.stream.events_sha256 if lab else None}
    else:
        e["labels"] = None
    if seq.recording is not None:
        rec = r.recording
        e["recording"] = {"path": os.path.relpath(seq.recording, root), "format": r.recording_format,
                          "bytes": seq.recording.stat().st_size, "file_sha256": r.recording_sha256,
                          "n_events": rec.n_events if rec else None,
                          "events_sha256": rec.events_sha256 if rec else None}
    else:
        e["recording"] = None
    if lab is not None:
        s = lab.stream
        dur = (s.t_end_us - s.t_start_us) / 1e6 if s.n_events else 0.0
        e.update({
            "width": lab.width, "height": lab.height,
            "n_events": s.n_events, "t_start_us": s.t_start_us, "t_end_us": s.t_end_us, "duration_s": dur,
            "n_labelled": lab.n_labelled,
            "labelled_share": lab.n_labelled / s.n_events if s.n_events else 0.0,
            "uav_count": len(lab.target_events),
            "targets": {str(k): v for k, v in lab.target_events.items()},
            "motion": r.motion_and_source[0],
            "motion_source": r.motion_and_source[1],
        })
    if seq.meta:
        e["meta"] = seq.meta
    e["problems"] = [str(p) for p in r.problems]
    return e


def build_manifest(root: str | os.PathLike, reports: list[SequenceReport]) -> dict:
    """The manifest of a surveyed dataset (a JSON-able dict)."""
    root = Path(root)
    seqs = [sequence_entry(root, r) for r in reports]
    ok = [s for s in seqs if "n_events" in s]
    from dataset.build import __version__

    return {
        "format": MANIFEST_FORMAT,
        "format_version": MANIFEST_VERSION,
        "toolkit_version": __version__,
        "n_sequences": len(seqs),
        "n_events": sum(s["n_events"] for s in ok),
        "n_labelled": sum(s["n_labelled"] for s in ok),
        "duration_s": sum(s["duration_s"] for s in ok),
        "uav_count": sum(s["uav_count"] for s in ok),
        "n_problems": len(problems(reports)),
        "sequences": seqs,
    }
