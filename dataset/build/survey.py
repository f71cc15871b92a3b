"""Surveys a dataset folder: scans every sequence once and lists the problems ``esuav dataset check`` reports.

Problem kinds (the second field of each reported line):

============== ==========================================================================================
kind           meaning
============== ==========================================================================================
missing        a sequence folder has a ``recording.*`` but no ``labels.h5``, or labels.h5 lacks
               ``labels/label`` or ``labels/target``
ambiguous      several ``recording.*`` files in one sequence folder
unreadable     a file cannot be read as a recording / event file, or ``meta.json`` is not a JSON object
count          labels.h5 and its recording hold different numbers of events
hash           same count, different events (the events hash differs: not made from this recording)
time           timestamps decrease somewhere (the event file needs non-decreasing t)
geometry       events outside the sensor given by the file's width x height
label-target   label and target disagree (label == 1 iff target >= 1; label in {0, 1}; target >= 0)
manifest       a file changed since ``manifest.json`` was built (its hash differs from the manifest's)
project        ``project.json`` breaks a rule of ``tracker.schema`` (the message names the field), checked
               against labels.h5's sensor size, time span and event count
============== ==========================================================================================
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from dataset.build.layout import PROJECT_NAME, Sequence, find_sequences, motion_types
from dataset.build.scan import (SIZE_MIN_EVENTS, SIZE_WINDOW_US, LabelScan, StreamScan, file_sha256,
                                scan_labels, scan_recording)
from dataset.errors import EsuavError

PROBLEM_KINDS = ("missing", "ambiguous", "unreadable", "count", "hash", "time", "geometry", "label-target",
                 "manifest", "project")


@dataclass(frozen=True)
class Problem:
    """One problem: ``str(problem)`` is the line ``dataset check`` prints (``path: kind: message``)."""

    sequence: str
    path: str
    kind: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.kind}: {self.message}"


@dataclass
class SequenceReport:
    """A sequence, what scanning it found, and its problems."""

    seq: Sequence
    labels: LabelScan | None = None
    labels_sha256: str | None = None
    labels_bytes: int | None = None
    recording: StreamScan | None = None
    recording_format: str | None = None
    recording_sha256: str | None = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def motion(self) -> list[str]:
        """Motion types: from meta.json, else the event file's attributes, else derived from gt_drones."""
        return self.motion_and_source[0]

    @property
    def motion_and_source(self) -> tuple[list[str], str | None]:
        m = motion_types(self.seq.meta)
        if m:
            return m, "meta.json"
        m = motion_types({}, self.labels.attrs if self.labels else None)
        if m:
            return m, "attributes"
        if self.labels is not None and self.labels.motion_derived:
            return list(self.labels.motion_derived), "gt_drones"
        return [], None


def _rel(root: Path, p: Path) -> str:
    try:
        return os.path.relpath(p, root)
    except ValueError:
        return str(p)


def survey(root: str | os.PathLike, *, window_us: int = SIZE_WINDOW_US, min_events: int = SIZE_MIN_EVENTS,
           use_manifest: bool = True, on_sequence=None) -> list[SequenceReport]:
    """Scans every sequence of ``root`` once; returns one :class:`SequenceReport` per sequence, in name order.

    Args:
        root: the dataset folder.
        window_us: window of the target size samples, us.
        min_events: fewest labelled events of a target in a window for a size sample.
        use_manifest: also compare file hashes with an existing ``root/manifest.json``.
        on_sequence: optional callback ``f(report)`` after each sequence (progress display).
    """
    root = Path(root)
    seqs = find_sequences(root)
    old = {}
    mpath = root / "manifest.json"
    if use_manifest and mpath.is_file():
        try:
            old = {s["name"]: s for s in json.loads(mpath.read_text(encoding="utf-8")).get("sequences", [])}
        except (OSError, ValueError, AttributeError, KeyError, TypeError):
            old = {}
    reports = []
    for seq in seqs:
        r = _survey_sequence(root, seq, window_us, min_events, old.get(seq.name))
        reports.append(r)
        if on_sequence is not None:
            on_sequence(r)
    return reports


