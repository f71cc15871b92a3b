"""Time to list a dataset folder in dataset mode (``esuav annotate DIR``), beside a baseline in the same run.

    python benchmarks/dataset_open.py [--sequences 50] [--events 200000] [--dir /tmp/esuav_dataset_open]

Builds (once, cached in --dir) a dataset of --sequences sequences, each a ``recording.h5`` of --events events
with a ``project.json`` of two trackers; a third of them also exported (``labels.h5``, ``meta.json`` and the
project's export summary), one broken (``project.json`` not JSON). Then times, best of --repeat:

* ``list``: :func:`annotator.dataset_mode.list_dataset` (what the Dataset tab shows: status, UAVs, labelled
  events, problems) -- the target is under 2 s for 50 sequences;
* baseline ``find``: :func:`dataset.build.find_sequences` on the same folder (the folder walk alone);
* ``first open``: opening the first sequence in the annotator model (``annotator.dataset_mode.open_entry``),
  which the page waits for once.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def build(root: Path, n: int, n_events: int) -> None:
    from dataset.eventfile import write_event_file
    from dataset.events import Events

    rng = np.random.default_rng(0)
    for i in range(n):
        d = root / f"seq{i:03d}"
        d.mkdir(parents=True)
        t = np.sort(rng.integers(0, 2_000_000, n_events)).astype(np.int64)
        ev = Events(rng.integers(0, 640, n_events).astype(np.uint16), rng.integers(0, 480, n_events).astype(np.uint16),
                    t, rng.integers(0, 2, n_events).astype(np.uint8))
        write_event_file(d / "recording.h5", ev, width=640, height=480)
        trs = [{"id": k, "target": k, "seed": {"t_us": 1000 * k, "x": 100.0 * k, "y": 100.0}, "end_us": None}
               for k in (1, 2)]
        extra = {}
        if i % 3 == 0:
            extra = {"export": {"labels": "labels.h5", "n_labelled": 1234, "n_uavs": 2}}
            shutil.copy(d / "recording.h5", d / "labels.h5")
            (d / "meta.json").write_text(json.dumps({"motion": ["hovering"]}))
        (d / "project.json").write_text(json.dumps({"recording": "recording.h5", "trackers": trs, "extra": extra}))
    (root / f"seq{n - 1:03d}" / "project.json").write_text("{broken")


def best(fn, repeat: int) -> tuple[float, object]:
    out, dt = None, float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        dt = min(dt, time.perf_counter() - t)
    return dt, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sequences", type=int, default=50)
    ap.add_argument("--events", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_dataset_open")
    args = ap.parse_args()
    root = Path(args.dir) / f"n{args.sequences}_e{args.events}"
    if not root.is_dir():
        build(root, args.sequences, args.events)

    from annotator.dataset_mode import list_dataset, open_entry
    from dataset.build import find_sequences

    tracemalloc.start()
    t_list, entries = best(lambda: list_dataset(root), args.repeat)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    t_find, seqs = best(lambda: find_sequences(root), args.repeat)
    t = time.perf_counter()
    ann = open_entry(next(e for e in entries if e.openable))
    t_open = time.perf_counter() - t
    n_ev = ann.source.n_events
    ann.close()
    st = {s: sum(1 for e in entries if e.status == s) for s in ("not started", "in progress", "reviewed")}
    print(f"{len(entries)} sequences ({sum(1 for e in entries if e.problem)} with a problem; {st}), "
          f"{args.events} events each")
    print(f"list (dataset mode):     {t_list * 1e3:8.1f} ms  (best of {args.repeat}; peak traced {peak / 1e6:.2f} MB)")
    print(f"baseline find_sequences: {t_find * 1e3:8.1f} ms  ({len(seqs)} sequences)")
    print(f"first open:              {t_open * 1e3:8.1f} ms  ({n_ev} events, {n_ev / max(t_open, 1e-9) / 1e6:.1f} Mev/s)")
    print(f"target: list under 2 s -> {'met' if t_list < 2.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
