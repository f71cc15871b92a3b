"""Decoder throughput: ours vs expelliarmus on the same EVT 3.0 (three word mixes), EVT 2.0 and DAT files, plus
whole-process ``esuav info`` and ``esuav convert`` figures.

Streams (written under ``--dir``, default /tmp/esuav_bench, never in the repository; reused when present):

* ``real``: the real Gen4.1 driving clip (219,596 events) tiled in time to ``--events`` events and re-encoded
  by our encoder (EVT 3.0 with vectors, also EVT 2.0 and DAT), so the word statistics are a real sensor's.
* ``sky``: a drone against the sky: an ``esuav synth`` scene without clutter (seed 11, 2 s, 3 drones) with its
  timestamps divided by 12 (so about 1.7 Mev/s) and tiled in time, encoded by our EVT 3.0 encoder. Word mix
  about 40 % ADDR_Y, 41 % ADDR_X, 19 % TIME_LOW, 0.1 % vector words (printed).
* ``dense``: rows firing together (4 rows per us, 64-px spans half filled): most events in VECT_12 / VECT_8.

In-process, best of ``--repeat`` interleaved runs, wall time: ours streams ``open_recording(path,
threads=k).chunks(1 << 20)`` (every chunk touched and dropped) with 1 and 2 threads; expelliarmus
``Wizard(encoding).read(path)`` (one structured array, one thread). The floor is a Numba pass summing the
same words, read in the same 4 MiB blocks (the cost of reading the bytes, no decoding). Words/s and events/s.

``--whole N``: a sparse sky file of N events (default 100 M) and, each in a fresh process, ``esuav info FILE``
against ``python -c 'expelliarmus ... read(FILE)'`` computing the same count and time span; wall and CPU
seconds, best of ``--repeat``. ``--convert``: ``esuav convert`` of the sky file (lzf) into /dev/shm (no disk
in the figure) and into ``--dir``, pinned to one core with ``ESUAV_DECODE_THREADS=1``, and with 2 cores; then
lzf alone on decoded chunks in memory, h5py's filter beside ours (``dataset.lzf``). ``benchmarks/convert.py``
sets our writer beside h5py's filter end to end.

The machine's load (``/proc/loadavg``) and the share of CPU idle during each section are printed: on a shared
machine the two-thread figures depend on whether the second core is free.

    python benchmarks/decode.py [--events 20000000] [--repeat 3] [--whole 100000000] [--convert] [--no-evt2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dataset.events import Events  # noqa: E402
from dataset.raw.evt2_encode import dat_header, encode_dat, encode_evt2, raw_header, write_words  # noqa: E402
from dataset.raw.evt3_encode import write_evt3  # noqa: E402
from dataset.readers import open_recording  # noqa: E402

REAL = Path(os.environ.get("ESUAV_REAL_DATA", REPO.parent / "shared" / "data" / "real"))
SKY_SEED, SKY_TIME_DIV = 11, 12
STEP = 1 << 22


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


def sky_base(d: Path) -> Events:
    """The synthetic sky scene (``esuav synth --no-clutter``), its timestamps divided by ``SKY_TIME_DIV``."""
    from dataset.eventfile import EventFile
    from dataset.synth.api import write_scene

    h5 = d / f"sky_seed{SKY_SEED}.h5"
    if not h5.exists():
        write_scene(h5, seed=SKY_SEED, duration_s=2.0, drones=3, clutter=False)
    with EventFile(h5) as f:
        ev = f.read()
    return Events(ev.x, ev.y, ev.t // SKY_TIME_DIV, ev.p)


def sky_chunks(base: Events, n: int):
    """``base`` tiled in time up to ``n`` events, in chunks."""
    span = int(base.t[-1]) + 1
    done, k = 0, 0
    while done < n:
        m = min(base.size, n - done)
        yield Events(base.x[:m], base.y[:m], base.t[:m] + k * span, base.p[:m])
        done += m
        k += 1


def dense_chunks(n: int, seed: int = 3):
    """Rows firing together: per us 4 rows, each a 64-px span with half its pixels on (vector words)."""
    rng = np.random.default_rng(seed)
    done, t0 = 0, 0
    while done < n:
        us = 20_000
        rows = rng.integers(0, 720, (us, 4))
        x0 = rng.integers(0, 1280 - 64, (us, 4))
        on = rng.random((us, 4, 64)) < 0.5
        ti, ri, ci = np.nonzero(on)
        x = x0[ti, ri] + ci
        y = rows[ti, ri]
        t = t0 + ti
        p = (ri & 1).astype(np.uint8)
        o = np.lexsort((x, p, y, t))
        m = min(o.size, n - done)
        o = o[:m]
        yield Events.from_arrays(x[o], y[o], t[o], p[o])
        done += m
        t0 += us


def make_files(d: Path, n: int, *, evt2: bool = True) -> dict[str, Path]:
    d.mkdir(parents=True, exist_ok=True)
    files = {"real": d / f"bench_{n}_evt3.raw", "sky": d / f"sky_{n}_evt3.raw", "dense": d / f"dense_{n}_evt3.raw"}
    if evt2:
        files.update(evt2=d / f"bench_{n}_evt2.raw", dat=d / f"bench_{n}.dat")
    if not all(files[k].exists() for k in ("real", "evt2", "dat") if k in files):
        ev = tiled(n)
        write_evt3(files["real"], (ev.slice(s, s + STEP) for s in range(0, ev.size, STEP)), width=1280, height=720)
        if evt2:
            write_words(files["evt2"], raw_header("2.0", 1280, 720), encode_evt2(ev))
            write_words(files["dat"], dat_header(1280, 720), encode_dat(ev))
    if not files["sky"].exists():
        write_evt3(files["sky"], sky_chunks(sky_base(d), n), width=1280, height=720)
    if not files["dense"].exists():
        write_evt3(files["dense"], dense_chunks(n), width=1280, height=720)
    return files


def words_of(path: Path) -> tuple[int, int]:
    """(header bytes, number of data bytes) of a RAW file."""
    from dataset.raw.header import read_header

    with open(path, "rb") as f:
        h = read_header(f, str(path))
    return h.size, path.stat().st_size - h.size


def word_mix(path: Path) -> str:
    off, _ = words_of(path)
    w = np.fromfile(path, dtype="<u2", offset=off, count=4_000_000) >> 12
    names = {0x0: "ADDR_Y", 0x2: "ADDR_X", 0x6: "TIME_LOW", 0x8: "TIME_HIGH"}
    parts = [f"{names[k]} {np.mean(w == k) * 100:.1f} %" for k in names]
    parts.append(f"vector {np.mean((w >= 3) & (w <= 5)) * 100:.2f} %")
    return ", ".join(parts)


def ours(path: Path, threads: int | None = None) -> tuple[int, int]:
    rec = open_recording(path, **({} if threads is None else {"threads": threads}))
    n, t_last = 0, 0
    for c in rec.chunks(1 << 20):
        n += c.size
        t_last = int(c.t[-1])
    return n, t_last


def theirs(path: Path, enc: str) -> tuple[int, int]:
    import expelliarmus

    a = expelliarmus.Wizard(encoding=enc).read(str(path))
    return a.shape[0], int(a["t"][-1])


@nb.njit(cache=True, nogil=True)
def _sum_words(w):
    s = 0
    for i in range(w.shape[0]):
        s += w[i]
    return s


def floor_pass(path: Path) -> tuple[int, int]:
    """Reads the file's words in 4 MiB blocks and sums them in Numba: (word count, checksum)."""
    off, _ = words_of(path)
    buf = bytearray(1 << 22)
    total = nw = 0
    with open(path, "rb") as f:
        f.seek(off)
        while True:
            got = f.readinto(buf)
            if not got:
                break
            w = np.frombuffer(buf, dtype="<u2", count=got // 2)
            total += int(_sum_words(w))
            nw += w.size
    return nw, total


class Idle:
    """Share of CPU time idle (all cores) between construction and ``share()``, from /proc/stat."""

    def __init__(self) -> None:
        self.a = self._read()

    @staticmethod
    def _read():
        try:
            f = open("/proc/stat").readline().split()[1:]
            v = [int(x) for x in f]
            return v[3] + v[4], sum(v)
        except OSError:
            return 0, 0

    def share(self) -> float:
        b = self._read()
        return (b[0] - self.a[0]) / max(1, b[1] - self.a[1])


def best(fn, repeat: int):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def in_process(files: dict[str, Path], repeat: int) -> None:
    ours(files["sky"])  # warm the kernels (numba cache)
    _sum_words(np.zeros(4, np.uint16))
    print(f"{'stream':8} {'MB':>6} {'events':>10} {'reader':>22} {'Mwords/s':>9} {'Mev/s':>7} {'x expelliarmus':>15}")
    for name in ("sky", "real", "dense"):
        p = files[name]
        off, nbytes = words_of(p)
        nwords = nbytes // 2
        idle = Idle()
        rows = {}
        for _ in range(repeat):  # interleaved: each reader once per round, best of the rounds
            for label, fn in (("ours, 1 thread", lambda: ours(p, 1)), ("ours, 2 threads", lambda: ours(p, 2)),
                              ("expelliarmus", lambda: theirs(p, "evt3")),
                              ("floor (read + sum)", lambda: floor_pass(p))):
                dt, out = best(fn, 1)
                prev = rows.get(label)
                if prev is None or dt < prev[0]:
                    rows[label] = (dt, out)
        t_exp, (n_exp, tl_exp) = rows["expelliarmus"]
        n_ev = rows["ours, 1 thread"][1][0]
        for label, (dt, out) in rows.items():
            ev_rate = n_ev / dt / 1e6 if label != "floor (read + sum)" else float("nan")
            n_shown = out[0] if label != "floor (read + sum)" else n_ev
            ratio = (n_ev / dt) / (n_exp / t_exp) if label.startswith("ours") else float("nan")
            print(f"{name:8} {nbytes / 1e6:6.1f} {n_shown:10d} {label:>22} {nwords / dt / 1e6:9.1f} "
                  f"{ev_rate:7.1f} {ratio:15.2f}")
        tl_o = rows["ours, 1 thread"][1][1]
        same = rows["ours, 1 thread"][1] == rows["ours, 2 threads"][1]
        print(f"{'':8} word mix: {word_mix(p)}; last t ours / expelliarmus {tl_o} / {tl_exp} us; "
              f"1 and 2 threads agree: {same}; CPU idle during the runs {idle.share() * 100:.0f} %")


def other_formats(files: dict[str, Path], repeat: int) -> None:
    print(f"\n{'format':8} {'MB':>6} {'events':>10} {'ours Mev/s':>11} {'expelliarmus Mev/s':>19} {'ratio':>6}")
    for enc in ("evt2", "dat"):
        p = files[enc]
        t_o, (n_o, tl_o) = best(lambda: ours(p), repeat)
        t_e, (n_e, tl_e) = best(lambda: theirs(p, enc), repeat)
        print(f"{enc:8} {p.stat().st_size / 1e6:6.1f} {n_o:10d} {n_o / t_o / 1e6:11.1f} {n_e / t_e / 1e6:19.1f} "
              f"{(n_o / t_o) / (n_e / t_e):6.2f}  last t {tl_o} / {tl_e}")


THEIRS_INFO = """
import sys, expelliarmus
a = expelliarmus.Wizard(encoding="evt3").read(sys.argv[1])
print(a.shape[0], int(a["t"].min()), int(a["t"].max()))
"""


def child_cpu(cmd: list[str], env: dict | None = None, cpus: set[int] | None = None) -> tuple[float, float, str]:
    """(wall s, CPU s, stdout) of one fresh process (CPU from the RUSAGE_CHILDREN difference)."""
    import resource

    pre = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env, preexec_fn=pre)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{cmd} failed: {r.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), r.stdout


