"""The annotation itself: tracker seeds grouped into UAVs, as immutable values, and the edits on them.

An annotation is not its labels: it is the set of seeds and cuts (the project file); the labels are what a
deterministic replay of the trackers gives. Every edit here is a pure function ``spec -> (spec, t_affected)``
where ``t_affected`` (us) is the earliest time whose tracker state the edit changes: propagation results
before it stay valid, everything from it on is recomputed (from the nearest checkpoint before it).

A tracker is a :class:`tracker.project.TrackerSeed`, the type of the project file: it starts at its seed
``(t_us, x, y)`` (us, px), runs forward until ``end_us`` (None: to the end or until lost) and, when ``start_us`` is
set, also backward from the seed down to ``start_us``. ``target`` is the UAV (>= 1) it belongs to. Edits keep
every field they do not change (scales, ``extra``, keys of other tools). Clicks are checked with the project
rules (:class:`tracker.schema.RecordingBounds`, here ``Sensor``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from dataset.errors import EsuavError
from tracker.project import TrackerSeed
from tracker.schema import RecordingBounds as Sensor
from tracker.state import NO_END as NO_TIME  # "no time is affected" (after every event)


@dataclass(frozen=True)
class Spec:
    """All trackers and the UAV names; an immutable snapshot (the undo log stores these)."""

    trackers: tuple[TrackerSeed, ...] = ()
    targets: tuple[tuple[int, str], ...] = ()  # (uav id, name), sorted by id
    next_tracker: int = 1
    next_target: int = 1
    # ends of automatic blobs (tracker.uav.edits.AutoEdit) per UAV: ((target, edit), ...), sorted; saved in the
    # UAV's ``uavs`` entry as ``auto_edits``
    auto_edits: tuple = ()

    def auto_edits_of(self, target: int) -> tuple:
        return tuple(e for t, e in self.auto_edits if t == int(target))

    def tracker(self, tracker_id: int) -> TrackerSeed:
        for t in self.trackers:
            if t.id == tracker_id:
                return t
        raise EsuavError(f"there is no tracker {tracker_id}")

    def target_ids(self) -> list[int]:
        return [k for k, _ in self.targets]

    def target_name(self, target: int) -> str:
        return dict(self.targets).get(target, f"UAV {target}")

    def trackers_of(self, target: int) -> list[TrackerSeed]:
        return [t for t in self.trackers if t.target == target]


def _with_target(spec: Spec, target: int | None) -> tuple[Spec, int]:
    """Resolves ``target`` (None: a new UAV), creating the UAV entry when it does not exist."""
    if target is None:
        target = spec.next_target
    target = int(target)
    if target < 1:
        raise EsuavError(f"UAV ids start at 1, got {target}")
    if target not in spec.target_ids():
        targets = tuple(sorted(spec.targets + ((target, f"UAV {target}"),)))
        spec = replace(spec, targets=targets, next_target=max(spec.next_target, target + 1))
    return spec, target


def _drop_unused_targets(spec: Spec) -> Spec:
    used = {t.target for t in spec.trackers}
    return replace(spec, targets=tuple((k, n) for k, n in spec.targets if k in used),
                   auto_edits=tuple((k, e) for k, e in spec.auto_edits if k in used))


def add_seed(spec: Spec, sensor: Sensor, *, t_us: int, x: float, y: float, target: int | None = None,
             back: bool = False, vx: float | None = None, vy: float | None = None) -> tuple[Spec, int, int]:
    """Seeds a tracker at ``(t_us, x, y)`` for UAV ``target`` (None: a new UAV), optionally with an initial
    velocity ``(vx, vy)`` px/s. Returns (spec, t_aff, id)."""
    t_us = int(t_us)
    sensor.check_point(t_us, float(x), float(y))
    spec, target = _with_target(spec, target)
    tid = spec.next_tracker
    trk = TrackerSeed(tid, target, t_us, float(x), float(y), None, sensor.t_start_us if back else None,
                      vx=None if vx is None else float(vx), vy=None if vy is None else float(vy))
    spec = replace(spec, trackers=spec.trackers + (trk,), next_tracker=tid + 1)
    return spec, t_us, tid


def delete_tracker(spec: Spec, tracker_id: int) -> tuple[Spec, int]:
    """Removes a tracker entirely."""
    trk = spec.tracker(tracker_id)
    spec = replace(spec, trackers=tuple(t for t in spec.trackers if t.id != tracker_id))
    return _drop_unused_targets(spec), trk.t_us


def delete_from(spec: Spec, sensor: Sensor, tracker_id: int, t_us: int) -> tuple[Spec, int]:
    """Ends a tracker at ``t_us`` (its events from then on are no longer labelled).

    A cut at or before the seed removes the tracker entirely (its backward part too).
    """
    t_us = int(t_us)
    sensor.check_time(t_us)
    trk = spec.tracker(tracker_id)
    if t_us <= trk.t_us:
        return delete_tracker(spec, tracker_id)
    if trk.end_us is not None and trk.end_us <= t_us:
        raise EsuavError(f"tracker {tracker_id} already ends at {trk.end_us / 1e3:.3f} ms")
    return _replace_tracker(spec, replace(trk, end_us=t_us)), t_us


def reseed(spec: Spec, sensor: Sensor, tracker_id: int, *, t_us: int, x: float, y: float) -> tuple[Spec, int, int]:
    """Ends tracker ``tracker_id`` at ``t_us`` and starts a new one of the same UAV at ``(t_us, x, y)``."""
    sensor.check_point(int(t_us), float(x), float(y))
    trk = spec.tracker(tracker_id)
    if int(t_us) > trk.t_us:
        spec, t_aff = delete_from(spec, sensor, tracker_id, t_us)
    else:
        spec, t_aff = delete_tracker(spec, tracker_id)
    spec, t_aff2, new_id = add_seed(spec, sensor, t_us=t_us, x=x, y=y, target=trk.target)
    return spec, min(t_aff, t_aff2), new_id


def move_tracker(spec: Spec, tracker_id: int, target: int | None) -> tuple[Spec, int]:
    """Moves a tracker to UAV ``target`` (None: a new UAV)."""
    trk = spec.tracker(tracker_id)
    spec, target = _with_target(spec, target)
    if target == trk.target:
        raise EsuavError(f"tracker {tracker_id} already belongs to UAV {target}")
    spec = _drop_unused_targets(_replace_tracker(spec, replace(trk, target=target)))
    return spec, _start(trk)


def merge_targets(spec: Spec, keep: int, other: int) -> tuple[Spec, int]:
    """Moves every tracker of UAV ``other`` into UAV ``keep``."""
    keep, other = int(keep), int(other)
    if keep == other:
        raise EsuavError("choose two different UAVs to merge")
    for k in (keep, other):
        if k not in spec.target_ids():
            raise EsuavError(f"there is no UAV {k}")
    moved = spec.trackers_of(other)
    trackers = tuple(replace(t, target=keep) if t.target == other else t for t in spec.trackers)
    spec = _drop_unused_targets(replace(spec, trackers=trackers))
    return spec, min((_start(t) for t in moved), default=NO_TIME)


def propagate_back(spec: Spec, sensor: Sensor, tracker_id: int, start_us: int) -> tuple[Spec, int]:
    """Lets a tracker also run backward from its seed down to ``start_us``."""
    sensor.check_time(int(start_us))
    trk = spec.tracker(tracker_id)
    start_us = min(int(start_us), trk.t_us)
    return _replace_tracker(spec, replace(trk, start_us=start_us)), start_us


def rename_target(spec: Spec, target: int, name: str) -> tuple[Spec, int]:
    name = " ".join(str(name).split())[:60]
    if target not in spec.target_ids() or not name:
        raise EsuavError(f"cannot rename UAV {target} to {name!r}")
    return replace(spec, targets=tuple((k, name if k == target else n) for k, n in spec.targets)), NO_TIME


def end_auto_blob(spec: Spec, target: int, *, direction: int, spawn_us: int, end_us: int) -> tuple[Spec, int]:
    """Ends the automatic blob UAV ``target`` spawns at ``spawn_us`` in the run of ``direction`` at ``end_us``
    (``== spawn_us``: deletes it); replaces an earlier edit of that blob (:mod:`tracker.uav.edits`)."""
    from tracker.uav.edits import parse_auto_edits

    target = int(target)
    if target not in spec.target_ids():
        raise EsuavError(f"there is no UAV {target}")
    (e,) = parse_auto_edits([{"spawn_us": int(spawn_us), "end_us": int(end_us), "direction": int(direction)}],
                            where="automatic blob edit")
    rest = tuple((t, x) for t, x in spec.auto_edits if not (t == target and (x.direction, x.spawn_us) ==
                                                              (e.direction, e.spawn_us)))
    return replace(spec, auto_edits=tuple(sorted(rest + ((target, e),)))), e.spawn_us


def restore_auto_blob(spec: Spec, target: int, *, direction: int, spawn_us: int) -> tuple[Spec, int]:
    """Removes the edit of that automatic blob (it lives again by the UAV's rules)."""
    key = (int(target), int(direction), int(spawn_us))
    rest = tuple((t, x) for t, x in spec.auto_edits if (t, x.direction, x.spawn_us) != key)
    if len(rest) == len(spec.auto_edits):
        raise EsuavError(f"UAV {target} has no edit of the automatic blob spawned at {spawn_us} us")
    return replace(spec, auto_edits=rest), int(spawn_us)


def _replace_tracker(spec: Spec, new: TrackerSeed) -> Spec:
    return replace(spec, trackers=tuple(new if t.id == new.id else t for t in spec.trackers))


def _start(trk: TrackerSeed) -> int:
    return trk.t_us if trk.start_us is None else trk.start_us


@dataclass
class UndoLog:
    """Undo / redo as a log of (description, spec before, spec after); bounded to ``limit`` entries."""

    limit: int = 500
    done: list[tuple[str, Spec, Spec]] = field(default_factory=list)
    undone: list[tuple[str, Spec, Spec]] = field(default_factory=list)

    def record(self, what: str, before: Spec, after: Spec) -> None:
        self.done.append((what, before, after))
        del self.done[:-self.limit]
        self.undone.clear()

    def undo(self) -> tuple[str, Spec, Spec]:
        if not self.done:
            raise EsuavError("nothing to undo")
        entry = self.done.pop()
        self.undone.append(entry)
        return entry

    def redo(self) -> tuple[str, Spec, Spec]:
        if not self.undone:
            raise EsuavError("nothing to redo")
        entry = self.undone.pop()
        self.done.append(entry)
        return entry


def affected_between(a: Spec, b: Spec) -> int:
    """Earliest time (us) at which the trackers of ``a`` and ``b`` differ (for undo / redo)."""
    ta = {t.id: t for t in a.trackers}
    tb = {t.id: t for t in b.trackers}
    t_aff = NO_TIME
    for tid in set(ta) | set(tb):
        x, y = ta.get(tid), tb.get(tid)
        if x == y:
            continue
        cands = []
        for s in (x, y):
            if s is None:
                continue
            cands.append(_start(s))
        if x is not None and y is not None and replace(x, end_us=None) == replace(y, end_us=None):
            # only the end moved: the state before the earlier end is unchanged
            ends = [e for e in (x.end_us, y.end_us) if e is not None]
            cands = [min(ends)] if ends else cands
        t_aff = min([t_aff] + cands)
    return t_aff
