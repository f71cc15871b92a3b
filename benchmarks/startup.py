"""Start-up of the command line: ``esuav --help`` and ``esuav info`` on a small file, this tree beside a baseline.

Each figure is the median over ``--repeat`` fresh processes (trees alternate, so both see the same load):

- ``--help``, ``info``, ``convert``: whole-process wall and CPU time of ``python -m dataset.cli --help``, of
  ``python -m dataset.cli info SMALL.h5`` (an event file of 1000 events written to a temporary folder), of
  ``python -m dataset.cli info SMALL.raw`` (the same events in EVT 3.0: the decoder's Numba start-up) and of
  ``python -m dataset.cli convert SMALL.h5 OUT.h5`` (lzf; its 1000 events cost nothing: what remains is the
  start-up, Numba's cache loads and the output file) and of ``python -m dataset.cli detect SMALL.h5 --out
  PRED.h5`` (the ASUMOT detector's start-up: imports, verifier weights, its kernels' cache loads; one untimed
  run per tree first fills a cold cache), with the tree on ``PYTHONPATH``; peak RSS of that
  process from ``os.wait4`` (it cannot read below this script's own ~19 MiB: a forked child's maximum counts
  the pages it was forked with). CPU time is the figure to compare on a loaded machine.
- ``to handler``: wall time from just before the process is spawned to the moment ``esuav info``'s handler
  function is in hand (parser built, arguments parsed, the handler's module imported), i.e. what the user waits
  before the handler starts work.
- ``python -c pass``: the interpreter's own start-up, the floor under every figure.

The heavy modules (NumPy, Numba, h5py, PyTorch, viser, SciPy, OpenCV) loaded once the parser is built are
listed per tree. The baseline is another commit of this repository (default ``main``) unpacked with
``git archive`` into a temporary folder; nothing in the repository changes.

``--stages``: where the start-up of a Numba command goes, this tree only: CPU ms of each step in a fresh
process (interpreter; ``import numpy``, ``numba``, ``h5py``; Numba's CPU target initialisation, which the first
kernel call triggers, with and without ``scipy.linalg``'s BLAS probe, see dataset/numba_start.py; the first
load of a cached kernel), median over ``--repeat`` processes.

    python benchmarks/startup.py [--baseline main] [--repeat 9] [--stages]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "numba", "h5py", "torch", "viser", "scipy", "cv2")

# Run in the child with the tree on sys.path: argv = [t_spawn, esuav args...]. Works on trees whose handler
# default is a function (older registry) or a "module:function" name (dataset.cli.resolve_handler).
DRIVER = """
import json, sys, time
t_spawn = float(sys.argv[1])
import dataset.cli as cli
parser = cli.build_parser()
heavy_at_parser = [m for m in HEAVY if m in sys.modules]
args = parser.parse_args(sys.argv[2:])
h = args.handler
if not callable(h):
    h = cli.resolve_handler(h)
