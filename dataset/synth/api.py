"""Public entry points: :func:`generate_scene` (in memory), :func:`write_scene` (streamed), :func:`demo_recording`."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import time
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from dataset.atomic import atomic_path
from dataset.errors import EsuavError
from dataset.events import Events
from dataset.synth.defaults import DEFAULT_SEED
from dataset.synth.scene import DRONE_COLUMNS, PART_COLUMNS, SYNTH_VERSION, Chunk, SceneConfig, Simulator, tag_labels
from dataset.synth.sensor import SensorConfig

DEMO_DURATION_S = 10.0
DEMO_DRONES = 3


@dataclass
class Scene:
    """A generated scene in memory.

    Attributes:
        events: the events (x, y px; t us; p 1 = ON), time-sorted.
        label: uint8, 1 for events a drone caused (its body, a rotor or an arm).
        target: int32, the drone's identity (>= 1), 0 otherwise.
        part: int8, the drone part (0 body, 1-4 rotors, 5-8 arms), -1 otherwise.
        tables: ``{"gt_drones": {...}, "gt_parts": {...}}`` (columns as in the event file's /tracks).
        config: the :class:`SceneConfig` that made it.
    """

    events: Events
    label: np.ndarray
    target: np.ndarray
    part: np.ndarray
    tables: dict[str, dict[str, np.ndarray]]
    config: SceneConfig

    @property
    def width(self) -> int:
        return self.config.width

    @property
    def height(self) -> int:
        return self.config.height


def _config(seed: int, duration_s: float, drones: int, width: int, height: int, clutter: bool,
            event_rate_scale: float, render_hz: int, drone_span_px: tuple[float, float],
            sensor: SensorConfig | None, family: str | None = None, sensor_name: str | None = None,
            **motion) -> SceneConfig:
    cfg = SceneConfig(seed=int(seed), duration_s=float(duration_s), drones=int(drones), width=int(width),
                      height=int(height), clutter=bool(clutter), event_rate_scale=float(event_rate_scale),
                      render_hz=int(render_hz), drone_span_px=(float(drone_span_px[0]), float(drone_span_px[1])),
                      sensor=sensor or SensorConfig(), **motion)
    if family is not None or sensor_name is not None:
        from dataclasses import replace

        from dataset.synth.families import family_overrides, sensor_preset

        if family is not None:
            cfg = replace(cfg, **family_overrides(family))
        if sensor_name is not None:
            cfg = replace(cfg, sensor=sensor_preset(sensor_name))
    return cfg.validate()


def generate_scene(*, seed: int, duration_s: float, drones: int, width: int = 1280, height: int = 720,
                   clutter: bool = True, event_rate_scale: float = 1.0, render_hz: int = 1000,
                   drone_span_px: tuple[float, float] = (16.0, 36.0), sensor: SensorConfig | None = None,
                   drone_speed_px_s: tuple[float, float] = (40.0, 260.0), dash_prob: float = 0.0,
                   dash_speed_px_s: tuple[float, float] = (2000.0, 20000.0), family: str | None = None,
                   sensor_name: str | None = None) -> Scene:
    """Simulates a scene in memory (for short scenes; use :func:`write_scene` for long ones).

    Args:
        seed: random seed; the same arguments give the same events, bit for bit.
        duration_s: length, s.
        drones: number of drones (targets 1..drones).
        width, height: sensor geometry, px.
        clutter: cars, pedestrians, birds, swaying trees (label 0).
        event_rate_scale: multiplies clutter and noise (2.5 gives about 1e6 events/s at 1280x720, docs/synth.md).
        render_hz: log-intensity render rate, Hz (>= 1000).
        drone_span_px: drone size range, px.
        sensor: pixel model parameters (thresholds, refractory period, noise); defaults when None.
        drone_speed_px_s, dash_prob, dash_speed_px_s: drone flight speeds and dashes (:class:`SceneConfig`).
        family: a scene family (:data:`dataset.synth.families.FAMILIES`); its values replace those given here
            (drone models, sizes, speeds, rotor rates, background, clutter amounts, sensor), the others apply.
        sensor_name: a named sensor (:data:`dataset.synth.families.SENSORS`: ``"clean"``, ``"noisy"``) that
            replaces ``sensor`` and the family's sensor.
    """
    cfg = _config(seed, duration_s, drones, width, height, clutter, event_rate_scale, render_hz, drone_span_px, sensor,
                  family, sensor_name,
                  drone_speed_px_s=tuple(map(float, drone_speed_px_s)), dash_prob=float(dash_prob),
                  dash_speed_px_s=tuple(map(float, dash_speed_px_s)))
    chunks = list(Simulator(cfg).chunks())
    ev = Events.concat([c.events for c in chunks])
    tag = np.concatenate([c.tag for c in chunks]) if chunks else np.zeros(0, np.int32)
    label, target, part = tag_labels(tag)
    return Scene(ev, label, target, part, _tables(chunks), cfg)


def _tables(chunks: list[Chunk]) -> dict[str, dict[str, np.ndarray]]:
    return {
        "gt_drones": {k: np.concatenate([c.drones[k] for c in chunks]) for k in DRONE_COLUMNS},
        "gt_parts": {k: np.concatenate([c.parts[k] for c in chunks]) for k in PART_COLUMNS},
    }


TABLE_DOC = {
    "gt_drones": "one row per drone in view per millisecond [t_us, t_us + 1000): centre cx, cy (px, mean over the ms), "
                 "velocity vx, vy (px/s), inclusive pixel box x0..x1, y0..y1 of every pixel the drone covers in the "
                 "ms, its event count, and its contrast factor (1 = full, 0 = faded out)",
    "gt_parts": "one row per drone part that fired in the millisecond: part 0 body, 1-4 rotors, 5-8 arms; centre "
                "cx, cy and radius_px (px), event count",
}


def write_scene(out_h5: str | os.PathLike, *, raw_out: str | os.PathLike | None = None, seed: int,
                duration_s: float, drones: int, width: int = 1280, height: int = 720, clutter: bool = True,
                event_rate_scale: float = 1.0, render_hz: int = 1000,
                drone_span_px: tuple[float, float] = (16.0, 36.0), sensor: SensorConfig | None = None,
                compression: str | None = "lzf", on_chunk: Callable[[int, int], None] | None = None,
                drone_speed_px_s: tuple[float, float] = (40.0, 260.0), dash_prob: float = 0.0,
                dash_speed_px_s: tuple[float, float] = (2000.0, 20000.0), family: str | None = None,
                sensor_name: str | None = None) -> dict:
    """Simulates a scene straight into an event file (and optionally a RAW EVT 3.0 file), in time chunks.

    Memory stays bounded by one chunk (100 ms of events) plus the truth tables. Both outputs appear only when
    complete (temporary names, then rename).

    Args:
        out_h5: the event file (labels ``label``, ``target``; tables ``gt_drones``, ``gt_parts``).
        raw_out: also write the same events as Prophesee RAW EVT 3.0 here.
        compression: event-file compression (``"lzf"``, ``"gzip"``, None).
        on_chunk: called as ``on_chunk(t_done_us, t_total_us)`` after each chunk (progress bars).
        Other arguments: as :func:`generate_scene`.

    Returns:
        A summary: path, raw path, events, labelled events, duration_s, rate_ev_per_s, seconds (wall), drones.
    """
    from dataset.eventfile import EventFileWriter

    cfg = _config(seed, duration_s, drones, width, height, clutter, event_rate_scale, render_hz, drone_span_px, sensor,
                  family, sensor_name,
                  drone_speed_px_s=tuple(map(float, drone_speed_px_s)), dash_prob=float(dash_prob),
                  dash_speed_px_s=tuple(map(float, dash_speed_px_s)))
    out_h5 = os.fspath(out_h5)
    if raw_out is not None and os.path.abspath(os.fspath(raw_out)) == os.path.abspath(out_h5):
        raise EsuavError("--raw and --out name the same file", path=out_h5)
    sim = Simulator(cfg)
    attrs = {"source": "esuav synth", "synth_version": SYNTH_VERSION, "synth_config": json.dumps(cfg.to_dict())}
    t_start = time.perf_counter()
    tables: list[Chunk] = []
    n_lab = 0
    if raw_out is not None:
        _check_raw(raw_out, cfg.width, cfg.height)
    # the RAW temporary is renamed only after the event file is complete, so both appear or neither does
    with (atomic_path(raw_out) if raw_out is not None else contextlib.nullcontext()) as raw_tmp, \
            EventFileWriter(out_h5, width=cfg.width, height=cfg.height, compression=compression,
                            labels=("label", "target"), attrs=attrs) as w:

        def stream() -> Iterator[Events]:
            nonlocal n_lab
            for c in sim.chunks():
                label, target, _ = tag_labels(c.tag)
                w.append(c.events, label=label, target=target)
                n_lab += int(np.count_nonzero(label))
                tables.append(Chunk(Events.empty(), np.zeros(0, np.int32), c.drones, c.parts))
                if on_chunk is not None:
                    on_chunk(int(c.events.t[-1]) if c.events.size else 0, sim.duration_us)
                yield c.events

        if raw_out is None:
            for _ in stream():
                pass
        else:
            _write_raw(raw_tmp, stream(), cfg.width, cfg.height, os.fspath(raw_out))
        tb = _tables(tables)
        for name, cols in tb.items():
            w.add_table(name, cols, doc=TABLE_DOC[name], units="t_us: us; positions, boxes and radii: px")
    n = w.n
    dur = sim.duration_us / 1e6
    return {
        "path": out_h5,
        "raw": None if raw_out is None else os.fspath(raw_out),
        "events": n,
        "labelled": n_lab,
        "duration_s": dur,
        "rate_ev_per_s": n / dur,
        "seconds": time.perf_counter() - t_start,
        "drones": [{"target": d.target, "span_px": round(d.span, 1), "model": d.model} for d in sim.drones],
        "family": cfg.family,
        "drone_rows": int(tb["gt_drones"]["t_us"].size),
    }


def _check_raw(raw_out, width: int, height: int) -> None:
    """Rejects a RAW output before anything is simulated or written."""
    raw_out = os.fspath(raw_out)
    try:
        import dataset.raw.evt3_encode  # noqa: F401
    except ImportError:
        raise EsuavError("RAW EVT 3.0 output needs dataset.raw.evt3_encode, which is not installed") from None
    if width > 2048 or height > 2048:
        raise EsuavError(f"RAW EVT 3.0 cannot hold a {width}x{height} sensor (at most 2048x2048)", path=raw_out)
    folder = os.path.dirname(os.path.abspath(raw_out))
    if not os.path.isdir(folder):
        raise EsuavError("output folder does not exist", path=folder)


def _write_raw(tmp: str, chunks: Iterator[Events], width: int, height: int, raw_out) -> None:
    """Streams the chunks as RAW EVT 3.0 into ``tmp`` (the temporary that :func:`write_scene` renames)."""
    from dataset.raw.evt3_encode import encode_evt3_to

    with open(tmp, "wb") as f:
        encode_evt3_to(f, chunks, width=width, height=height, path=raw_out)


def cache_dir() -> pathlib.Path:
    """Where generated demo scenes are kept: ``$ESUAV_CACHE`` or ``~/.cache/esuav``."""
    env = os.environ.get("ESUAV_CACHE")
    return pathlib.Path(env) if env else pathlib.Path.home() / ".cache" / "esuav"


def demo_recording() -> pathlib.Path:
    """The built-in demo scene (seed 7, 10 s, 3 drones, 1280x720), generated on first use and then cached.

    Generation takes some seconds once; the file is written under a temporary name and renamed, so concurrent
    callers and interrupted runs never see a partial file.
    """
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise EsuavError(f"cannot create the cache folder ({e.strerror})", path=folder) from None
    path = folder / f"demo-v{SYNTH_VERSION}-seed{DEFAULT_SEED}.h5"
    if not path.exists():
        write_scene(path, seed=DEFAULT_SEED, duration_s=DEMO_DURATION_S, drones=DEMO_DRONES)
    return path
