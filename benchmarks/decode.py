"""Decoder throughput: ours vs expelliarmus on the same >= 20 M-event EVT 3.0, EVT 2.0 and DAT files.

The files are the real Gen4.1 driving clip (219,596 events) tiled in time until they hold ``--events`` events,
re-encoded by our encoders (EVT 3.0 with vector words), so the word statistics are a real sensor's. They are
written under ``--dir`` (default /tmp/esuav_bench), never in the repository, and reused when present.

Ours: ``open_recording(path).chunks(1 << 20)`` (streaming, default chunk size), every chunk touched and
discarded; then the peak RSS of one full read by each, in fresh processes. EVT 3.0 is measured twice, with the default threads (2 on a machine with 2 or more cores:
dataset/raw/evt3_parallel.py) and with ``threads=1``. expelliarmus: ``Wizard(encoding).read(path)`` (one structured array). Best of ``--repeat`` runs each,
interleaved, in this process. Prints events/s and the ratio; timestamps are compared too.

    python benchmarks/decode.py [--events 20000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dataset.events import Events  # noqa: E402
from dataset.raw.evt2_encode import dat_header, encode_dat, encode_evt2, raw_header, write_words  # noqa: E402
from dataset.raw.evt3_encode import write_evt3  # noqa: E402
from dataset.readers import open_recording  # noqa: E402

REAL = Path(os.environ.get("ESUAV_REAL_DATA", REPO.parent / "shared" / "data" / "real"))


def tiled(n_target: int, wrap_dat: bool = False) -> Events:
    """The driving clip repeated back to back in time (x, y, p unchanged) up to ``n_target`` events."""
    base = Events.concat(list(open_recording(REAL / "driving_evt3_1280x720.raw").chunks()))
    t = base.t - base.t[0]
    span = int(t[-1]) + 1
    reps = -(-n_target // base.size)
    k = np.repeat(np.arange(reps, dtype=np.int64), base.size)
    ev = Events(np.tile(base.x, reps), np.tile(base.y, reps), np.tile(t, reps) + k * span + 1_000_000,
                np.tile(base.p, reps))
    return ev.slice(0, n_target)


def make_files(d: Path, n: int) -> dict[str, Path]:
    d.mkdir(parents=True, exist_ok=True)
    files = {"evt3": d / f"bench_{n}_evt3.raw", "evt2": d / f"bench_{n}_evt2.raw", "dat": d / f"bench_{n}.dat"}
    if all(p.exists() for p in files.values()):
        return files
    ev = tiled(n)
    step = 1 << 22
    write_evt3(files["evt3"], (ev.slice(s, s + step) for s in range(0, ev.size, step)), width=1280, height=720)
    write_words(files["evt2"], raw_header("2.0", 1280, 720), encode_evt2(ev))
    write_words(files["dat"], dat_header(1280, 720), encode_dat(ev))
    return files


def ours(path: Path, threads: int | None = None) -> tuple[int, int, int]:
    rec = open_recording(path, **({} if threads is None else {"threads": threads}))
    n, t_last, xs = 0, 0, 0
    for c in rec.chunks(1 << 20):
        n += c.size
        t_last = int(c.t[-1])
        xs += int(c.x[0])
    return n, t_last, xs


def theirs(path: Path, enc: str):
    import expelliarmus

    a = expelliarmus.Wizard(encoding=enc).read(str(path))
    return a.shape[0], int(a["t"][-1]), a


PEAK_CODE = """
import sys
sys.path.insert(0, {repo!r})
def hwm():  # VmHWM: this process's peak RSS, MiB (ru_maxrss would carry the parent's over fork + exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
which, path, enc = sys.argv[1:4]
import numpy
if which == "ours":
    import dataset.readers
else:
    import expelliarmus
base = hwm()
if which == "ours":
    from dataset.readers import open_recording
    n = sum(c.size for c in open_recording(path).chunks(1 << 20))
else:
    import expelliarmus
    n = expelliarmus.Wizard(encoding=enc).read(path).shape[0]
print(n, base, hwm())
"""


def peak_rss(which: str, path: Path, enc: str) -> tuple[float, float]:
    """(RSS after imports, peak RSS) in MiB of one full read in a fresh process."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", PEAK_CODE.format(repo=str(REPO)), which, str(path), enc],
                         capture_output=True, text=True, check=True).stdout.split()
    return float(out[1]), float(out[2])


def best(fn, repeat: int):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--events", type=int, default=20_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_bench")
    args = ap.parse_args()
    files = make_files(Path(args.dir), args.events)
    ours(files["evt3"])  # warm the kernels (numba cache)
    print(f"{'format':8} {'MB':>7} {'events':>11} {'ours Mev/s':>11} {'expelliarmus Mev/s':>19} {'ratio':>6}  "
          f"last t ours / theirs (us)")
    from dataset.readers.prophesee_raw import default_threads

    for enc, threads in (("evt3", None), ("evt3", 1), ("evt2", None), ("dat", None)):
        p = files[enc]
        mb = p.stat().st_size / 1e6
        t_o, (n_o, tl_o, _) = best(lambda: ours(p, threads), args.repeat)
        t_e, (n_e, tl_e, _) = best(lambda: theirs(p, enc)[:2] + (None,), args.repeat)
        name = enc if enc != "evt3" else f"evt3/{threads or default_threads()}t"
        print(f"{name:8} {mb:7.1f} {n_o:11d} {n_o / t_o / 1e6:11.1f} {n_e / t_e / 1e6:19.1f} "
              f"{(n_o / t_o) / (n_e / t_e):6.2f}  {tl_o} / {tl_e}" + ("" if n_o == n_e else f"  (their count {n_e})"))
    print("\npeak RSS of one full read in a fresh process, MiB (after imports -> peak):")
    for enc in ("evt3", "evt2", "dat"):
        o0, o1 = peak_rss("ours", files[enc], enc)
        e0, e1 = peak_rss("theirs", files[enc], enc)
        print(f"{enc:6} ours (streaming) {o0:6.0f} -> {o1:6.0f}   expelliarmus (one array) {e0:6.0f} -> {e1:6.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
