"""Synthetic scenes: generation speed and memory, and event statistics next to the real recordings.

    python benchmarks/synth.py [--duration 10] [--dense-duration 5] [--dense-scale 2.5] [--skip-speed]

Speed: ``write_scene`` of the default scene (1280x720, seed 7, 3 drones) for ``--duration`` s and of the dense
scene (``event_rate_scale = --dense-scale``; 2.5 gives about 1e6 ev/s); next to the baseline measured in the same
run: writing the same number of uniformly sprinkled, pre-sorted events with ``write_event_file`` (the I/O floor).
Prints wall and CPU seconds, events generated per second, and peak resident memory.

Statistics, the same estimators for synthetic and real recordings (decoded with ``dataset.readers``):
event rate (ev/s and ev/px/s), ON fraction, and the isolated-event rate: events with no event at any of the 8
neighbouring pixels within +-``--iso-us`` us, per pixel per second (an upper bound on background activity;
in dense real clips signal events can be isolated too).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset.eventfile import write_event_file  # noqa: E402
from dataset.events import Events  # noqa: E402
from dataset.readers import open_recording  # noqa: E402
from dataset.synth import generate_scene, write_scene  # noqa: E402

REAL = Path(os.environ.get("ESUAV_REAL_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@njit(cache=True, nogil=True)
def _supported(x, y, t, width, height, dt, reverse):
    """For each event: did one of its 8 neighbours fire within dt before it (or after, when reverse)?"""
    n = t.shape[0]
    last = np.full((height, width), -(1 << 60), np.int64)
    out = np.zeros(n, np.bool_)
    for k in range(n):
        i = n - 1 - k if reverse else k
        xi, yi = np.int64(x[i]), np.int64(y[i])
        ti = -t[i] if reverse else t[i]
        for dy in range(-1, 2):
            yy = yi + dy
            if yy < 0 or yy >= height:
                continue
            for dx in range(-1, 2):
                xx = xi + dx
                if (dx == 0 and dy == 0) or xx < 0 or xx >= width:
                    continue
                if ti - last[yy, xx] <= dt:
                    out[i] = True
        last[yi, xi] = ti
    return out


def stats(ev: Events, width: int, height: int, iso_us: int) -> dict:
    dur = max(int(ev.t[-1]) - int(ev.t[0]), 1) / 1e6
    sup = _supported(ev.x, ev.y, ev.t, width, height, iso_us, False) | _supported(ev.x, ev.y, ev.t, width, height,
                                                                                  iso_us, True)
    iso = ~sup
    return {
        "events": ev.size,
        "duration_s": dur,
        "rate_ev_s": ev.size / dur,
        "rate_ev_px_s": ev.size / dur / (width * height),
        "on_fraction": float(ev.p.mean()),
        "isolated_fraction": float(iso.mean()),
        "isolated_hz_px": float(iso.sum()) / dur / (width * height),
        "isolated_on_fraction": float(ev.p[iso].mean()) if iso.any() else float("nan"),
    }


def print_stats(name: str, s: dict) -> None:
    print(f"{name:<34} {s['events']:>9d} {s['duration_s'] * 1e3:>9.1f} {s['rate_ev_s']:>11.3g} "
          f"{s['rate_ev_px_s']:>9.3g} {s['on_fraction']:>6.3f} {s['isolated_fraction']:>6.3f} "
          f"{s['isolated_hz_px']:>9.3g} {s['isolated_on_fraction']:>6.3f}")


def speed(duration: float, dense_duration: float, dense_scale: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        generate_scene(seed=7, duration_s=0.01, drones=1)  # compile / load the kernels
        rows = []
        for label, dur, scale in (("default", duration, 1.0), (f"dense x{dense_scale:g}", dense_duration, dense_scale)):
            c0, w0 = time.process_time(), time.perf_counter()
            s = write_scene(Path(tmp) / f"{label.split()[0]}.h5", seed=7, duration_s=dur, drones=3,
                            event_rate_scale=scale)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            rows.append((label, dur, s["events"], s["rate_ev_per_s"], wall, cpu, peak_rss_mib()))
            # baseline: the same number of events, sprinkled and written (I/O and sorting floor)
            rng = np.random.default_rng(0)
            n = s["events"]
            c0, w0 = time.process_time(), time.perf_counter()
            t = np.sort(rng.integers(0, int(dur * 1e6), n))
            ev = Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n), t, rng.integers(0, 2, n))
            write_event_file(Path(tmp) / "base.h5", ev, width=1280, height=720, label=np.zeros(n, np.uint8),
                             target=np.zeros(n, np.int32))
            del ev, t
            rows.append((f"  baseline: sprinkle+write {label}", dur, n, n / dur, time.perf_counter() - w0,
                         time.process_time() - c0, peak_rss_mib()))
    print(f"{'scene':<36} {'sim s':>6} {'events':>10} {'ev/s (scene)':>13} {'wall s':>7} {'cpu s':>7} "
          f"{'gen ev/s':>10} {'peak MiB':>9}")
    for label, dur, n, rate, wall, cpu, rss in rows:
        print(f"{label:<36} {dur:>6.1f} {n:>10d} {rate:>13.3g} {wall:>7.2f} {cpu:>7.2f} {n / wall:>10.3g} {rss:>9.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--dense-duration", type=float, default=5.0)
    ap.add_argument("--dense-scale", type=float, default=2.5)
    ap.add_argument("--stats-duration", type=float, default=2.0)
    ap.add_argument("--iso-us", type=int, default=5000)
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args()
    if not args.skip_speed:
        speed(args.duration, args.dense_duration, args.dense_scale)
        print()
    print(f"isolated = no event at the 8 neighbours within +-{args.iso_us} us")
    print(f"{'recording':<34} {'events':>9} {'span ms':>9} {'ev/s':>11} {'ev/px/s':>9} {'ON':>6} {'iso':>6} "
          f"{'iso Hz/px':>9} {'isoON':>6}")
    for name, kw in (("synth default (seed 7)", {}), ("synth no clutter", {"clutter": False}),
                     ("synth dense x2.5", {"event_rate_scale": 2.5})):
        sc = generate_scene(seed=7, duration_s=args.stats_duration, drones=3, **kw)
        print_stats(name, stats(sc.events, 1280, 720, args.iso_us))
        bg = sc.label == 0
        print_stats("  of which label 0", stats(sc.events.take(np.nonzero(bg)[0]), 1280, 720, args.iso_us))
    for f in ("driving_evt3_1280x720.raw", "spinner_evt2.raw", "ncars_obj_004397_td.dat"):
        path = REAL / f
        if not path.exists():
            print(f"{f:<34} (missing)")
            continue
        rec = open_recording(path)
        ev = Events.concat(list(rec.chunks()))
        o = np.argsort(ev.t, kind="stable")
        ev = ev.take(o)
        print_stats(f"real {f}", stats(ev, rec.info.width, rec.info.height, args.iso_us))


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
