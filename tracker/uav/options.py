"""Per-UAV options of the UAV layer, as stored in a project's optional ``"uavs"`` list (docs/dev/tracker_api.md)::

    "uavs": [{"target": 1, "enabled": true, "max_coast_us": 400000, ...}]

Every field is optional; a missing one takes the default below. :meth:`UavOptions.from_dict` validates a
project entry and raises :class:`dataset.errors.EsuavError` naming the field; :meth:`UavOptions.to_array` packs
the options into the ``float64`` row the kernels read (layout: the ``J_*`` constants).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from dataset.errors import EsuavError

J_ENABLED = 0
J_MAX_COAST_US = 1
J_GATE_PX = 2
J_GATE_GROWTH = 3
J_GATE_SPEED = 4
J_GATE_MAX_PX = 5
J_WINDOW_US = 6
J_CLUSTER_PX = 7
J_MIN_EVENTS = 8
J_MIN_PIXELS = 9
J_MAX_BLOBS = 10
J_FRAGMENT_PX = 11
J_AUTO_INACTIVE_US = 12
J_CLEARANCE_PX = 13
J_DENSITY_FACTOR = 14
J_FRAGMENT_VEL = 15
J_STALE_US = 16
J_SEARCH_SPEED = 17
J_COHESION_PX = 18
J_ISO_PX = 19
J_ISO_FACTOR = 20
J_AUTO_MAX_L = 21
J_FRAGMENT_MIN_SPEED = 22
J_REENTRY_US = 23
J_REENTRY_PX = 24
N_UOPT = 25


@dataclass(frozen=True, kw_only=True)
class UavOptions:
    """Options of one UAV (units as named: px, px/s, us).

    Attributes:
        enabled: UAV-level propagation on (False: the UAV's trackers are plain blob trackers).
        stale_us: the UAV has lost its drone (coasts and searches) when none of its blobs took an event for this
            long, us (its blobs live on by their own lifecycle and may take it back).
        max_coast_us: longest time the UAV coasts before it ends, us.
        reentry_us: a UAV whose predicted centre leaves the sensor waits this long at its exit point for the drone
            to come back, us (0: it ends there).
        reentry_px: radius around the exit point that a returning drone is searched and accepted in, px.
        gate_px: radius of the re-acquisition gate at the moment of loss, px; also the radius around the point of
            loss that a dash must be traced back into.
        gate_growth_px_s: growth of the acceptance radius around the predicted centre per second lost, px/s.
        gate_speed_factor: further growth per second lost, in multiples of the UAV's speed (dimensionless).
        search_speed_px_s: growth of the search area per second lost (the fastest dash looked for), px/s.
        gate_max_px: largest gate radius, px.
        window_us: a coherent blob is looked for among the unassociated events of this much recent time, us.
        cluster_px: radius of a coherent blob in motion-compensated coordinates, px.
        min_events: events a coherent blob needs inside ``cluster_px`` within ``window_us``.
        min_pixels: distinct pixels among them (one hot pixel firing many times is no blob).
        max_blobs: most blobs (seeded and automatic) the UAV has alive at once.
        fragment_px: unassociated events within this distance of one of the UAV's blobs can form a sibling
            blob, px.
        fragment_vel_px_s: a sibling must move with the UAV: its fitted velocity within this of the UAV's, px/s.
        fragment_min_speed_px_s: siblings spawn only while the UAV's smoothed speed (:mod:`tracker.uav.motion`)
            is at least this, px/s (a hovering drone's velocity tells its parts from the static clutter around it
            no better than their position).
        auto_inactive_us: an automatic blob with no update for this long ends, us.
        auto_max_l_px: an automatic blob whose larger scale exceeds this ends (a drone part is small; a blob that
            grows is spreading over clutter), px.
        cohesion_px: an automatic blob farther than this from every other blob of its UAV that took an event
            within ``stale_us`` ends (it left the drone), px.
        clearance_px: a spawn needs its centre this far outside the support gate of every other UAV's blob, px.
        density_factor: a coherent blob needs this many times the events that the background density would put
            into its disc over the window.
        isolation_px, isolation_factor: a coherent blob must stand out of its surroundings: the density of window
            events within ``isolation_px`` of its centre must be at least ``isolation_factor`` times their density
            in the ring from ``isolation_px`` to ``2 isolation_px`` (a drone against the sky; not a piece of a
            swaying tree or of a car), px and dimensionless (0: no test).
        auto_edits: ends of automatic blobs set by the person (:mod:`tracker.uav.edits`), not an option of the
            algorithm: the entry's ``auto_edits`` list, validated by :meth:`from_dict`.
    """

    enabled: bool = True
    stale_us: int = 6_000
    max_coast_us: int = 200_000
    reentry_us: int = 3_000_000
    reentry_px: float = 80.0
    gate_px: float = 24.0
    gate_growth_px_s: float = 600.0
    gate_speed_factor: float = 0.5
    search_speed_px_s: float = 20000.0
    gate_max_px: float = 200.0
    window_us: int = 8_000
    cluster_px: float = 5.0
    min_events: int = 8
    min_pixels: int = 5
    max_blobs: int = 6
    fragment_px: float = 16.0
    fragment_vel_px_s: float = 400.0
    fragment_min_speed_px_s: float = 75.0
    auto_inactive_us: int = 20_000
    auto_max_l_px: float = 8.0
    cohesion_px: float = 32.0
    clearance_px: float = 4.0
    density_factor: float = 5.0
    isolation_px: float = 20.0
    isolation_factor: float = 3.0
    auto_edits: tuple = ()  # the project's ends of this UAV's automatic blobs (tracker.uav.edits.AutoEdit)

    # (low, high) bounds of each numeric field; ints must be whole numbers
    _BOUNDS = {
        "max_coast_us": (0, 60_000_000), "gate_px": (1.0, 2000.0), "gate_growth_px_s": (0.0, 1e6),
        "gate_speed_factor": (0.0, 100.0), "gate_max_px": (1.0, 10000.0), "window_us": (500, 1_000_000),
        "cluster_px": (1.0, 100.0), "min_events": (2, 10_000), "min_pixels": (1, 10_000), "max_blobs": (1, 64),
        "fragment_px": (0.0, 1000.0), "fragment_vel_px_s": (0.0, 1e6), "auto_inactive_us": (1000, 10_000_000), "clearance_px": (0.0, 1000.0),
        "density_factor": (0.0, 1e6), "stale_us": (1000, 1_000_000), "search_speed_px_s": (0.0, 1e6),
        "cohesion_px": (1.0, 10000.0), "isolation_px": (1.0, 1000.0), "isolation_factor": (0.0, 1e6),
        "auto_max_l_px": (0.5, 1000.0), "fragment_min_speed_px_s": (0.0, 1e6),
        "reentry_us": (0, 60_000_000), "reentry_px": (1.0, 2000.0),
    }
    _INTS = ("max_coast_us", "reentry_us", "window_us", "min_events", "min_pixels", "max_blobs", "auto_inactive_us",
             "stale_us")

    def __post_init__(self) -> None:
        from tracker.uav.edits import AutoEdit, parse_auto_edits

        if not (isinstance(self.auto_edits, tuple) and all(isinstance(e, AutoEdit) for e in self.auto_edits)):
            object.__setattr__(self, "auto_edits", parse_auto_edits(self.auto_edits))
        if not isinstance(self.enabled, bool):
            raise EsuavError(f"UAV option enabled must be true or false, got {self.enabled!r}")
        for name, (lo, hi) in self._BOUNDS.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise EsuavError(f"UAV option {name} must be a number, got {v!r}")
            if name in self._INTS and not float(v).is_integer():
                raise EsuavError(f"UAV option {name} must be a whole number, got {v!r}")
            if not (math.isfinite(v) and lo <= v <= hi):
                raise EsuavError(f"UAV option {name} must lie in [{lo}, {hi}], got {v!r}")
        if self.gate_max_px < self.gate_px:
            raise EsuavError(f"UAV option gate_max_px ({self.gate_max_px}) is below gate_px ({self.gate_px})")
        if self.min_pixels > self.min_events:
            raise EsuavError(f"UAV option min_pixels ({self.min_pixels}) exceeds min_events ({self.min_events})")

    def to_array(self) -> np.ndarray:
        """The packed ``float64[N_UOPT]`` row (layout: the ``J_*`` constants of this module)."""
        a = np.zeros(N_UOPT, np.float64)
        a[J_ENABLED] = 1.0 if self.enabled else 0.0
        a[J_MAX_COAST_US] = self.max_coast_us
        a[J_GATE_PX] = self.gate_px
        a[J_GATE_GROWTH] = self.gate_growth_px_s
        a[J_GATE_SPEED] = self.gate_speed_factor
        a[J_GATE_MAX_PX] = self.gate_max_px
        a[J_WINDOW_US] = self.window_us
        a[J_CLUSTER_PX] = self.cluster_px
        a[J_MIN_EVENTS] = self.min_events
        a[J_MIN_PIXELS] = self.min_pixels
        a[J_MAX_BLOBS] = self.max_blobs
        a[J_FRAGMENT_PX] = self.fragment_px
        a[J_AUTO_INACTIVE_US] = self.auto_inactive_us
        a[J_CLEARANCE_PX] = self.clearance_px
        a[J_DENSITY_FACTOR] = self.density_factor
        a[J_FRAGMENT_VEL] = self.fragment_vel_px_s
        a[J_STALE_US] = self.stale_us
        a[J_SEARCH_SPEED] = self.search_speed_px_s
        a[J_COHESION_PX] = self.cohesion_px
        a[J_ISO_PX] = self.isolation_px
        a[J_ISO_FACTOR] = self.isolation_factor
        a[J_AUTO_MAX_L] = self.auto_max_l_px
        a[J_FRAGMENT_MIN_SPEED] = self.fragment_min_speed_px_s
        a[J_REENTRY_US] = self.reentry_us
        a[J_REENTRY_PX] = self.reentry_px
        return a

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "uav") -> "UavOptions":
        """Options from a project entry: its keys that name a field here, range-checked; every other key
        (``target``, the attributes ``class`` / ``tags``, other tools' keys) belongs to the entry, is kept in the
        project as it is and is not an option (a project keeps the fields it does not know)."""
        if not isinstance(d, dict):
            raise EsuavError(f"{where} must be an object")
        known = {f.name for f in fields(cls)}
        opts = {k: v for k, v in d.items() if k in known and k not in ENTRY_KEYS}
        if "auto_edits" in opts:
            from tracker.uav.edits import parse_auto_edits

            try:
                opts["auto_edits"] = parse_auto_edits(opts["auto_edits"])
            except EsuavError as e:
                raise EsuavError(f"{where}: {e}") from None
        try:
            return cls(**opts)
        except EsuavError as e:
            raise EsuavError(f"{where}: {e}") from None


ENTRY_KEYS = ("target", "extra", "name", "class", "tags")  # keys of a ``uavs`` entry that are not options


def uav_options_from_project(entries, targets) -> dict[int, UavOptions]:
    """Validates a project's ``"uavs"`` list against the targets that have seeds; returns ``{target: options}``
    (targets without an entry get the defaults).

    Raises:
        EsuavError: not a list, an entry without a valid ``target``, a duplicate, a target with no seed, or an
            option out of range (the message names the entry and the field).
    """
    targets = set(int(t) for t in targets)
    out = {t: UavOptions() for t in targets}
    if entries is None:
        return out
    if not isinstance(entries, list):
        raise EsuavError("'uavs' must be a list")
    seen: set[int] = set()
    for k, e in enumerate(entries):
        where = f"uavs[{k}]"
        if not isinstance(e, dict):
            raise EsuavError(f"{where} is not an object")
        tg = e.get("target")
        if isinstance(tg, bool) or not isinstance(tg, int) or tg < 1:
            raise EsuavError(f"{where}.target must be an integer >= 1, got {tg!r}")
        if tg in seen:
            raise EsuavError(f"{where}: duplicate entry for UAV {tg}")
        seen.add(tg)
        if tg not in targets:
            raise EsuavError(f"{where}: UAV {tg} has no seed (no tracker with target {tg})")
        out[tg] = UavOptions.from_dict(e, where=f"{where} (UAV {tg})")
    return out