def whole_process(d: Path, n: int, repeat: int) -> None:
    path = d / f"sky_{n}_evt3.raw"
    if not path.exists():
        write_evt3(path, sky_chunks(sky_base(d), n), width=1280, height=720)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    ours_cmd = [sys.executable, "-m", "dataset.cli", "info", "--json", str(path)]
    theirs_cmd = [sys.executable, "-c", THEIRS_INFO, str(path)]
    child_cpu(ours_cmd, env)  # numba cache warm
    print(f"\nwhole process on {path.name} ({path.stat().st_size / 1e6:.0f} MB, {n} events), best of {repeat}:")
    idle = Idle()
    res: dict[str, list] = {}
    for _ in range(repeat):
        for label, cmd, e in (("esuav info (2 threads)", ours_cmd, env),
                              ("esuav info (1 thread)", ours_cmd, dict(env, ESUAV_DECODE_THREADS="1")),
                              ("expelliarmus read", theirs_cmd, env)):
            wall, cpu, out = child_cpu(cmd, e)
            res.setdefault(label, []).append((wall, cpu, out))
    t_exp = min(r[0] for r in res["expelliarmus read"])
    for label, runs in res.items():
        wall = min(r[0] for r in runs)
        cpu = min(r[1] for r in runs)
        print(f"  {label:24} wall {wall:6.2f} s  CPU {cpu:6.2f} s  {n / wall / 1e6:6.1f} Mev/s  "
              f"x expelliarmus {t_exp / wall:5.2f}")
    import json

    got = json.loads(res["esuav info (1 thread)"][0][2])
    exp = res["expelliarmus read"][0][2].split()
    print(f"  events / t span: ours {got['events']} {got['t_start_us']}..{got['t_end_us']}, "
          f"expelliarmus {exp[0]} {exp[1]}..{exp[2]}; CPU idle {idle.share() * 100:.0f} %")
    start_cmd = [sys.executable, "-m", "dataset.cli", "info", "--json", str(REAL / "driving_evt3_1280x720.raw")]
    starts = [child_cpu(start_cmd, env)[0] for _ in range(repeat)]
    print(f"  start-up: esuav info on the 0.6 MB driving clip {min(starts):.2f} s wall")