t = time.time()
print(json.dumps({"to_handler_s": t - t_spawn, "heavy_at_parser": heavy_at_parser, "handler": h.__module__}))
""".replace("HEAVY", repr(HEAVY))


def run(tree: Path, cmd: list[str]) -> tuple[float, float, float, str]:
    """Runs ``python CMD`` with ``tree`` first on the path; returns (wall s, CPU s, peak RSS MiB, stdout). The
    child is reaped with ``os.wait4``, which gives its own CPU time and peak RSS."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.setdefault("NUMBA_CACHE_DIR", os.path.join(tempfile.gettempdir(), "numba_startup_bench"))
    with tempfile.TemporaryFile() as fout, tempfile.TemporaryFile() as ferr:
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, *cmd], cwd=tree, env=env, stdout=fout, stderr=ferr)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        fout.seek(0)
        ferr.seek(0)
        out, err = fout.read().decode(), ferr.read().decode()
    if p.returncode != 0:
        sys.exit(f"{tree}: python {' '.join(cmd)} failed (exit {p.returncode}):\n{err[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, out


def to_handler(tree: Path, argv: list[str]) -> dict:
    """Spawn-to-handler time of ``esuav ARGV`` in ``tree`` and the heavy modules its parser loaded (DRIVER)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, "-c", DRIVER, repr(time.time()), *argv], cwd=tree, env=env,
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{tree}: start-up driver failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


STAGES = """
import json, sys, time
c = [time.process_time()]
out = {"interpreter": c[0]}
def mark(name):
    now = time.process_time()
    out[name] = now - c[0]
    c[0] = now
import numpy
mark("import numpy")
import numba
mark("import numba")
import h5py
mark("import h5py")
if sys.argv[1] == "blocked":
    from dataset.numba_start import no_scipy_blas
    with no_scipy_blas():
        from numba.core.registry import cpu_target
        cpu_target.target_context.refresh()
else:
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()
mark("Numba CPU target, BLAS probe " + sys.argv[1])
import numpy as np
from dataset.lzf import encode_bits
mark("import dataset.lzf")
a = np.zeros(64, np.uint8)
encode_bits(a, a.size, np.zeros(256, np.uint8), np.zeros(1024, np.int32), 0, np.zeros(9, np.int16))
mark("first cached kernel load (encode_bits)")
print(json.dumps(out))
"""


def stages(repeat: int) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.setdefault("NUMBA_CACHE_DIR", os.path.join(tempfile.gettempdir(), "numba_startup_bench"))
    figs: dict[str, list[float]] = {}
    for i in range(repeat + 1):  # the first round fills the Numba cache: not counted
        for mode in ("blocked", "loaded"):
            r = subprocess.run([sys.executable, "-c", STAGES, mode], cwd=REPO, env=env, capture_output=True,
                               text=True, check=True)
            for k, v in json.loads(r.stdout.strip().splitlines()[-1]).items():
                if i:
                    figs.setdefault(k, []).append(v)
    print(f"start-up stages, this tree, CPU ms, median of {repeat} processes with the BLAS probe blocked and {repeat} "
          "with it loaded (the shared stages over both)")
    for k, v in figs.items():
        print(f"  {k:48} {1000 * statistics.median(v):7.1f}")


SMALL_FILE = """
import sys
import numpy as np
from dataset.eventfile import write_event_file
from dataset.events import Events
n = 1000
rng = np.random.default_rng(0)
ev = Events(rng.integers(0, 320, n).astype(np.uint16), rng.integers(0, 240, n).astype(np.uint16),
            np.arange(n, dtype=np.int64) * 100, rng.integers(0, 2, n).astype(np.uint8))
write_event_file(sys.argv[1], ev, width=320, height=240)
from dataset.raw.evt3_encode import write_evt3
write_evt3(sys.argv[1][:-3] + ".raw", ev, width=320, height=240)
"""


def small_file(folder: Path) -> Path:
    """An event file of 1000 events and the same events as EVT 3.0 (``small.raw`` beside it), written by this
    tree in a child process (so that this process stays small: a child's peak RSS counts the parent's memory
    it was forked from); both trees read the formats."""
    path = folder / "small.h5"
    subprocess.run([sys.executable, "-c", SMALL_FILE, str(path)], cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)),
                   check=True)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="main", help="commit or branch to compare with (default main)")
    ap.add_argument("--repeat", type=int, default=9, help="processes per figure and tree (default 9)")
    ap.add_argument("--stages", action="store_true", help="where the start-up goes (this tree only)")
    args = ap.parse_args()
    if args.stages:
        stages(args.repeat)
        return 0
    with tempfile.TemporaryDirectory(prefix="esuav_startup_") as tmp:
        tmp = Path(tmp)
        base = tmp / "baseline"
        base.mkdir()
        arch = subprocess.run(["git", "-C", str(REPO), "archive", args.baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=arch.stdout, check=True)
        small = small_file(tmp)
        trees = {f"baseline ({args.baseline})": base, "this tree": REPO}
        figs: dict[str, dict[str, list[float]]] = {name: {} for name in trees}
        notes: dict[str, dict] = {}
        detect = ["-m", "dataset.cli", "detect", str(small), "--out", str(tmp / "pred.h5")]
        for tree in trees.values():
            run(tree, detect)   # compiles the detector's kernels into a cold cache
        for _ in range(args.repeat):
            for name, tree in trees.items():
                f = figs[name]
                for key, cmd in (("python -c pass", ["-c", "pass"]), ("--help", ["-m", "dataset.cli", "--help"]),
                                 ("info", ["-m", "dataset.cli", "info", str(small)]),
                                 ("info RAW", ["-m", "dataset.cli", "info", str(small.with_suffix(".raw"))]),
                                 ("convert", ["-m", "dataset.cli", "convert", str(small), str(tmp / "out.h5")]),
                                 ("detect", detect)):
                    wall, cpu, rss, _ = run(tree, cmd)
                    f.setdefault(f"{key} wall s", []).append(wall)
                    f.setdefault(f"{key} CPU s", []).append(cpu)
                    f.setdefault(f"{key} peak RSS MiB", []).append(rss)
                d = to_handler(tree, ["info", str(small)])
                f.setdefault("info: spawn to handler s", []).append(d["to_handler_s"])
                notes[name] = d
        names = list(trees)
        print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, median of {args.repeat} processes each; "
              f"small file: 1000 events")
        print(f"{'figure':<28} " + " ".join(f"{n:>20}" for n in names) + f" {'this / baseline':>16}")
        for key in figs[names[0]]:
            med = [statistics.median(figs[n][key]) for n in names]
            digits = 1 if "MiB" in key else 3
            print(f"{key:<28} " + " ".join(f"{m:>20.{digits}f}" for m in med) + f" {med[1] / med[0]:>16.2f}")
        for n in names:
            heavy = ", ".join(notes[n]["heavy_at_parser"]) or "none"
            print(f"{n}: heavy modules loaded by the parser: {heavy}; info handler in {notes[n]['handler']}")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
