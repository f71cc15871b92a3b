"""Peak memory of ``esuav convert`` is flat in file size: the same command on EVT 3.0 files of 1x, 10x and
40x the chunk size, each conversion in a fresh process, peak RSS read from ``getrusage(RUSAGE_CHILDREN)``.

Inputs are the real driving clip tiled in time (see decode.py), written under ``--dir`` (default
/tmp/esuav_bench), never in the repository.

    python benchmarks/convert_memory.py [--chunk 1048576]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def child(src: str, out: str, chunk: int) -> None:
    """Runs one conversion as a subprocess and prints its peak RSS (MiB) and wall time (s)."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "convert", src, out, "--chunk", str(chunk)],
                       cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        sys.exit(r.returncode)
    print(f"{resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024:.1f} {wall:.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--chunk", type=int, default=1 << 20)
    ap.add_argument("--dir", default="/tmp/esuav_bench")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], int(args.child[2]))
        return 0
    from dataset.raw.evt3_encode import write_evt3
    from benchmarks.decode import tiled

    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    print(f"{'events':>10} {'x chunk':>8} {'input MB':>9} {'output MB':>10} {'peak RSS MiB':>13} {'wall s':>7}")
    for mult in (1, 10, 40):
        n = mult * args.chunk
        src = d / f"conv_{n}_evt3.raw"
        if not src.exists():
            ev = tiled(n)
            write_evt3(src, (ev.slice(s, s + (1 << 22)) for s in range(0, n, 1 << 22)), width=1280, height=720)
        out = d / f"conv_{n}.h5"
        r = subprocess.run([sys.executable, __file__, "--child", str(src), str(out), str(args.chunk)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            print(r.stderr, file=sys.stderr)
            return r.returncode
        rss, wall = r.stdout.split()
        print(f"{n:10d} {mult:8d} {src.stat().st_size / 1e6:9.1f} {out.stat().st_size / 1e6:10.1f} "
              f"{float(rss):13.1f} {float(wall):7.2f}")
        out.unlink()
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