def convert_figures(d: Path, files: dict[str, Path], repeat: int) -> None:
    src = files["sky"]
    n = int(src.name.split("_")[1])
    env = dict(os.environ, PYTHONPATH=str(REPO))
    one = dict(env, ESUAV_DECODE_THREADS="1")
    print(f"\nesuav convert {src.name} ({n} events, lzf), whole process, best of {repeat}:")
    shm = Path("/dev/shm") if Path("/dev/shm").is_dir() else d
    for label, out_dir, e, cpus in (("1 core, output in RAM", shm, one, {min(os.sched_getaffinity(0))}),
                                    ("2 cores, output in RAM", shm, env, None),
                                    ("1 core, output on disk", d, one, {min(os.sched_getaffinity(0))})):
        out = out_dir / f".esuav_bench_convert_{os.getpid()}.h5"
        idle = Idle()
        runs = []
        for _ in range(repeat):
            runs.append(child_cpu([sys.executable, "-m", "dataset.cli", "convert", str(src), str(out)], e, cpus))
            size = out.stat().st_size
            out.unlink()
        wall = min(r[0] for r in runs)
        cpu = min(r[1] for r in runs)
        print(f"  {label:24} wall {wall:6.2f} s  CPU {cpu:6.2f} s  {n / wall / 1e6:6.1f} Mev/s wall  "
              f"{n / cpu / 1e6:6.1f} Mev/s CPU  ({size / n:.2f} B/event; CPU idle {idle.share() * 100:.0f} %)")
    lzf_only(src, repeat)


