"""Throughput of the detection metrics (Pd, Fa, Acc, IoU) over a large synthetic pair of event files.

    python benchmarks/eval.py [--events 50000000] [--dir /tmp/esuav_eval_bench] [--compression lzf|none]

Writes (once, reused afterwards) a 1280x720 ground-truth file (labels/label, labels/target: 3 drones, 1 % UAV
events) and a prediction file (labels/score) of the same events, then prints events/s and peak memory of:

* ``kernel``: the streaming counter (eval.detection) over the arrays already in memory, 1 Mi-event chunks;
* ``numpy baseline``: a plain numpy pass over the same arrays computing the easy part only (TP/FP/FN/TN and
  the per-event 50 ms bin index with a bincount), no Pd table, no connected components;
* ``evaluate(check=count)`` / ``evaluate(check=full)``: the whole API from the files (HDF5 reads, lzf
  decompression, and for ``full`` the comparison of the prediction's x, y, t), tracking off;
* ``evaluate + tracking``: the same with MOTA/IDF1 from event-derived tracks.

All on one core (Numba kernels are single-threaded; h5py decompresses on the calling thread).
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc

import sys

import numpy as np

# this script is called eval.py: keep its folder off sys.path so that ``eval`` is the package
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from dataset.eventfile import EventFile, EventFileWriter  # noqa: E402
from dataset.events import Events  # noqa: E402
from eval import count_arrays, evaluate  # noqa: E402

W, H = 1280, 720


def generate(d: str, n: int, compression: str | None, chunk: int = 1 << 22) -> tuple[str, str]:
    gt, pred = (os.path.join(d, f"{k}_{n}_{compression or 'none'}.h5") for k in ("gt", "pred"))
    if os.path.exists(gt) and os.path.exists(pred):
        return gt, pred
    os.makedirs(d, exist_ok=True)
    rng = np.random.default_rng(0)
    rate = 20e6  # events/s
    t_next = 0
    with EventFileWriter(gt, width=W, height=H, labels=("label", "target"), compression=compression) as wg, \
            EventFileWriter(pred, width=W, height=H, labels=("score",),
                                 compression=compression) as wp:
        for s in range(0, n, chunk):
            m = min(chunk, n - s)
            t = t_next + np.cumsum(rng.exponential(1e6 / rate, m)).astype(np.int64)
            t_next = int(t[-1])
            x = rng.integers(0, W, m).astype(np.uint16)
            y = rng.integers(0, H, m).astype(np.uint16)
            tg = np.zeros(m, np.int32)
            uav = rng.random(m) < 0.01
            tg[uav] = rng.integers(1, 4, int(uav.sum()))
            for k in (1, 2, 3):  # drones: small blobs drifting across the sensor
                sel = tg == k
                ts = t[sel] / 1e6
                x[sel] = ((200 * k + 100 * ts) % (W - 20) + rng.integers(0, 16, sel.sum())).astype(np.uint16)
                y[sel] = ((150 * k + 40 * ts) % (H - 20) + rng.integers(0, 16, sel.sum())).astype(np.uint16)
            lab = (tg > 0).astype(np.uint8)
            score = np.where(lab == 1, rng.uniform(0.6, 1.0, m), rng.uniform(0.0, 0.9005, m)).astype(np.float32)
            ev = Events(x, y, t, rng.integers(0, 2, m).astype(np.uint8))
            wg.append(ev, label=lab, target=tg)
            wp.append(ev, score=score)
    return gt, pred


def numpy_baseline(x, y, t, lab, tg, score, bin_us=50_000, chunk=1 << 20):
    tp = fp = fn = 0
    per_bin = None
    for s in range(0, t.size, chunk):
        g = lab[s:s + chunk] != 0
        p = score[s:s + chunk] >= 0.9
        tp += int(np.count_nonzero(g & p))
        fp += int(np.count_nonzero(~g & p))
        fn += int(np.count_nonzero(g & ~p))
        b = (t[s:s + chunk] - t[0]) // bin_us
        c = np.bincount(b[~g & p] - b[0], minlength=1)
        per_bin = c if per_bin is None else per_bin  # keep the work, discard the result
    return tp, fp, fn


def timed(label, n, fn):
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"{label:32s} {n / dt / 1e6:8.1f} Mev/s  {dt:7.2f} s   peak traced {peak / 2**20:8.1f} MiB")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--events", type=int, default=50_000_000)
    ap.add_argument("--dir", default="/tmp/esuav_eval_bench")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    a = ap.parse_args()
    t0 = time.perf_counter()
    gt, pred = generate(a.dir, a.events, None if a.compression == "none" else a.compression)
    print(f"files: {gt}, {pred} ({(os.path.getsize(gt) + os.path.getsize(pred)) / 2**30:.2f} GiB, "
          f"ready in {time.perf_counter() - t0:.1f} s)")
    # warm the kernels (all of them, tracking included) on a tiny pair of the same kind
    tiny = generate(os.path.join(a.dir, "warm"), 100_000, None if a.compression == "none" else a.compression)
    evaluate([tiny], check="full", tracking=True)
    n = a.events
    for _ in range(a.repeat):
        timed("evaluate(check=count)", n, lambda: evaluate([(gt, pred)], check="count", tracking=False))
    r = timed("evaluate(check=full)", n, lambda: evaluate([(gt, pred)], check="full", tracking=False))
    timed("evaluate + tracking", n, lambda: evaluate([(gt, pred)], check="count", tracking=True))
    m = r.metrics
    print(f"  metrics: Pd {m['pd']:.4f} Acc {m['acc']:.4f} IoU {m['iou']:.4f} Fa {m['fa']:.3e} "
          f"(official {m['fa_evuav_official']:.3e}, event-rate {m['fa_event_rate']:.3e})")
    print(f"  process max RSS after the file passes: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    with EventFile(gt) as g, EventFile(pred) as p:
        e = g.read()
        lab, tg = g.read_labels("label"), g.read_labels("target")
        score = p.read_labels("score")
    print(f"arrays in memory: {n} events")
    for _ in range(a.repeat):
        c = timed("kernel (count_arrays)", n, lambda: count_arrays(e.x, e.y, e.t, lab, tg, score, width=W, height=H))
        b = timed("numpy baseline (counts + bins)", n, lambda: numpy_baseline(e.x, e.y, e.t, lab, tg, score))
    assert (c.tp, c.fp, c.fn) == b


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