def _survey_sequence(root: Path, seq: Sequence, window_us: int, min_events: int, old: dict | None) -> SequenceReport:
    r = SequenceReport(seq)
    add = lambda path, kind, msg: r.problems.append(Problem(seq.name, _rel(root, path), kind, msg))  # noqa: E731
    if seq.meta_error:
        add(seq.folder / "meta.json", "unreadable", seq.meta_error)
    if len(seq.recordings) > 1:
        add(seq.folder, "ambiguous", "several recording files: " + ", ".join(p.name for p in seq.recordings))
    if seq.labels is None:
        add(seq.folder, "missing", "no labels.h5 (a sequence needs its labelled event file)")
    else:
        try:
            r.labels = scan_labels(seq.labels, window_us=window_us, min_events=min_events)
        except EsuavError as e:
            add(seq.labels, "unreadable", _strip(str(e), seq.labels))
        r.labels_sha256 = file_sha256(seq.labels)
        r.labels_bytes = seq.labels.stat().st_size
    lab = r.labels
    if lab is not None:
        p = seq.labels
        for name in ("label", "target"):
            if name not in lab.labels_present:
                add(p, "missing", f"no labels/{name} array")
        _stream_problems(add, p, lab.stream)
        where = f" (first inconsistent event {lab.first_inconsistent})"
        for n, what in ((lab.n_label_no_target, "label 1 but target 0"),
                        (lab.n_target_no_label, "label 0 but a target >= 1"),
                        (lab.n_bad_label, "a label other than 0 or 1"),
                        (lab.n_negative_target, "a negative target")):
            if n:
                add(p, "label-target", f"{n} events have {what}{where}")
                where = ""
        src_n = lab.attrs.get("source_n_events")
        src_h = lab.attrs.get("source_events_sha256")
        if seq.recording is None and src_n is not None and int(src_n) != lab.stream.n_events:
            add(p, "count", f"labels.h5 holds {lab.stream.n_events} events, its recorded source {int(src_n)}")
        elif seq.recording is None and src_h and str(src_h) != lab.stream.events_sha256:
            add(p, "hash", "events differ from the source hash recorded in labels.h5")
    if seq.recording is not None:
        rp = seq.recording
        try:
            r.recording, info = scan_recording(rp)
            r.recording_format = info.format
        except EsuavError as e:
            add(rp, "unreadable", _strip(str(e), rp))
        r.recording_sha256 = file_sha256(rp)
        if r.recording is not None:
            _stream_problems(add, rp, r.recording)
            if lab is not None:
                a, b = lab.stream, r.recording
                if a.n_events != b.n_events:
                    add(seq.labels, "count", f"labels.h5 holds {a.n_events} events, {rp.name} {b.n_events}")
                elif a.events_sha256 != b.events_sha256:
                    add(seq.labels, "hash", f"labels.h5 and {rp.name} hold the same number of events "
                                            f"({a.n_events}) but different events (events hash differs)")
    project = seq.folder / PROJECT_NAME
    if project.is_file():
        msg = project_problem(project, lab)
        if msg:
            add(project, "project", msg)
    if old:
        for key, path, now in (("labels", seq.labels, r.labels_sha256), ("recording", seq.recording,
                                                                            r.recording_sha256)):
            was = (old.get(key) or {}).get("file_sha256")
            if was and now and was != now:
                add(path, "manifest", f"file changed since manifest.json was built (sha256 {now[:12]}..., "
                                      f"manifest {was[:12]}...)")
    return r


def project_problem(path: Path, lab: LabelScan | None) -> str | None:
    """Why the sequence's ``project.json`` is not a valid project for its labels.h5 (None: it is). Without a
    readable labels.h5 only the checks that need no recording run."""
    from tracker.schema import RecordingBounds, check_bounds, check_fingerprint
    from tracker.project import load_project

    try:
        proj = load_project(path)
        if lab is not None and lab.stream.n_events:
            s = lab.stream
            check_fingerprint(proj, n_events=s.n_events)
            check_bounds(proj, RecordingBounds(lab.width, lab.height, s.t_start_us, s.t_end_us, s.n_events))
    except EsuavError as e:
        return _strip(str(e), path)
    return None


def _stream_problems(add, path: Path, s: StreamScan) -> None:
    if s.n_time_decreases:
        add(path, "time", f"timestamps decrease {s.n_time_decreases} times (first at event {s.first_time_decrease})")
    if s.n_outside:
        add(path, "geometry", f"{s.n_outside} events lie outside the sensor")


def _strip(msg: str, path: Path) -> str:
    prefix = f"{os.fspath(path)}: "
    return msg[len(prefix):] if msg.startswith(prefix) else msg


def problems(reports: list[SequenceReport]) -> list[Problem]:
    """All problems of a survey, in sequence order."""
    return [p for r in reports for p in r.problems]