def lzf_only(src: Path, repeat: int) -> None:
    """lzf alone on decoded chunks already in memory, h5py's filter and ours (dataset.lzf through the
    writer's ChunkColumn), the same x, y, t, p datasets: the compression share of convert."""
    import h5py

    from dataset.lzf import ChunkColumn

    chunks = [Events(*(a.copy() for a in c)) for _, c in zip(range(8), open_recording(src).chunks(1 << 20))]
    n = sum(c.size for c in chunks)
    path = Path("/dev/shm") / f".esuav_bench_lzf_{os.getpid()}.h5"
    best = {"h5py lzf": float("inf"), "ours (dataset.lzf)": float("inf")}
    size = {}
    for _ in range(repeat):
        for label in best:
            t0 = time.process_time()
            with h5py.File(path, "w") as f:
                ds = {k: f.create_dataset(k, (0,), dtype=getattr(chunks[0], k).dtype, chunks=(1 << 16,),
                                          maxshape=(None,), compression="lzf") for k in "xytp"}
                cols = {k: ChunkColumn(d, bits=d.dtype.itemsize == 1) for k, d in ds.items()}
                s = 0
                for c in chunks:
                    for k in "xytp":
                        if label == "h5py lzf":
                            ds[k].resize((s + c.size,))
                            ds[k][s:] = getattr(c, k)
                        else:
                            cols[k].append(getattr(c, k))
                    s += c.size
                if label != "h5py lzf":
                    for col in cols.values():
                        col.finish()
            best[label] = min(best[label], time.process_time() - t0)
            size[label] = path.stat().st_size
            path.unlink()
    for label, t in best.items():
        print(f"  {label} alone (x, y, t, p of {n} decoded events, in RAM): {n / t / 1e6:.1f} Mev/s CPU, "
              f"{size[label] / n:.2f} B/event")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--events", type=int, default=20_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default="/tmp/esuav_bench")
    ap.add_argument("--whole", type=int, nargs="?", const=100_000_000, default=None,
                    help="whole-process esuav info vs expelliarmus on a sky file of this many events")
    ap.add_argument("--convert", action="store_true", help="esuav convert figures on the sky file")
    ap.add_argument("--no-evt2", action="store_true", help="skip the EVT 2.0 and DAT rows")
    ap.add_argument("--skip-decode", action="store_true", help="only the --whole / --convert sections")
    args = ap.parse_args()
    d = Path(args.dir)
    print(f"load average {open('/proc/loadavg').read().split()[:3]}, {len(os.sched_getaffinity(0))} cores")
    files = make_files(d, args.events, evt2=not args.no_evt2)
    if not args.skip_decode:
        in_process(files, args.repeat)
        if not args.no_evt2:
            other_formats(files, args.repeat)
    if args.whole:
        whole_process(d, args.whole, args.repeat)
    if args.convert:
        convert_figures(d, files, args.repeat)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
