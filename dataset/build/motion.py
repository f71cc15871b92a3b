"""Motion types of a sequence's UAVs, derived from a ground-truth track table when no one wrote them down.

Used only when neither ``meta.json`` nor the event file's attributes list the motion types. Input: the
``gt_drones`` table (``t_us, target, cx, cy, x0, y0, x1, y1``, one row per drone per ms, as synthetic scenes
write it) or any table with those columns. Per target, the centre is averaged in ``bin_us`` bins (20 ms) and
the velocity ``v_k`` (px/s) is the difference of consecutive bin centres over their time step:

* ``hovering``: a run of bins with ``|v| < hover_speed`` (10 px/s) lasting at least ``hover_us`` (200 ms);
* ``abrupt turn``: the heading changes by more than ``turn_deg`` (60 deg) between the mean velocities of the
  ``turn_us`` (60 ms) before and after a bin, both faster than ``move_speed`` (20 px/s);
* ``entry/exit``: the drone's box touches the sensor border (it enters or leaves the field of view);
* ``linear flight``: moving faster than ``move_speed`` for at least ``hover_us`` with no abrupt turn;
* ``composite``: one drone shows at least two of hovering, abrupt turn and entry/exit.
"""

from __future__ import annotations

import numpy as np

MOTION_TYPES = ("hovering", "abrupt turn", "entry/exit", "linear flight", "composite")


def motion_from_table(table: dict, *, width: int, height: int, bin_us: int = 20_000, hover_speed: float = 10.0,
                      move_speed: float = 20.0, hover_us: int = 200_000, turn_deg: float = 60.0,
                      turn_us: int = 60_000) -> list[str]:
    """Motion types (in :data:`MOTION_TYPES` order) of the drones of one track table."""
    need = ("t_us", "target", "cx", "cy")
    if not all(k in table for k in need) or len(table["t_us"]) == 0:
        return []
    t = np.asarray(table["t_us"], np.int64)
    tg = np.asarray(table["target"], np.int64)
    cx, cy = np.asarray(table["cx"], float), np.asarray(table["cy"], float)
    has_box = all(k in table for k in ("x0", "y0", "x1", "y1"))
    found: set[str] = set()
    for k in np.unique(tg[tg > 0]):
        m = tg == k
        kinds = set()
        if has_box:
            x0, y0 = np.asarray(table["x0"])[m], np.asarray(table["y0"])[m]
            x1, y1 = np.asarray(table["x1"])[m], np.asarray(table["y1"])[m]
            if np.any((x0 <= 0) | (y0 <= 0) | (x1 >= width - 1) | (y1 >= height - 1)):
                kinds.add("entry/exit")
        b = (t[m] - t[m].min()) // bin_us
        ub, inv = np.unique(b, return_inverse=True)
        n = np.bincount(inv)
        bx, by = np.bincount(inv, cx[m]) / n, np.bincount(inv, cy[m]) / n
        if ub.size >= 2:
            dt = np.diff(ub) * bin_us / 1e6
            vx, vy = np.diff(bx) / dt, np.diff(by) / dt
            contiguous = np.diff(ub) == 1
            speed = np.hypot(vx, vy)
            need_bins = max(1, int(round(hover_us / bin_us)))
            if _longest_run((speed < hover_speed) & contiguous) >= need_bins:
                kinds.add("hovering")
            w = max(1, int(round(turn_us / bin_us)))
            for i in range(w, speed.size - w + 1):
                a = np.array([vx[i - w:i].mean(), vy[i - w:i].mean()])
                c = np.array([vx[i:i + w].mean(), vy[i:i + w].mean()])
                na, nc = np.hypot(*a), np.hypot(*c)
                if na > move_speed and nc > move_speed and contiguous[i - w:i + w].all():
                    ang = np.degrees(np.arccos(np.clip(a @ c / (na * nc), -1.0, 1.0)))
                    if ang > turn_deg:
                        kinds.add("abrupt turn")
                        break
            if "abrupt turn" not in kinds and _longest_run((speed > move_speed) & contiguous) >= need_bins:
                kinds.add("linear flight")
        if len(kinds & {"hovering", "abrupt turn", "entry/exit"}) >= 2:
            kinds.add("composite")
        found |= kinds
    return [m for m in MOTION_TYPES if m in found]


def _longest_run(mask: np.ndarray) -> int:
    best = cur = 0
    for v in mask.tolist():
        cur = cur + 1 if v else 0
        best = max(best, cur)
    return best
