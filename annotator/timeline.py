"""The timeline: one lane per UAV (and one per tracker inside it) over the whole recording, from the model.

A tracker's lane shows its alive spans (bars in the UAV's colour), its seed (a white tick), its end (a grey
tick) and each loss (a red tick, with the reason: ``lost``, ``out_of_frame``; see
:func:`tracker.review.end_reason`). The UAV's lane is the union of its trackers' spans. Review problems are
drawn as yellow ticks on the UAV lane, the view time as a vertical line. Plain Python and NumPy / OpenCV; the
web app shows the image and calls the jump functions (:func:`tracker_start`, :func:`tracker_end`,
:func:`next_seed`, :func:`next_uav_event`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.review import ReviewInput, end_reason, is_auto, spans

from annotator.render import uav_colour

LANE_PX = 12
LABEL_PX = 64
BG = (30, 30, 36)
PROPOSAL_RGB = (200, 200, 200)


@dataclass
class Lane:
    """One row of the timeline: a UAV (``tracker`` None) or one of its trackers; times us."""

    uav: int
    tracker: int | None
    spans: list[tuple[int, int]] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    ends: list[tuple[int, str]] = field(default_factory=list)  # (t_us, "ended" | "lost" | "out_of_frame")


def lanes(inp: ReviewInput) -> list[Lane]:
    """The lanes, UAVs in id order, each followed by its trackers in id order."""
    info = {k.id: k for k in inp.trackers}
    by_trk: dict[int, Lane] = {k.id: Lane(k.target, k.id, seeds=[k.t_us]) for k in inp.trackers}
    for sp in spans(inp):
        ln = by_trk.get(sp.tracker)
        if ln is None:
            continue
        ln.spans.append((sp.t0, sp.t1))
        why = end_reason(inp, sp, info[sp.tracker])
        if why != "not-propagated":
            ln.ends.append((sp.t1, why))
    for k in inp.trackers:  # an end the replay has not reached (or a tracker that never started) still shows
        ln = by_trk[k.id]
        if k.end_us is not None and not any(w == "ended" for _, w in ln.ends):
            ln.ends.append((k.end_us, "ended"))
    auto: dict[int, list[tuple[int, int]]] = {}  # the UAV layer's automatic blobs count for their UAV's lane
    for sp in spans(inp, auto=True):
        if is_auto(sp.tracker):
            auto.setdefault(sp.target, []).append((sp.t0, sp.t1))
    out = []
    for uav in sorted({k.target for k in inp.trackers}):
        trk = [by_trk[k.id] for k in sorted(inp.trackers, key=lambda k: k.id) if k.target == uav]
        u = Lane(uav, None, _union([s for ln in trk for s in ln.spans] + auto.get(uav, [])),
                 sorted(t for ln in trk for t in ln.seeds),
                 sorted(e for ln in trk for e in ln.ends))
        out.append(u)
        out.extend(trk)
    return out


def _union(ss: list[tuple[int, int]], gap_us: int = 2_000) -> list[tuple[int, int]]:
    out: list[list[int]] = []
    for a, b in sorted(ss):
        if out and a <= out[-1][1] + gap_us:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def draw(ls: list[Lane], *, t0_us: int, t1_us: int, width: int = 560, cursor_us: int | None = None,
         problems=(), selected: int | None = None, proposals=()) -> np.ndarray:
    """The timeline image (RGB uint8, ``width`` px wide, one ``LANE_PX`` row per lane plus an axis).

    ``proposals`` (:class:`annotator.proposals.Proposal`, the ones not rejected) get a lane each below the UAVs:
    their spans in grey while open, in the colour of the UAV they seeded once accepted."""
    import cv2

    n = max(1, len(ls) + len(proposals))
    h = n * LANE_PX + 14
    img = np.empty((h, width, 3), np.uint8)
    img[...] = BG
    span = max(1, t1_us - t0_us)
    plot_w = width - LABEL_PX - 4

    def u(t):
        return int(LABEL_PX + round((min(max(t, t0_us), t1_us) - t0_us) / span * (plot_w - 1)))

    row_of_uav = {}
    for i, ln in enumerate(ls):
        y0 = i * LANE_PX
        col = uav_colour(ln.uav)
        if ln.tracker is None:
            row_of_uav[ln.uav] = i
            img[y0:y0 + LANE_PX, :LABEL_PX] = (48, 48, 56)
            text = f"UAV {ln.uav}"
        else:
            text = f"  trk {ln.tracker}"
        if ln.tracker is not None and ln.tracker == selected:
            img[y0:y0 + LANE_PX] = (60, 60, 72)
        cv2.putText(img, text, (2, y0 + LANE_PX - 3), cv2.FONT_HERSHEY_PLAIN, 0.8, col, 1, cv2.LINE_AA)
        bar = (y0 + 3, y0 + LANE_PX - 3) if ln.tracker is not None else (y0 + 2, y0 + LANE_PX - 2)
        for a, b in ln.spans:
            img[bar[0]:bar[1], u(a):max(u(a) + 1, u(b))] = col
        for t in ln.seeds:
            img[y0:y0 + LANE_PX, u(t)] = (255, 255, 255)
        for t, why in ln.ends:
            img[y0:y0 + LANE_PX, u(t)] = (150, 150, 150) if why == "ended" else (255, 40, 40)
    for k, pr in enumerate(proposals):
        y0 = (len(ls) + k) * LANE_PX
        col = PROPOSAL_RGB if pr.uav is None else uav_colour(pr.uav)
        cv2.putText(img, f"prop {pr.id}", (2, y0 + LANE_PX - 3), cv2.FONT_HERSHEY_PLAIN, 0.8, col, 1, cv2.LINE_AA)
        for a, b in pr.spans():
            img[y0 + 4:y0 + LANE_PX - 4, u(a):max(u(a) + 1, u(b))] = col
    for p in problems:
        i = row_of_uav.get(p.target)
        if i is not None:
            x = u(p.t_us)
            img[i * LANE_PX:i * LANE_PX + 4, max(0, x - 1):x + 2] = (255, 230, 0)
    # axis: ticks every second (or every 10 / 60 s on long recordings)
    step = next(s for s in (1e6, 5e6, 10e6, 60e6, 600e6, 3600e6) if span / s <= 12)
    y_ax = n * LANE_PX
    img[y_ax, LABEL_PX:LABEL_PX + plot_w] = (90, 90, 90)
    k = 0
    while k * step <= span:
        x = u(t0_us + k * step)
        img[y_ax:y_ax + 3, x] = (140, 140, 140)
        lab = f"{k * step / 1e6:g}s"
        cv2.putText(img, lab, (min(x + 1, width - 20), y_ax + 12), cv2.FONT_HERSHEY_PLAIN, 0.7, (140, 140, 140), 1)
        k += 1
    if cursor_us is not None:
        img[:y_ax, u(cursor_us)] = (0, 200, 255)
    return img


# -- the strip under the sensor image: a clickable timeline in the 3D scene ----------------------------------
STRIP_FRAC = 0.034  # strip height as a share of the sensor height: it fits in the start camera's bottom margin
STRIP_GAP_FRAC = 0.004  # gap between the sensor image and the strip, share of the sensor height


def strip_geometry(width: int, height: int) -> tuple[float, float, float]:
    """Where the strip lies on the image plane (world units = sensor px): ``(y_top, y_bottom, width)``; it
    spans ``x`` in ``[0, width]`` right under the sensor image (``y`` in ``[0, height]``)."""
    top = height * (1.0 + STRIP_GAP_FRAC)
    return top, top + height * STRIP_FRAC, float(width)


def strip(ls: list[Lane], *, t0_us: int, t1_us: int, width: int = 1280, height: int = 24,
          cursor_us: int | None = None, window_us: int = 0, problems=()) -> np.ndarray:
    """The strip image (RGB uint8, ``height x width``): one row per UAV over the whole recording (its alive
    spans in its colour, losses red), open problems as yellow ticks at the top, the view window in cyan.
    Column ``c`` shows the time :func:`strip_time` gives for ``x = (c + 0.5) / width`` of the strip."""
    img = np.empty((height, width, 3), np.uint8)
    img[...] = BG
    uavs = [ln for ln in ls if ln.tracker is None]
    span = max(1, t1_us - t0_us)

    def col(t):
        return int(min(width - 1, max(0, (t - t0_us) * width // span)))

    top = 4
    row_h = max(1, (height - top - 1) // max(1, len(uavs)))
    for i, ln in enumerate(uavs):
        y0 = top + i * row_h
        rgb = uav_colour(ln.uav)
        for a, b in ln.spans:
            img[y0:y0 + max(1, row_h - 1), col(a):max(col(a) + 1, col(b))] = rgb
        for t, why in ln.ends:
            if why != "ended":
                img[y0:y0 + row_h, col(t)] = (255, 40, 40)
    for p in problems:
        c = col(p.t_us)
        img[:top, max(0, c - 1):c + 2] = (255, 230, 0)
    if cursor_us is not None:
        a, b = col(cursor_us), col(cursor_us + max(0, window_us))
        img[:, a:max(a + 1, b + 1)] = (0, 200, 255)
    img[-1, :] = (90, 90, 90)
    return img


def strip_time(u: float, *, width: float, t0_us: int, t1_us: int) -> int:
    """The time (us) at ``x = u`` on the strip (world units, ``[0, width]``; clamped to the recording)."""
    f = min(max(float(u) / max(float(width), 1e-9), 0.0), 1.0)
    return int(round(t0_us + f * (t1_us - t0_us)))


# -- jumps ----------------------------------------------------------------------------------------------------
def _lane(ls: list[Lane], tracker: int) -> Lane | None:
    return next((ln for ln in ls if ln.tracker == tracker), None)


def tracker_start(ls: list[Lane], tracker: int) -> int | None:
    """The first alive time of a tracker (its seed when it has not run yet), us."""
    ln = _lane(ls, tracker)
    if ln is None:
        return None
    return ln.spans[0][0] if ln.spans else (ln.seeds[0] if ln.seeds else None)


def tracker_end(ls: list[Lane], tracker: int) -> tuple[int, str] | None:
    """Where a tracker stops: its first loss or end ``(t_us, reason)``; None when it runs to the end."""
    ln = _lane(ls, tracker)
    if ln is None or not ln.ends:
        return None
    return min(ln.ends)


def next_seed(ls: list[Lane], t_us: int, direction: int = 1) -> int | None:
    """The next (``+1``) or previous (``-1``) seed time of any tracker after / before ``t_us``."""
    seeds = sorted({t for ln in ls if ln.tracker is not None for t in ln.seeds})
    return _next(seeds, t_us, direction)


def next_uav_event(ls: list[Lane], uav: int, t_us: int, direction: int = 1) -> int | None:
    """The next / previous mark on a UAV's lane (a seed, a span start, an end or a loss) after / before ``t_us``."""
    ln = next((x for x in ls if x.tracker is None and x.uav == uav), None)
    if ln is None:
        return None
    ts = sorted(set(ln.seeds) | {a for a, _ in ln.spans} | {b for _, b in ln.spans} | {t for t, _ in ln.ends})
    return _next(ts, t_us, direction)


def _next(ts: list[int], t_us: int, direction: int) -> int | None:
    if direction > 0:
        after = [t for t in ts if t > t_us + 1_000]
        return after[0] if after else None
    before = [t for t in ts if t < t_us - 1_000]
    return before[-1] if before else None
