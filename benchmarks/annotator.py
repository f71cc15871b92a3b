"""Annotator speed: time to first view, view after a timeline move, re-propagation after a mid-recording edit.

    python benchmarks/annotator.py [--events 100e6] [--rate 2e6] [--out /tmp/esuav_bench_annot.h5]

Generates (once, cached at --out) an indexed 1280x720 event file of uniform background activity plus three
moving Gaussian drones, then measures, server side:

* time to first view: ``Annotation.open`` of the file + the first 33 ms view rendered and PNG-encoded
  (target < 2 s at >= 100 M events), next to the baseline of just opening the HDF5 file;
* view after a timeline move: render + PNG encode of a 33 ms window at 1280x720 at random times (target
  < 50 ms): the indexed-colour path the app sends (``annotator.indexed``) and the RGB path, alternating at the
  same times, next to the baseline of only reading that window's events;
* re-propagation: trackers seeded at 1 s and propagated to the end; then an edit (cut of one tracker) in the
  middle; the time to bring the labels up to date again, next to the full propagation from scratch.

Prints events/s and the peak resident memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dataset.eventfile import EventFile, EventFileWriter  # noqa: E402
from dataset.events import Events  # noqa: E402

W, H = 1280, 720
DRONES = ((200.0, 300.0, 15.0, 2.0), (900.0, 200.0, -10.0, 3.0), (600.0, 500.0, 5.0, -4.0))  # x0, y0, vx, vy px/s


def drone_xy(k: int, t_us):
    x0, y0, vx, vy = DRONES[k]
    t = np.asarray(t_us, np.float64) * 1e-6
    return x0 + vx * t + 20 * np.sin(0.3 * t + k), y0 + vy * t


def generate(path: Path, n_events: int, rate: float, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    per_s = int(rate)
    n_sec = int(np.ceil(n_events / per_s))
    t0 = time.perf_counter()
    with EventFileWriter(path, width=W, height=H) as w:
        for s in range(n_sec):
            n = min(per_s, n_events - s * per_s)
            t = np.sort(rng.integers(s * 1_000_000, (s + 1) * 1_000_000, n))
            x = rng.integers(0, W, n)
            y = rng.integers(0, H, n)
            drone = rng.random(n) < 0.03  # 3 % of the events come from the drones
            k = rng.integers(0, len(DRONES), n)
            for j in range(len(DRONES)):
                sel = drone & (k == j)
                cx, cy = drone_xy(j, t[sel])
                x[sel] = np.clip(np.round(cx + rng.normal(0, 2.0, sel.sum())), 0, W - 1)
                y[sel] = np.clip(np.round(cy + rng.normal(0, 2.0, sel.sum())), 0, H - 1)
            w.append(Events.from_arrays(x, y, t, rng.integers(0, 2, n)))
            print(f"\r  generating {path.name}: {(s + 1) * per_s / 1e6:.0f} M events", end="", flush=True)
    print(f"\n  generated {n_events / 1e6:.0f} M events in {time.perf_counter() - t0:.1f} s")


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=float, default=100e6)
    ap.add_argument("--rate", type=float, default=2e6, help="events/s of the generated recording")
    ap.add_argument("--out", default="/tmp/esuav_bench_annot.h5")
    ap.add_argument("--moves", type=int, default=40)
    ap.add_argument("--propagate-s", type=float, default=20.0, help="seconds of recording to propagate over")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".numba_cache"))
    path = Path(args.out)
    n_events = int(args.events)
    if not path.exists() or EventFile(path).n_events != n_events:
        generate(path, n_events, args.rate)
    for p in (path.with_name(path.name + ".esuav.json"), path.with_name(path.name + ".bench.json")):
        if p.exists():
            p.unlink()

    from annotator.model import Annotation
    from annotator.render import encode_png

    # warm the Numba kernels on a tiny file (compile / cache load is not what is measured)
    tiny = Path("/tmp/esuav_bench_tiny.h5")
    with EventFileWriter(tiny, width=W, height=H) as w:
        w.append(Events.from_arrays(np.arange(1000) % W, np.arange(1000) % H, np.arange(1000) * 100, np.ones(1000)))
    a = Annotation.open(tiny, project=Path("/tmp/esuav_bench_tiny.json"))
    a.add_seed(t_us=100, x=10.0, y=10.0)
    a.propagate().wait()
    encode_png(a.render(0, 33_000))
    a.close()

    print(f"recording: {path} ({n_events / 1e6:.0f} M events, {W}x{H}, {args.rate / 1e6:.1f} Mev/s)")
    # -- time to first view -----------------------------------------------------------------------------
    t = time.perf_counter()
    ef = EventFile(path)
    base_open = time.perf_counter() - t
    ef.close()
    t = time.perf_counter()
    ann = Annotation.open(path, project=path.with_name(path.name + ".bench.json"))
    img = ann.render(ann.source.t_start_us, 33_000)
    png = encode_png(img)
    first = time.perf_counter() - t
    print(f"time to first view: {first * 1e3:.0f} ms (target < 2000 ms)  [baseline: open HDF5 only "
          f"{base_open * 1e3:.0f} ms]  png {len(png) / 1e3:.0f} kB")

    # -- view after a timeline move ---------------------------------------------------------------------
    rng = np.random.default_rng(1)
    src = ann.source
    times = rng.integers(src.t_start_us, src.t_end_us - 33_000, args.moves)
    read_ms, view_ms, n_win = [], [], []
    for t_us in times:
        t = time.perf_counter()
        ev = src.read(*src.index_range(int(t_us), int(t_us) + 33_000))
        read_ms.append((time.perf_counter() - t) * 1e3)
        n_win.append(ev.size)
    from annotator.indexed import encode_png_indexed

    idx_ms, sizes = [], []
    buf = None
    for t_us in times:  # the two renderers alternate, so that load on the machine hits both alike
        t = time.perf_counter()
        encode_png(ann.render(int(t_us), 33_000))
        view_ms.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        buf = ann.render_indexed(int(t_us), 33_000, out=buf)
        sizes.append(len(encode_png_indexed(buf)))
        idx_ms.append((time.perf_counter() - t) * 1e3)
    print(f"view after a timeline move (33 ms window, {np.mean(n_win) / 1e3:.0f} k events, 1280x720), same times:")
    print(f"  indexed colour + palette PNG (what the app sends): median {np.median(idx_ms):.1f} ms, "
          f"p95 {np.percentile(idx_ms, 95):.1f} ms, {np.mean(sizes) / 1e3:.0f} kB (target < 50 ms)")
    print(f"  RGB render + RGB PNG (level 1): median {np.median(view_ms):.1f} ms, p95 {np.percentile(view_ms, 95):.1f} ms")
    print(f"  [baseline: read the window only, median {np.median(read_ms):.1f} ms]")

    # -- re-propagation after a mid-recording edit ------------------------------------------------------
    t_seed = src.t_start_us + 1_000_000
    until = src.t_start_us + int(args.propagate_s * 1e6)
    ids = []
    for k in range(len(DRONES)):
        x, y = drone_xy(k, t_seed)
        ids.append(ann.add_seed(t_us=t_seed, x=float(x), y=float(y)))
    ann.wait()
    t = time.perf_counter()
    ann.propagate(until_us=until).wait()
    full = time.perf_counter() - t
    n_prop = src.index_range(t_seed, until)
    n_prop = n_prop[1] - n_prop[0]
    t_edit = (t_seed + until) // 2
    t = time.perf_counter()
    ann.delete_from(ids[0], t_edit)
    ann.wait()
    re = time.perf_counter() - t
    n_re = src.index_range(t_edit, until)
    n_re = n_re[1] - n_re[0]
    print(f"full propagation {args.propagate_s - 1:.0f} s of recording ({n_prop / 1e6:.1f} M events, 3 trackers): "
          f"{full:.2f} s, {n_prop / full / 1e6:.1f} Mev/s")
    print(f"re-propagation after an edit at {(t_edit - src.t_start_us) / 1e6:.1f} s: {re:.2f} s "
          f"({n_re / 1e6:.1f} M events from the checkpoint, {n_re / max(re, 1e-9) / 1e6:.1f} Mev/s; "
          f"{full / max(re, 1e-9):.1f}x faster than from the start)")
    print(f"labelled events: {ann.total_labelled():,}; peak memory {peak_mb():.0f} MB")
    ann.close()
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
