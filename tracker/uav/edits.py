"""Ends of automatic blobs set by the person: the ``auto_edits`` list of a project's ``uavs`` entry.

An automatic blob (a re-acquisition or a fragment sibling, :mod:`tracker.uav.spawn`) is not stored in the project:
a replay of the seeds spawns it again, identically. It is named by what a replay determines: its UAV (the
``uavs`` entry it is listed in), the direction of the run that spawned it and the UAV tick it was spawned at
(real time, us). The layer spawns at most one blob per UAV per tick (:mod:`tracker.uav.reacquire`,
:mod:`tracker.uav.fragments`), so that names one blob::

    "uavs": [{"target": 1, "auto_edits": [{"spawn_us": 1204000, "end_us": 1260000},
                                          {"spawn_us": 2000000, "end_us": 2000000, "direction": -1}]}]

``end_us`` (us, exclusive) ends that blob there; ``end_us == spawn_us`` deletes it: it takes no event (they are
free for the other blobs and the UAV's search) and leaves no trajectory sample. The UAV itself goes on by its
rules and may spawn another blob later, under another name. An edit whose tick spawns nothing in a replay does
nothing. ``direction`` is ``1`` (forward, the default) or ``-1`` (the backward pass of trackers with
``start_us``); forward ``end_us >= spawn_us``, backward ``end_us <= spawn_us`` (it runs towards earlier times).
``spawn_us`` is a whole multiple of :data:`tracker.uav.state.UAV_TICK_US` (the ticks are at those times in
either direction).

The kernel reads the edits of its direction in processing time (``UavState.edit_t`` / ``edit_end``,
:func:`tracker.uav.spawn.auto_end`).
"""

from __future__ import annotations

from dataclasses import dataclass

from dataset.errors import EsuavError
from tracker.state import TICK_US
from tracker.uav.state import UAV_TICK_US

TIME_LIMIT_US = 1 << 53
EDIT_KEYS = ("spawn_us", "end_us", "direction")


@dataclass(frozen=True, order=True)
class AutoEdit:
    """The end ``end_us`` (us, exclusive) of the automatic blob its UAV spawns at ``spawn_us`` (us) in the run of
    ``direction`` (+1 / -1); ``end_us == spawn_us``: deleted."""

    direction: int
    spawn_us: int
    end_us: int

    @property
    def deleted(self) -> bool:
        return self.end_us == self.spawn_us

    def to_json(self) -> dict:
        d = {"spawn_us": self.spawn_us, "end_us": self.end_us}
        if self.direction != 1:
            d["direction"] = self.direction
        return d


def _int(v, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer():
        raise EsuavError(f"{what} must be an integer, got {v!r}"[:120])
    if abs(v) > TIME_LIMIT_US:
        raise EsuavError(f"{what} must lie in [-{TIME_LIMIT_US}, {TIME_LIMIT_US}], got {v!r}")
    return int(v)


def parse_auto_edits(v, *, where: str = "auto_edits") -> tuple[AutoEdit, ...]:
    """The edits of a ``uavs`` entry's ``auto_edits`` value (None: none), sorted; raises
    :class:`dataset.errors.EsuavError` naming the item and the field for a bad value (module docstring)."""
    if v is None:
        return ()
    if not isinstance(v, (list, tuple)):
        raise EsuavError(f"{where} must be a list, got {v!r}"[:120])
    out: dict[tuple[int, int], AutoEdit] = {}
    for k, e in enumerate(v):
        w = f"{where}[{k}]"
        if isinstance(e, AutoEdit):
            e = {"spawn_us": e.spawn_us, "end_us": e.end_us, "direction": e.direction}
        if not isinstance(e, dict):
            raise EsuavError(f"{w} must be an object, got {e!r}"[:120])
        for key in ("spawn_us", "end_us"):
            if key not in e:
                raise EsuavError(f"{w}.{key} is missing (an edit needs spawn_us and end_us)")
        unknown = sorted(set(e) - set(EDIT_KEYS))
        if unknown:
            raise EsuavError(f"{w}: unknown key {unknown[0]!r} (an edit has {', '.join(EDIT_KEYS)})")
        d = e.get("direction", 1)
        if isinstance(d, bool) or d not in (1, -1):
            raise EsuavError(f"{w}.direction must be 1 or -1, got {d!r}"[:120])
        s = _int(e["spawn_us"], f"{w}.spawn_us")
        end = _int(e["end_us"], f"{w}.end_us")
        if s % UAV_TICK_US:
            raise EsuavError(f"{w}.spawn_us {s} is not a UAV tick (a multiple of {UAV_TICK_US} us)")
        if d * (end - s) < 0:
            raise EsuavError(f"{w}.end_us {end} is {'before' if d == 1 else 'after'} its spawn_us {s}")
        if (d, s) in out:
            raise EsuavError(f"{w}: a second edit of the blob spawned at {s} us")
        out[(int(d), s)] = AutoEdit(int(d), s, end)
    return tuple(sorted(out.values()))


def auto_direction(blob_id: int) -> int:
    """The direction (+1 / -1) of the run that spawned automatic blob ``blob_id`` (:func:`tracker.uav.state.auto_id`)."""
    from tracker.uav.state import AUTO_BACKWARD, AUTO_ID_BASE

    return -1 if (int(blob_id) - AUTO_ID_BASE) & AUTO_BACKWARD else 1


def spawn_us_of(first_sample_us: int, direction: int) -> int:
    """The spawn tick (real time, us) of an automatic blob from its first trajectory sample: the layer spawns at a
    UAV tick right after the millisecond sample of that time (:mod:`tracker.uav.propagate`), so a blob's first
    sample is one millisecond later in processing time."""
    return int(first_sample_us) - int(direction) * TICK_US


def edits_in_processing_time(edits, direction: int) -> list[tuple[int, int]]:
    """``(tau_spawn, tau_end)`` of the edits of one direction (``tau = direction * t_us``), sorted."""
    d = int(direction)
    return sorted((d * e.spawn_us, d * e.end_us) for e in edits if e.direction == d)
