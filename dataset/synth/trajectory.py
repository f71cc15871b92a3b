"""Motion plans: piecewise-constant-velocity paths (drones, pedestrians) and contrast drop-outs.

A plan is a list of segments ``k`` starting at ``t0[k]`` (s) from ``(x0[k], y0[k])`` (px) with velocity
``(vx[k], vy[k])`` (px/s); the path is continuous and

    p(t) = p0[k] + v[k] (t - t0[k]),    t0[k] <= t < t0[k+1].

The velocity jumps between segments: that is the abrupt turn, the stop into a hover and the start out of it.
A drone plan strings together flights to random waypoints (mostly in the sky), hovers, exits through a border
(a waypoint outside the view), waits outside and re-enters.

Contrast drop-outs (the paper's intermittent response: the drone's contrast against the sky fades, e.g. lit
from the side or against haze) are intervals where the drone's opacity falls to a depth ``d`` with linear ramps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plan:
    """Piecewise-linear path; arrays of segment starts (s), start points (px) and velocities (px/s)."""

    t0: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    vx: np.ndarray
    vy: np.ndarray

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position and velocity at times ``t`` (s)."""
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        dt = t - self.t0[k]
        return self.x0[k] + self.vx[k] * dt, self.y0[k] + self.vy[k] * dt, self.vx[k], self.vy[k]

    def distance(self, t: np.ndarray) -> np.ndarray:
        """Path length travelled since t = 0 (px)."""
        speed = np.hypot(self.vx, self.vy)
        seg_len = np.diff(self.t0, append=self.t0[-1]) * speed
        cum = np.concatenate(([0.0], np.cumsum(seg_len)[:-1]))
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        return cum[k] + speed[k] * (t - self.t0[k])


class _Builder:
    def __init__(self, t: float, x: float, y: float) -> None:
        self.t, self.x, self.y = t, x, y
        self.rows: list[tuple[float, float, float, float, float]] = []

    def go(self, x: float, y: float, speed: float) -> None:
        d = float(np.hypot(x - self.x, y - self.y))
        dur = max(d / max(speed, 1e-6), 0.02)
        self.rows.append((self.t, self.x, self.y, (x - self.x) / dur, (y - self.y) / dur))
        self.t, self.x, self.y = self.t + dur, x, y

    def stay(self, dur: float) -> None:
        self.rows.append((self.t, self.x, self.y, 0.0, 0.0))
        self.t += dur

    def plan(self) -> Plan:
        self.stay(1e6)  # rest forever after the last segment
        a = np.array(self.rows, np.float64)
        return Plan(*(np.ascontiguousarray(a[:, i]) for i in range(5)))


