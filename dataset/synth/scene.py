"""A synthetic anti-UAV scene, simulated in time chunks: events, per-event labels and per-millisecond truth.

The simulator keeps the sensor state (one value per pixel) and advances in fixed chunks of ``CHUNK_US``. In each
chunk it evaluates every object at the render times (``render_hz``), re-renders only the regions the objects
touch (:func:`dataset.synth.render.render_steps`), adds noise, sorts, and yields the events whose time is final.
The chunk length is fixed, so the in-memory scene and the streamed file are the same events, bit for bit.

Random streams are keyed by role (``SeedSequence(seed, spawn_key=(role, index))``): adding a drone does not move
the clutter, and changing the clutter does not move the drones.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.synth import prims as P
from dataset.synth.background import render_background
from dataset.synth.objects import N_PARTS, Bird, CarLane, Drone, Pedestrian, Tree
from dataset.synth.render import render_steps
from dataset.synth.sensor import C_MIN, Noise, SensorConfig, thresholds

CHUNK_US = 100_000
SYNTH_VERSION = 1  # bump whenever the events for a given config change: cached demo scenes are keyed by it

# roles of the random streams
_BG, _SENSOR, _DRONE, _CAR, _PED, _BIRD, _TREE, _NOISE, _NOISEMAP, _INIT, _DASH = range(1, 12)

DRONE_COLUMNS = ("t_us", "target", "cx", "cy", "vx", "vy", "x0", "y0", "x1", "y1", "n_events", "contrast")
PART_COLUMNS = ("t_us", "target", "part", "cx", "cy", "radius_px", "n_events")


@dataclass(frozen=True)
class SceneConfig:
    """Everything that defines a scene; equal configs give identical events.

    Attributes:
        seed: random seed.
        duration_s: length, s (rounded to whole milliseconds).
        drones: number of drones (targets 1..drones).
        width, height: sensor geometry, px.
        clutter: cars, pedestrians, birds and trees (False: drones and sensor noise only).
        event_rate_scale: multiplies the amount of clutter and the noise rate (see docs/synth.md for the value
            that gives about 1e6 events/s at 1280x720).
        render_hz: render rate of the log intensity, Hz: 1000 or more, with a whole number of us per step that
            divides 1000 (1000, 2000, 4000, 5000, 8000, 10000, ...).
        drone_span_px: range of drone sizes (about the box width), px.
        drone_speed_px_s: range of a drone's flight speed between waypoints (image speed), px/s.
        dash_prob: share of the flights between waypoints inside the view that are dashes (0: none).
        dash_speed_px_s: range of a dash's speed, px/s, drawn log-uniformly; a dash is a flight to a waypoint at
            that speed (so it lasts the distance over the speed, e.g. 600 px at 3000 px/s: 200 ms).
        sensor: the pixel model (:class:`SensorConfig`).
    """

    seed: int = 0
    duration_s: float = 10.0
    drones: int = 3
    width: int = 1280
    height: int = 720
    clutter: bool = True
    event_rate_scale: float = 1.0
    render_hz: int = 1000
    drone_span_px: tuple[float, float] = (16.0, 36.0)
    drone_speed_px_s: tuple[float, float] = (40.0, 260.0)
    dash_prob: float = 0.0
    dash_speed_px_s: tuple[float, float] = (2000.0, 20000.0)
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def validate(self) -> "SceneConfig":
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise EsuavError(f"duration must be a positive number of seconds, got {self.duration_s}")
        if round(self.duration_s * 1000) < 1:
            raise EsuavError(f"duration {self.duration_s} s is shorter than one millisecond")
        if self.drones < 0 or self.drones > 200:
            raise EsuavError(f"drones must be between 0 and 200, got {self.drones}")
        if not (16 <= self.width <= 65535 and 16 <= self.height <= 65535):
            raise EsuavError(f"impossible sensor geometry {self.width}x{self.height}")
        if not (self.event_rate_scale >= 0 and math.isfinite(self.event_rate_scale)):
            raise EsuavError(f"event_rate_scale must be >= 0, got {self.event_rate_scale}")
        if self.render_hz < 1000 or 1_000_000 % self.render_hz or 1000 % (1_000_000 // self.render_hz):
            raise EsuavError(f"render_hz must be >= 1000 with a whole number of steps per ms, got {self.render_hz}")
        lo, hi = self.drone_span_px
        if not (2.0 <= lo <= hi):
            raise EsuavError(f"drone_span_px must be (low, high) with 2 <= low <= high, got {self.drone_span_px}")
        lo, hi = self.drone_speed_px_s
        if not (0.0 < lo <= hi and math.isfinite(hi)):
            raise EsuavError(f"drone_speed_px_s must be (low, high) with 0 < low <= high, got {self.drone_speed_px_s}")
        if not 0.0 <= self.dash_prob <= 1.0:
            raise EsuavError(f"dash_prob must lie in [0, 1], got {self.dash_prob}")
        lo, hi = self.dash_speed_px_s
        if not (0.0 < lo <= hi and math.isfinite(hi)):
            raise EsuavError(f"dash_speed_px_s must be (low, high) with 0 < low <= high, got {self.dash_speed_px_s}")
        s = self.sensor
        if s.refractory_us < 0 or s.noise_hz < 0 or s.threshold_sigma < 0 or s.log_eps <= 0:
            raise EsuavError("sensor parameters must be non-negative (log_eps positive)")
        if min(s.threshold_on, s.threshold_off) < C_MIN:
            raise EsuavError(f"contrast thresholds must be >= {C_MIN}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Chunk:
    """What one simulated chunk yields: final events with their owner tags, and final truth rows."""

    events: Events
    tag: np.ndarray  # int32: 0 background, 1 clutter, 16 * target + part for drones
    drones: dict[str, np.ndarray]
    parts: dict[str, np.ndarray]


def tag_labels(tag: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Owner tags -> (label uint8, target int32, part int8 or -1)."""
    drone = tag >= (1 << P.PART_BITS)
    target = np.where(drone, tag >> P.PART_BITS, 0).astype(np.int32)
    part = np.where(drone, tag & ((1 << P.PART_BITS) - 1), -1).astype(np.int8)
    return drone.astype(np.uint8), target, part


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(key)))


