"""The moving things of a scene, each drawn as a fixed set of primitives per render time (:mod:`.prims`).

Every object has ``n_prims`` rows, a render ``period`` (in render steps: slow objects such as foliage are
re-rendered less often) and ``rows(t)`` giving its ``(S, n_prims, K)`` rows at times ``t`` (s).

* :class:`Drone`: a body, four rotors (a two-blade propeller each, spinning) and four faint arms. Seen from the
  ground at elevation factor ``e`` (the rotor plane is squashed vertically by ``e``). The arms barely reach the
  contrast threshold, so one drone fires as several blobs (body, rotors), and the spinning blades fire even while
  it hovers. Parts: 0 body, 1-4 rotors, 5-8 arms.
* :class:`CarLane`: a lane with a stream of cars (body, cabin, windows, wheels), large and fast.
* :class:`Pedestrian`: head, torso, swinging arms and legs; walks, stops, turns.
* :class:`Bird`: a stream of birds crossing the sky with flapping, gliding wings: small fast hard negatives.
* :class:`Tree`: a textured canopy swaying in gusty wind: many events over a large area that go nowhere.
"""

from __future__ import annotations

import math

import numpy as np

from dataset.synth import prims as P
from dataset.synth.background import Layout, smooth_noise
from dataset.synth.trajectory import Dropouts, Plan, drone_plan, dropouts, walker_plan

TWO_PI = 2.0 * math.pi

BODY, ROTOR0, ARM0 = 0, 1, 5
N_PARTS = 9


