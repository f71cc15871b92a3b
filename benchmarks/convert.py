"""``esuav convert`` end to end on one core: lzf chunks encoded by dataset.lzf beside h5py's own lzf filter.

Each row is a fresh process pinned to one core (``ESUAV_DECODE_THREADS=1``), output in /dev/shm (no disk in
the figure), best of ``--repeat`` interleaved runs; CPU time and peak RSS are that child's own
(``os.wait4``). Rows:

* ``ours lzf``: ``esuav convert IN OUT`` as shipped (:mod:`dataset.lzf` encodes the chunks);
* ``h5py lzf``: the same command with ``dataset.eventfile.OWN_LZF = False`` (h5py's filter compresses);
* ``no compression``: ``--compression none``, the writer without compression (a floor for any lzf);
* ``esuav info``: decoding alone plus start-up (the floor of any convert);
* ``start-up``: ``esuav convert`` of the 0.6 MB driving clip (219,596 events: imports, Numba cache loads,
  the output file's creation; its own events cost ~10 ms), the start-up subtracted from the convert rows;
* ``info start-up``: ``esuav info`` of the same clip, subtracted from the ``esuav info`` row.

Mev/s wall and CPU include the start-up (whole process); ``Mev/s CPU less start-up`` subtracts the matching
start-up row's CPU. B/event is the output file size per event (the raw columns take 13), ``ratio`` the share
of the uncompressed columns it keeps. Inputs are decode.py's EVT 3.0 streams (sky, real, dense; ``--events``
each, written under ``--dir``, default /tmp/esuav_bench, only the streams named by ``--streams``;
``--delete`` removes the inputs this run wrote when it ends).

    python benchmarks/convert.py [--events 20000000] [--repeat 3] [--streams sky,real,dense] [--dir D] [--delete]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.decode import REAL, STEP, Idle, dense_chunks, sky_base, sky_chunks, tiled  # noqa: E402
from dataset.raw.evt3_encode import write_evt3  # noqa: E402

H5PY_LZF = ("import sys; import dataset.eventfile as E; E.OWN_LZF = False; from dataset.cli import main; "
            "sys.exit(main(sys.argv[1:]))")


def run(cmd: list[str], env: dict, cpu: int) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MiB) of one child pinned to core ``cpu``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))
    err = proc.stderr.read()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} failed: {err.decode(errors='replace')}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--events", type=int, default=20_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_bench")
    ap.add_argument("--streams", default="sky,real,dense")
    ap.add_argument("--delete", action="store_true", help="remove the input files this run wrote when done")
    args = ap.parse_args()
    names = args.streams.split(",")
    written: list[Path] = []
    out_dir = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(args.dir)
    out = out_dir / f".esuav_bench_convert_{os.getpid()}.h5"
    try:
        files = inputs(Path(args.dir), args.events, names, written)
        return measure(args, names, files, out)
    finally:
        out.unlink(missing_ok=True)  # a failed row leaves it
        if args.delete:
            for path in written:
                path.unlink(missing_ok=True)


def inputs(d: Path, n: int, names: list[str], written: list[Path]) -> dict[str, Path]:
    """The EVT 3.0 inputs named (decode.py's streams, same file names), written only when missing (the
    paths written are appended to ``written``)."""
    d.mkdir(parents=True, exist_ok=True)
    files = {"real": d / f"bench_{n}_evt3.raw", "sky": d / f"sky_{n}_evt3.raw", "dense": d / f"dense_{n}_evt3.raw"}
    out = {}
    for name in names:
        path = files[name]
        if not path.exists():
            if name == "real":
                ev = tiled(n)
                chunks = (ev.slice(s, s + STEP) for s in range(0, ev.size, STEP))
            elif name == "sky":
                chunks = sky_chunks(sky_base(d), n)
            else:
                chunks = dense_chunks(n)
            written.append(path)
            write_evt3(path, chunks, width=1280, height=720)
        out[name] = path
    return out


def measure(args, names: list[str], files: dict[str, Path], out: Path) -> int:
    env = dict(os.environ, PYTHONPATH=str(REPO), ESUAV_DECODE_THREADS="1")
    cpu = min(os.sched_getaffinity(0))
    cli = [sys.executable, "-m", "dataset.cli"]
    print(f"load average {open('/proc/loadavg').read().split()[:3]}, {len(os.sched_getaffinity(0))} cores; "
          f"one core ({cpu}), best of {args.repeat}")
    clip = str(REAL / "driving_evt3_1280x720.raw")
    for name in names:
        src = files[name]
        n = args.events
        rows = {
            "ours lzf": cli + ["convert", str(src), str(out)],
            "h5py lzf": [sys.executable, "-c", H5PY_LZF, "convert", str(src), str(out)],
            "no compression": cli + ["convert", str(src), str(out), "--compression", "none"],
            "esuav info": cli + ["info", str(src)],
            "start-up": cli + ["convert", clip, str(out)],
            "info start-up": cli + ["info", clip],
        }
        for cmd in rows.values():  # Numba caches warm, files in the page cache
            run(cmd, env, cpu)
        best: dict[str, tuple] = {}
        size: dict[str, int] = {}
        idle = Idle()
        for _ in range(args.repeat):
            for label, cmd in rows.items():
                r = run(cmd, env, cpu)
                if label not in best or r[1] < best[label][1]:
                    best[label] = r
                if out.exists():
                    size[label] = out.stat().st_size
                    out.unlink()
        starts = ("start-up", "info start-up")
        print(f"\n{src.name} ({n} events, {src.stat().st_size / n:.2f} B/event in):")
        print(f"  {'':16} {'wall s':>7} {'CPU s':>7} {'Mev/s wall':>11} {'Mev/s CPU':>10} "
              f"{'less start-up':>14} {'peak MiB':>9} {'B/event':>8} {'ratio':>6}")
        for label, (wall, cpu_s, rss) in best.items():
            start_cpu = best["info start-up" if label == "esuav info" else "start-up"][1]
            rate = f"{n / (cpu_s - start_cpu) / 1e6:14.1f}" if label not in starts else f"{'':>14}"
            if label in size and label not in starts:
                tail = f"{size[label] / n:8.2f} {size[label] / n / 13:6.3f}"
            else:
                tail = f"{'':>8} {'':>6}"
            mev = f"{n / wall / 1e6:11.1f} {n / cpu_s / 1e6:10.1f}" if label not in starts else f"{'':>11} {'':>10}"
            print(f"  {label:16} {wall:7.2f} {cpu_s:7.2f} {mev} {rate} {rss:9.0f} {tail}")
        print(f"  (CPU idle during the runs {idle.share() * 100:.0f} %)")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