def _count(base: float, scale: float, width: int) -> int:
    return int(math.floor(base * scale * width / 1280.0 + 0.5))


class Simulator:
    """Builds a scene from a :class:`SceneConfig` and simulates it chunk by chunk (:meth:`chunks`)."""

    def __init__(self, cfg: SceneConfig) -> None:
        self.cfg = cfg = cfg.validate()
        W, H = cfg.width, cfg.height
        self.duration_us = int(round(cfg.duration_s * 1000)) * 1000
        self.step_us = 1_000_000 // cfg.render_hz
        dur = self.duration_us / 1e6
        self.ibg, self.layout = render_background(_rng(cfg.seed, _BG), W, H)
        lay = self.layout
        objects: list = []
        texture: list[np.ndarray] = []
        if cfg.clutter:
            sc = cfg.event_rate_scale
            off = 0
            for i in range(_count(3, sc, W)):
                tr = Tree(_rng(cfg.seed, _TREE, i), duration_s=dur, width=W, height=H, layout=lay, bg=self.ibg,
                          offset=off)
                texture.append(tr.texture)
                off += tr.texture.size
                objects.append(tr)
            for i in range(_count(2, sc, W)):
                near = i % 2 == 1
                objects.append(CarLane(_rng(cfg.seed, _CAR, i), duration_s=dur, width=W,
                                       y=lay.lanes[1] if near else lay.lanes[0], scale=1.0 if near else 0.8,
                                       direction=1.0 if near else -1.0))
            for i in range(_count(4, sc, W)):
                objects.append(Pedestrian(_rng(cfg.seed, _PED, i), duration_s=dur, width=W, layout=lay))
            for i in range(_count(2, sc, W)):
                objects.append(Bird(_rng(cfg.seed, _BIRD, i), duration_s=dur, width=W, layout=lay))
        self.drones = [Drone(_rng(cfg.seed, _DRONE, i), target=i + 1, duration_s=dur, width=W, height=H, layout=lay,
                             span=cfg.drone_span_px, speed=cfg.drone_speed_px_s,
                             dash_rng=_rng(cfg.seed, _DASH, i) if cfg.dash_prob > 0 else None,
                             dash_prob=cfg.dash_prob, dash_speed=cfg.dash_speed_px_s)
                       for i in range(cfg.drones)]
        self.objects = objects + self.drones  # painter's order: drones on top
        self.tex = np.concatenate(texture) if texture else np.zeros(4, np.float32)
        self.n_prims = sum(o.n_prims for o in self.objects)
        self.max_period = max([o.period for o in self.objects] + [1])
        s = cfg.sensor
        self.con, self.coff = thresholds(_rng(cfg.seed, _SENSOR), s, W, H)
        self.noise = Noise(_rng(cfg.seed, _NOISEMAP), s, W, H, cfg.event_rate_scale)
        # per-pixel events per step can never exceed this (refractory, or the log range over the smallest C)
        if s.refractory_us > 0:
            self._per_px = lambda dt: dt // s.refractory_us + 1
        else:
            span = math.log((1 + s.log_eps) / s.log_eps) + 2 * max(s.threshold_on, s.threshold_off) + 1
            bound = int(math.ceil(span / C_MIN)) + 2
            self._per_px = lambda dt: np.full_like(dt, bound)

    # -- state ----------------------------------------------------------------------------------------
    def _init_state(self) -> None:
        cfg = self.cfg
        W, H = cfg.width, cfg.height
        eps = cfg.sensor.log_eps
        self.lmem = np.log(self.ibg + eps).astype(np.float32)
        self.trend = np.zeros((H, W), np.int64)
        self.tlast = np.full((H, W), -(1 << 40), np.int64)
        self.owner = np.zeros((H, W), np.int32)
        self.ref = np.empty((H, W), np.float32)
        t = np.zeros(1)
        rows = self._rows(t)
        regions = np.zeros((1, len(self.objects), 5), np.int64)
        self._last_box = np.zeros((len(self.objects), 4), np.int64)
        for i, sl in enumerate(self._slices):
            b = P.object_boxes(rows[:, sl])[0]
            self._last_box[i] = b
            regions[0, i] = self._clip(b) + (1,)
        dummy = np.zeros(1, np.int64)
        render_steps(0, np.zeros(2, np.int64), rows, regions, np.zeros(1, np.int64), self.tex, self.ibg, self.lmem,
                     self.ref, self.con, self.coff, self.tlast, self.trend, self.owner, eps, cfg.sensor.refractory_us,
                     False, dummy.astype(np.uint16), dummy.astype(np.uint16), dummy, dummy.astype(np.uint8),
                     dummy.astype(np.int32), 0, np.zeros(max(self.n_prims, 1), np.int64))
        u = _rng(cfg.seed, _INIT).uniform(-0.25, 0.25, (H, W)).astype(np.float32)
        self.ref[:] = self.lmem + u * (self.con + self.coff)
        self.trend[:] = 0

    @property
    def _slices(self) -> list[slice]:
        out, a = [], 0
        for o in self.objects:
            out.append(slice(a, a + o.n_prims))
            a += o.n_prims
        return out

    def _rows(self, t_s: np.ndarray) -> np.ndarray:
        if not self.objects:
            return P.empty(t_s.shape[0], 0)
        return np.ascontiguousarray(np.concatenate([o.rows(t_s) for o in self.objects], axis=1))

    def _clip(self, b) -> tuple[int, int, int, int]:
        """Inclusive box -> clipped half-open region (x0, y0, x1, y1)."""
        W, H = self.cfg.width, self.cfg.height
        return (max(int(b[0]), 0), max(int(b[1]), 0), min(int(b[2]) + 1, W), min(int(b[3]) + 1, H))

    # -- simulation -----------------------------------------------------------------------------------
    def chunks(self) -> Iterator[Chunk]:
        """Simulates the whole scene, yielding chunks of final (time-sorted) events and truth rows."""
        self._init_state()
        cfg = self.cfg
        step = self.step_us
        lag = self.max_period * step
        carry_ev, carry_tag = Events.empty(), np.zeros(0, np.int32)
        self._pending = None
        cap = 1 << 18
        bufs = _buffers(cap)
        cand = np.zeros(max(self.n_prims, 1), np.int64)
        n_chunks = (self.duration_us + CHUNK_US - 1) // CHUNK_US
        g_step = 0  # global index of the next render step
        for c in range(n_chunks):
            c0 = c * CHUNK_US
            c1 = min(c0 + CHUNK_US, self.duration_us)
            S = (c1 - c0) // step
            times = c0 + step * np.arange(S + 1, dtype=np.int64)
            t_s = times[1:] / 1e6
            rows = self._rows(t_s)
            regions = np.zeros((S, len(self.objects), 5), np.int64)
            for i, (o, sl) in enumerate(zip(self.objects, self._slices)):
                boxes = P.object_boxes(rows[:, sl])
                gidx = g_step + np.arange(S)
                due = np.nonzero((gidx + 1 + i) % o.period == 0)[0]
                prev = self._last_box[i]
                for s in due:
                    b = boxes[s]
                    u = _union(prev, b)
                    prev = b
                    if u[2] < u[0]:
                        continue
                    regions[s, i, :4] = self._clip(u)
                    regions[s, i, 4] = o.period * step
                self._last_box[i] = prev
            area = (np.clip(regions[..., 2] - regions[..., 0], 0, None)
                    * np.clip(regions[..., 3] - regions[..., 1], 0, None))
            margins = (area * self._per_px(regions[..., 4])).sum(axis=1).astype(np.int64)
            need = int(margins.max()) if S else 0
            if need > cap:
                cap = 1 << int(math.ceil(math.log2(need + 1)))
                bufs = _buffers(cap)
            parts_ev, parts_tag = [], []
            s, n = 0, 0
            while s < S:
                s, n = render_steps(s, times, rows, regions, margins, self.tex, self.ibg, self.lmem, self.ref,
                                    self.con, self.coff, self.tlast, self.trend, self.owner, cfg.sensor.log_eps,
                                    cfg.sensor.refractory_us, True, *bufs, n, cand)
                if s < 0:
                    raise RuntimeError("synth: event buffer overflow (margin bound violated)")
                parts_ev.append(Events(*(b[:n].copy() for b in bufs[:4])))
                parts_tag.append(bufs[4][:n].copy())
                n = 0
            g_step += S
            noise = self.noise.events(_rng(cfg.seed, _NOISE, c), c0, c1)
            ev = Events.concat([carry_ev] + parts_ev + [noise])
            tag = np.concatenate([carry_tag] + parts_tag + [np.zeros(noise.size, np.int32)])
            order = np.argsort(ev.t, kind="stable")
            ev, tag = ev.take(order), tag[order]
            last = c == n_chunks - 1
            t_cut = c1 if last else c1 - lag
            k = int(np.searchsorted(ev.t, t_cut, side="left")) if not last else ev.size
            out_ev, out_tag = ev.slice(0, k), tag[:k]
            carry_ev, carry_tag = ev.slice(k, ev.size), tag[k:]
            self._add_truth(times)
            drones, parts = self._finalise(out_ev, out_tag, t_cut if not last else c1 + 1000)
            yield Chunk(out_ev, out_tag, drones, parts)

    # -- ground truth ---------------------------------------------------------------------------------
    def _add_truth(self, times: np.ndarray) -> None:
        """Appends the truth rows of the milliseconds in this chunk (counts are filled in as events finalise)."""
        if not self.drones:
            return
        W, H = self.cfg.width, self.cfg.height
        k = 1000 // self.step_us
        n_ms = (times.size - 1) // k
        ms = times[0] // 1000 + np.arange(n_ms, dtype=np.int64)
        t_all = times / 1e6
        ends = np.arange(n_ms + 1) * k  # render indices at the millisecond boundaries
        idx = np.arange(n_ms)[:, None] * k + np.arange(k + 1)[None, :]
        rows_d, rows_p = [], []
        for d in self.drones:
            r = d.rows(t_all)
            b = P.object_boxes(r).astype(np.float64)
            empty = b[:, 2] < b[:, 0]
            b[empty] = (np.inf, np.inf, -np.inf, -np.inf)
            bb = b[idx]
            x0 = np.maximum(bb[..., 0].min(axis=1), 0)
            y0 = np.maximum(bb[..., 1].min(axis=1), 0)
            x1 = np.minimum(bb[..., 2].max(axis=1), W - 1)
            y1 = np.minimum(bb[..., 3].max(axis=1), H - 1)
            vis = (x1 >= x0) & (y1 >= y0)
            te = t_all[ends]
            cx, cy = d.centre(te)
            con = d.contrast(te)
            px, py, rad = d.parts(te)
            m = np.nonzero(vis)[0]
            rows_d.append(dict(
                ms=ms[m], target=np.full(m.size, d.target, np.int32),
                cx=(0.5 * (cx[m] + cx[m + 1])).astype(np.float32), cy=(0.5 * (cy[m] + cy[m + 1])).astype(np.float32),
                vx=((cx[m + 1] - cx[m]) * 1000.0).astype(np.float32),
                vy=((cy[m + 1] - cy[m]) * 1000.0).astype(np.float32),
                x0=x0[m].astype(np.int32), y0=y0[m].astype(np.int32), x1=x1[m].astype(np.int32),
                y1=y1[m].astype(np.int32), contrast=(0.5 * (con[m] + con[m + 1])).astype(np.float32)))
            rows_p.append(dict(
                cx=(0.5 * (px[m] + px[m + 1])).astype(np.float32), cy=(0.5 * (py[m] + py[m + 1])).astype(np.float32),
                radius_px=(0.5 * (rad[m] + rad[m + 1])).astype(np.float32)))
        new = {key: np.concatenate([r[key] for r in rows_d]) for key in rows_d[0]}
        newp = {key: np.concatenate([r[key] for r in rows_p]) for key in rows_p[0]}
        order = np.lexsort((new["target"], new["ms"]))
        new = {key: v[order] for key, v in new.items()}
        newp = {key: v[order] for key, v in newp.items()}  # (n, 9) rows follow their drone row
        new["counts"] = np.zeros((order.size, N_PARTS), np.int64)
        if self._pending is None:
            self._pending, self._pending_p = new, newp
        else:
            self._pending = {key: np.concatenate((self._pending[key], new[key])) for key in new}
            self._pending_p = {key: np.concatenate((self._pending_p[key], newp[key])) for key in newp}

    def _finalise(self, ev: Events, tag: np.ndarray, t_cut: int) -> tuple[dict, dict]:
        """Counts the drone events into the pending rows; returns the rows that are final (ms end <= t_cut)."""
        if not self.drones:
            return _empty_tables()
        pend = self._pending
        ks = len(self.drones) + 1
        key = pend["ms"] * ks + pend["target"]
        lab = tag >= (1 << P.PART_BITS)
        if lab.any():
            t = tag[lab]
            ekey = (ev.t[lab] // 1000) * ks + (t >> P.PART_BITS)
            pos = np.searchsorted(key, ekey)
            if np.any(pos >= key.size) or np.any(key[np.minimum(pos, key.size - 1)] != ekey):
                raise RuntimeError("synth: a drone event outside any visible drone's millisecond")
            flat = pos * N_PARTS + (t & ((1 << P.PART_BITS) - 1))
            pend["counts"] += np.bincount(flat, minlength=key.size * N_PARTS).reshape(-1, N_PARTS)
        done = (pend["ms"] + 1) * 1000 <= t_cut
        nd = int(np.count_nonzero(done))  # pending rows are ms-sorted: the final ones come first
        fin = {k: v[:nd] for k, v in pend.items()}
        finp = {k: v[:nd] for k, v in self._pending_p.items()}
        self._pending = {k: v[nd:] for k, v in pend.items()}
        self._pending_p = {k: v[nd:] for k, v in self._pending_p.items()}
        counts = fin["counts"]
        drones = dict(t_us=fin["ms"] * 1000, target=fin["target"], cx=fin["cx"], cy=fin["cy"], vx=fin["vx"],
                  vy=fin["vy"], x0=fin["x0"],
                      y0=fin["y0"], x1=fin["x1"], y1=fin["y1"], n_events=counts.sum(axis=1).astype(np.int32),
                      contrast=fin["contrast"])
        r, part = np.nonzero(counts > 0)
        parts = dict(t_us=fin["ms"][r] * 1000, target=fin["target"][r], part=part.astype(np.int8),
                     cx=finp["cx"][r, part], cy=finp["cy"][r, part], radius_px=finp["radius_px"][r, part],
                     n_events=counts[r, part].astype(np.int32))
        return drones, parts


def _empty_tables() -> tuple[dict, dict]:
    f, i = np.zeros(0, np.float32), np.zeros(0, np.int32)
    drones = dict(t_us=np.zeros(0, np.int64), target=i, cx=f, cy=f, vx=f, vy=f, x0=i, y0=i, x1=i, y1=i, n_events=i,
                  contrast=f)
    parts = dict(t_us=np.zeros(0, np.int64), target=i, part=np.zeros(0, np.int8), cx=f, cy=f, radius_px=f,
                 n_events=i)
    return drones, parts


def _union(a, b) -> tuple[int, int, int, int]:
    if a[2] < a[0]:
        return tuple(int(v) for v in b)
    if b[2] < b[0]:
        return tuple(int(v) for v in a)
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _buffers(cap: int):
    return (np.empty(cap, np.uint16), np.empty(cap, np.uint16), np.empty(cap, np.int64), np.empty(cap, np.uint8),
            np.empty(cap, np.int32))