def drone_plan(rng: np.random.Generator, *, duration_s: float, width: int, height: int, horizon: float,
               span: float, speed: tuple[float, float] = (40.0, 260.0),
               dash_rng: np.random.Generator | None = None, dash_prob: float = 0.0,
               dash_speed: tuple[float, float] = (2000.0, 20000.0)) -> Plan:
    """A drone's flight: waypoint flights, hovers, abrupt turns, exits and re-entries.

    Args:
        duration_s: scene length, s (the plan covers it).
        width, height: view, px; horizon: y of the horizon, px (most waypoints are above it).
        span: drone size, px (how far outside the view counts as gone).
        speed: flight speed range, px/s.
        dash_rng, dash_prob, dash_speed: with a generator, each flight to a waypoint inside the view is, with
            probability ``dash_prob``, a dash at a speed drawn log-uniformly from ``dash_speed`` (px/s). The dash
            draws come from their own generator, so the waypoints and every other draw stay those of the same
            plan without dashes (only the timing after a dash moves).
    """
    W, H = float(width), float(height)
    out = span + 4.0

    def inside() -> tuple[float, float]:
        if rng.random() < 0.15:  # low pass in front of the skyline: contrast drops
            return rng.uniform(0.05 * W, 0.95 * W), rng.uniform(horizon - 0.12 * H, horizon + 0.02 * H)
        return rng.uniform(0.05 * W, 0.95 * W), rng.uniform(0.06 * H, horizon - 0.04 * H)

    def outside() -> tuple[float, float]:
        side = rng.choice(3)  # left, right, top (not through the ground)
        if side == 0:
            return -out, rng.uniform(0.05 * H, horizon)
        if side == 1:
            return W + out, rng.uniform(0.05 * H, horizon)
        return rng.uniform(0.05 * W, 0.95 * W), -out

    if rng.random() < 0.4:  # enters the view
        x, y = outside()
        b = _Builder(0.0, x, y)
        tx, ty = inside()
        b.go(tx, ty, rng.uniform(*speed))
    else:
        x, y = inside()
        b = _Builder(0.0, x, y)
    gone = False
    while b.t < duration_s + 1.0:
        if gone:
            b.stay(rng.uniform(0.3, 2.0))
            b.go(*inside(), rng.uniform(*speed))
            gone = False
            continue
        r = rng.random()
        if r < 0.30:
            b.stay(rng.uniform(0.4, 2.5))
        elif r < 0.40:
            b.go(*outside(), rng.uniform(*speed))
            gone = True
        else:
            tx, ty = inside()
            v = rng.uniform(*speed)
            if dash_rng is not None and dash_rng.random() < dash_prob:
                v = float(np.exp(dash_rng.uniform(np.log(dash_speed[0]), np.log(dash_speed[1]))))
            b.go(tx, ty, v)
    return b.plan()


def walker_plan(rng: np.random.Generator, *, duration_s: float, width: int, y: float,
                speed: tuple[float, float] = (20.0, 60.0)) -> Plan:
    """A pedestrian on the sidewalk: walks, stops, turns round; may walk out of and back into view."""
    W = float(width)
    b = _Builder(0.0, rng.uniform(-30.0, W + 30.0), y)
    while b.t < duration_s + 1.0:
        if rng.random() < 0.2:
            b.stay(rng.uniform(0.5, 3.0))
            continue
        d = rng.uniform(40.0, 300.0) * rng.choice((-1.0, 1.0))
        nx = b.x + d
        if nx < -40.0 or nx > W + 40.0:
            nx = b.x - d
        b.go(nx, y, rng.uniform(*speed))
    return b.plan()


@dataclass(frozen=True)
class Dropouts:
    """Contrast drop-out intervals: start, end (s) and depth (opacity factor at the bottom)."""

    t0: np.ndarray
    t1: np.ndarray
    depth: np.ndarray
    ramp_s: float = 0.04

    def factor(self, t: np.ndarray) -> np.ndarray:
        """Opacity factor in [depth, 1] at times ``t`` (s)."""
        out = np.ones_like(t, dtype=np.float64)
        if self.t0.size == 0:
            return out
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        a, b, d = self.t0[k], self.t1[k], self.depth[k]
        inside = (t >= a) & (t < b)
        edge = np.minimum(t - a, b - t) / self.ramp_s
        w = np.clip(edge, 0.0, 1.0)
        out[inside] = (1.0 - w * (1.0 - d))[inside]
        return out


def dropouts(rng: np.random.Generator, *, duration_s: float, every_s: tuple[float, float] = (1.5, 5.0),
             length_s: tuple[float, float] = (0.1, 0.8), depth: tuple[float, float] = (0.0, 0.35)) -> Dropouts:
    """Random drop-outs: gaps of ``every_s`` between drop-outs of ``length_s``, bottoming out at ``depth``."""
    t = rng.uniform(0.3, every_s[1])
    rows = []
    while t < duration_s + 1.0:
        ln = rng.uniform(*length_s)
        rows.append((t, t + ln, rng.uniform(*depth)))
        t += ln + rng.uniform(*every_s)
    a = np.array(rows, np.float64).reshape(-1, 3)
    return Dropouts(np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]), np.ascontiguousarray(a[:, 2]))