class Drone:
    """A quadrotor. ``span`` (px) is about the width of its box; ``target`` its identity (>= 1)."""

    n_prims = 9
    period = 1

    def __init__(self, rng: np.random.Generator, *, target: int, duration_s: float, width: int, height: int,
                 layout: Layout, span: tuple[float, float] = (16.0, 36.0),
                 speed: tuple[float, float] = (40.0, 260.0), dash_rng: np.random.Generator | None = None,
                 dash_prob: float = 0.0, dash_speed: tuple[float, float] = (2000.0, 20000.0)) -> None:
        self.target = int(target)
        self.span = float(rng.uniform(*span))
        self.elev = float(rng.uniform(0.3, 0.7))
        self.yaw0 = float(rng.uniform(0, TWO_PI))
        self.yaw_rate = float(rng.uniform(-0.4, 0.4))  # rad/s
        self.body_i = float(rng.uniform(0.04, 0.18))
        self.rotor_i = float(rng.uniform(0.04, 0.15))
        self.arm_alpha = float(rng.uniform(0.08, 0.15))
        # apparent propeller rate (rev/s) as sampled at the render rate (real props alias at 1 kHz)
        self.rotor_hz = rng.uniform(35.0, 90.0, 4) * rng.choice((-1.0, 1.0), 4)
        self.rotor_phase = rng.uniform(0, math.pi, 4)
        self.wob_a = float(rng.uniform(0.3, 0.9))
        self.wob_f = rng.uniform(0.5, 2.0, 2)
        self.wob_p = rng.uniform(0, TWO_PI, 2)
        self.plan: Plan = drone_plan(rng, duration_s=duration_s, width=width, height=height,
                                     horizon=layout.horizon, span=self.span, speed=speed, dash_rng=dash_rng,
                                     dash_prob=dash_prob, dash_speed=dash_speed)
        self.drop: Dropouts = dropouts(rng, duration_s=duration_s)
        S = self.span
        self.arm_len = 0.5 * S
        self.rotor_r = 0.15 * S
        self.body_a = 0.13 * S
        self.body_b = 0.13 * S * (0.5 + 0.5 * self.elev)
        self.blade_hw = max(0.45, 0.03 * S)
        self.blade_alpha = float(rng.uniform(0.32, 0.42))  # thin, blurred blades

    def centre(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y, _, _ = self.plan.at(t)
        x = x + self.wob_a * np.sin(TWO_PI * self.wob_f[0] * t + self.wob_p[0])
        y = y + self.wob_a * np.sin(TWO_PI * self.wob_f[1] * t + self.wob_p[1])
        return x, y

    def contrast(self, t: np.ndarray) -> np.ndarray:
        return self.drop.factor(t)

    def rotor_centres(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(S, 4) x and y of the rotor hubs."""
        cx, cy = self.centre(t)
        yaw = self.yaw0 + self.yaw_rate * t
        ang = yaw[:, None] + (math.pi / 4 + np.arange(4) * math.pi / 2)[None, :]
        rx = cx[:, None] + self.arm_len * np.cos(ang)
        ry = cy[:, None] + self.arm_len * self.elev * np.sin(ang)
        return rx, ry

    def parts(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(S, 9) centres x, y and radius (px) of the parts 0 body, 1-4 rotors, 5-8 arms."""
        cx, cy = self.centre(t)
        rx, ry = self.rotor_centres(t)
        S = t.shape[0]
        px = np.empty((S, N_PARTS))
        py = np.empty((S, N_PARTS))
        rad = np.empty((S, N_PARTS))
        px[:, BODY], py[:, BODY], rad[:, BODY] = cx, cy, max(self.body_a, self.body_b)
        px[:, ROTOR0:ROTOR0 + 4], py[:, ROTOR0:ROTOR0 + 4] = rx, ry
        rad[:, ROTOR0:ROTOR0 + 4] = self.rotor_r
        px[:, ARM0:ARM0 + 4] = 0.5 * (rx + cx[:, None])
        py[:, ARM0:ARM0 + 4] = 0.5 * (ry + cy[:, None])
        rad[:, ARM0:ARM0 + 4] = 0.5 * np.hypot(rx - cx[:, None], ry - cy[:, None])
        return px, py, rad

    def rows(self, t: np.ndarray) -> np.ndarray:
        S = t.shape[0]
        out = P.empty(S, self.n_prims)
        cx, cy = self.centre(t)
        rx, ry = self.rotor_centres(t)
        c = self.contrast(t)
        on = np.ones(S, bool)
        for k in range(4):
            P.segment(out, k, on, P.drone_tag(self.target, ARM0 + k), self.body_i, self.arm_alpha * c,
                      cx, cy, rx[:, k], ry[:, k], 0.35)
        P.ellipse(out, 4, on, P.drone_tag(self.target, BODY), self.body_i, 0.95 * c, cx, cy, self.body_a, self.body_b)
        for k in range(4):
            th = self.rotor_phase[k] + TWO_PI * self.rotor_hz[k] * t
            ex = self.rotor_r * np.cos(th)
            ey = self.rotor_r * self.elev * np.sin(th)
            P.segment(out, 5 + k, on, P.drone_tag(self.target, ROTOR0 + k), self.rotor_i, self.blade_alpha * c,
                      rx[:, k] - ex, ry[:, k] - ey, rx[:, k] + ex, ry[:, k] + ey, self.blade_hw)
        return out


class _Passes:
    """A stream of crossings: pass k starts at ``t0[k]`` and lasts ``dur[k]`` (s); one at a time."""

    def __init__(self, rng: np.random.Generator, duration_s: float, make, gap: tuple[float, float]) -> None:
        params, dur = make()  # the first pass may already be under way at t = 0
        t = rng.uniform(-0.8 * dur, 0.3 * gap[1])
        rows = [(t, dur, *params)]
        t += dur + rng.uniform(*gap)
        while t < duration_s + 1.0:
            params, dur = make()
            rows.append((t, dur, *params))
            t += dur + rng.uniform(*gap)
        a = np.array(rows, np.float64)
        self.t0 = np.ascontiguousarray(a[:, 0])
        self.dur = np.ascontiguousarray(a[:, 1])
        self.params = a[:, 2:]

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Active mask, time into the pass (s) and the pass parameters (S, n)."""
        k = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.size - 1)
        tau = t - self.t0[k]
        return (tau >= 0) & (tau < self.dur[k]), tau, self.params[k]


class CarLane:
    """Cars crossing along one lane (y of the wheels ``y``, px), one at a time, both directions per lane."""

    n_prims = 6
    period = 1

    def __init__(self, rng: np.random.Generator, *, duration_s: float, width: int, y: float, scale: float,
                 direction: float) -> None:
        self.W, self.y, self.dir = float(width), float(y), float(direction)

        def make():
            ln = rng.uniform(70.0, 130.0) * scale
            v = rng.uniform(80.0, 300.0)
            body = rng.uniform(0.08, 0.9)
            win = rng.uniform(0.05, 0.25)
            return (ln, v, body, win), (self.W + 2.2 * ln) / v

        self.passes = _Passes(rng, duration_s, make, gap=(0.3, 4.0))

    def rows(self, t: np.ndarray) -> np.ndarray:
        S = t.shape[0]
        out = P.empty(S, self.n_prims)
        on, tau, prm = self.passes.at(t)
        ln, v, body, win = prm[:, 0], prm[:, 1], prm[:, 2], prm[:, 3]
        x_left = np.where(self.dir > 0, -1.1 * ln + v * tau, self.W + 0.1 * ln - v * tau)
        h = 0.34 * ln
        yb = self.y
        tag = P.TAG_CLUTTER
        P.rect(out, 0, on, tag, body, 1.0, x_left, yb - 0.55 * h, x_left + ln, yb - 0.08 * h)
        P.rect(out, 1, on, tag, body, 1.0, x_left + 0.22 * ln, yb - h, x_left + 0.74 * ln, yb - 0.5 * h)
        P.rect(out, 2, on, tag, win, 1.0, x_left + 0.26 * ln, yb - 0.92 * h, x_left + 0.47 * ln, yb - 0.58 * h)
        P.rect(out, 3, on, tag, win, 1.0, x_left + 0.50 * ln, yb - 0.92 * h, x_left + 0.70 * ln, yb - 0.58 * h)
        r = 0.085 * ln
        P.ellipse(out, 4, on, tag, 0.05, 1.0, x_left + 0.2 * ln, yb - r * 0.6, r, r)
        P.ellipse(out, 5, on, tag, 0.05, 1.0, x_left + 0.8 * ln, yb - r * 0.6, r, r)
        return out


class Pedestrian:
    """A walker on the sidewalk with swinging limbs (height 28-46 px)."""

    n_prims = 6
    period = 1

    def __init__(self, rng: np.random.Generator, *, duration_s: float, width: int, layout: Layout) -> None:
        self.h = float(rng.uniform(28.0, 46.0))
        self.yf = float(rng.uniform(*layout.sidewalk))
        self.plan = walker_plan(rng, duration_s=duration_s, width=width, y=self.yf)
        self.top = float(rng.uniform(0.08, 0.6))
        self.legs = float(rng.uniform(0.05, 0.4))
        self.skin = float(rng.uniform(0.3, 0.7))

    def rows(self, t: np.ndarray) -> np.ndarray:
        S = t.shape[0]
        out = P.empty(S, self.n_prims)
        x, _, _, _ = self.plan.at(t)
        ph = TWO_PI * self.plan.distance(t) / (0.9 * self.h)
        h, yf = self.h, self.yf
        on = np.ones(S, bool)
        tag = P.TAG_CLUTTER
        hip_y, sh_y = yf - 0.5 * h, yf - 0.8 * h
        sw = 0.45 * np.sin(ph)
        leg = 0.5 * h
        P.segment(out, 0, on, tag, self.legs, 1.0, x, hip_y, x + leg * np.sin(sw), hip_y + leg * np.cos(sw), 0.07 * h)
        P.segment(out, 1, on, tag, self.legs, 1.0, x, hip_y, x - leg * np.sin(sw), hip_y + leg * np.cos(sw), 0.07 * h)
        P.segment(out, 2, on, tag, self.top, 1.0, x, sh_y, x, hip_y, 0.12 * h)
        arm = 0.34 * h
        hand_x, hand_y = 0.7 * arm * np.sin(sw), sh_y + arm * np.cos(0.7 * sw)
        P.segment(out, 3, on, tag, self.top, 1.0, x, sh_y, x - hand_x, hand_y, 0.05 * h)
        P.segment(out, 4, on, tag, self.top, 1.0, x, sh_y, x + hand_x, hand_y, 0.05 * h)
        P.ellipse(out, 5, on, tag, self.skin, 1.0, x, yf - 0.91 * h, 0.075 * h, 0.09 * h)
        return out


class Bird:
    """Birds crossing the sky one after another: 8-22 px, 120-450 px/s, flapping 4-11 Hz with glides."""

    n_prims = 5
    period = 1

    def __init__(self, rng: np.random.Generator, *, duration_s: float, width: int, layout: Layout) -> None:
        W = float(width)
        self.W = W

        def make():
            s = rng.uniform(8.0, 22.0)
            v = rng.uniform(120.0, 450.0)
            head = rng.uniform(-0.3, 0.3) + (0.0 if rng.random() < 0.5 else math.pi)
            y0 = rng.uniform(0.05, 0.9) * layout.horizon
            f = rng.uniform(4.0, 11.0)
            fg = rng.uniform(0.3, 1.0)
            ph = rng.uniform(0, TWO_PI)
            tone = rng.uniform(0.05, 0.3)
            vx = abs(v * math.cos(head))
            return (s, v, head, y0, f, fg, ph, tone), (W + 4.0 * s) / max(vx, 1.0)

        self.passes = _Passes(rng, duration_s, make, gap=(0.2, 2.5))

    def rows(self, t: np.ndarray) -> np.ndarray:
        S = t.shape[0]
        out = P.empty(S, self.n_prims)
        on, tau, prm = self.passes.at(t)
        s, v, head, y0, f, fg, ph, tone = (prm[:, i] for i in range(8))
        hx, hy = np.cos(head), np.sin(head)
        x_start = np.where(hx > 0, -2.0 * s, self.W + 2.0 * s)
        cx = x_start + v * hx * tau
        cy = y0 + v * hy * tau + 3.0 * np.sin(TWO_PI * 0.7 * tau + ph)
        amp = np.clip(1.5 * np.sin(TWO_PI * fg * tau / 3.0 + ph) + 0.8, 0.0, 1.0)  # glides when 0
        beta = 0.9 * amp * np.sin(TWO_PI * f * tau + ph)
        tag = P.TAG_CLUTTER
        P.ellipse(out, 0, on, tag, tone, 1.0, cx, cy, 0.2 * s, 0.07 * s + 0.3, np.arctan2(hy, hx))
        nx, ny = -hy, hx  # wing direction, perpendicular to heading
        half = 0.5 * s
        for side, j in ((1.0, 1), (-1.0, 3)):
            ex = cx + side * 0.45 * half * np.cos(beta) * nx
            ey = cy + side * 0.45 * half * np.cos(beta) * ny - 0.45 * half * np.sin(beta)
            b2 = 1.4 * beta
            tx = ex + side * 0.55 * half * np.cos(b2) * nx
            ty = ey + side * 0.55 * half * np.cos(b2) * ny - 0.55 * half * np.sin(b2)
            P.segment(out, j, on, tag, tone, 1.0, cx, cy, ex, ey, 0.05 * s + 0.25)
            P.segment(out, j + 1, on, tag, tone, 1.0, ex, ey, tx, ty, 0.035 * s + 0.2)
        return out


class Tree:
    """A textured canopy (intensity and alpha texture) swaying in gusty wind; its trunk is painted into ``bg``."""

    n_prims = 1
    period = 4

    def __init__(self, rng: np.random.Generator, *, duration_s: float, width: int, height: int, layout: Layout,
                 bg: np.ndarray, offset: int, sway: float = 1.0) -> None:
        self.tw = int(rng.uniform(70, 170))
        self.th = int(rng.uniform(70, 180))
        base_y = float(rng.uniform(layout.sidewalk[0], layout.sidewalk[1]))
        trunk_h = rng.uniform(0.15, 0.35) * self.th
        self.x0 = float(rng.uniform(-0.3 * self.tw, width - 0.7 * self.tw))
        self.y0 = float(base_y - trunk_h - 0.85 * self.th)
        cx = self.x0 + 0.5 * self.tw
        tx0, tx1 = int(max(cx - 0.04 * self.tw - 1, 0)), int(min(cx + 0.04 * self.tw + 1, width))
        ty0, ty1 = int(max(self.y0 + 0.7 * self.th, 0)), int(min(base_y, height))
        if tx1 > tx0 and ty1 > ty0:
            bg[ty0:ty1, tx0:tx1] = rng.uniform(0.08, 0.2)
        tone = rng.uniform(0.12, 0.32)
        v = np.linspace(-1, 1, self.th)[:, None]
        u = np.linspace(-1, 1, self.tw)[None, :]
        d = np.sqrt(u * u + v * v)
        edge = 0.25 * smooth_noise(rng, self.tw, self.th, 12.0)
        alpha = np.clip((0.92 - d + edge) / 0.08, 0.0, 1.0)
        holes = smooth_noise(rng, self.tw, self.th, 5.0)
        alpha *= np.clip(1.6 + holes, 0.0, 1.0)
        fine = smooth_noise(rng, self.tw, self.th, 3.5)
        mid = smooth_noise(rng, self.tw, self.th, 12.0)
        inten = tone * np.clip(1.0 + 0.4 * fine + 0.25 * mid, 0.3, 2.5)
        self.texture = np.concatenate((inten.ravel(), alpha.ravel())).astype(np.float32)
        self.offset = int(offset)
        self.amp = float(rng.uniform(0.8, 3.0)) * sway
        self.f = float(rng.uniform(0.3, 1.2))
        self.ph = rng.uniform(0, TWO_PI, 4)

    def rows(self, t: np.ndarray) -> np.ndarray:
        S = t.shape[0]
        out = P.empty(S, self.n_prims)
        g = 0.6 + 0.4 * np.sin(TWO_PI * 0.07 * t + self.ph[3])
        w = TWO_PI * self.f * t
        dxt = self.amp * g * (np.sin(w + self.ph[0]) + 0.4 * np.sin(2.7 * w + self.ph[1]))
        dy = 0.1 * self.amp * np.sin(TWO_PI * 1.3 * self.f * t + self.ph[2])
        P.texture(out, 0, np.ones(S, bool), P.TAG_CLUTTER, 1.0, self.x0, self.y0, self.tw, self.th, self.offset,
                  dxt, 0.15 * dxt, dy)
        return out
