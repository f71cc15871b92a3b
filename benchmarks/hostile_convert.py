"""``esuav convert`` on crafted inputs and on a normal recording: this tree beside a baseline tree, same run.

Each conversion runs in a fresh process under an address-space limit (``--limit-gib``, default 3), so a
baseline that allocates by the clock's span fails with MemoryError instead of taking the machine; printed:
exit status, wall time, peak RSS (MiB), output size and events/s. Inputs (written under ``--dir``):

* ``wrap.raw``: 230-byte EVT 2.0, 20 events, TIME_HIGH stepping back (a wrap, +2^34 us) every other event;
* ``jump.dat``: 200-event DAT whose 10th timestamp has its high bits set (a 35-minute jump);
* ``driving x40``: the real EVT 3.0 driving clip tiled 40 times in time (8.8 M events), the normal case.

Crafted inputs are converted with ``--allow-gaps`` (the tree's default refuses them; the baseline has no
such option, so it is called without it).

    python benchmarks/hostile_convert.py --baseline OTHER_TREE [--real DIR]   # DIR: real recordings, as ESUAV_REAL_DATA
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent("""
    import json, resource, sys, time
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    from dataset.cli import main
    t0 = time.perf_counter()
    try:
        rc = main(sys.argv[2:])
    except MemoryError:
        rc = "MemoryError"
    wall = time.perf_counter() - t0
    print(json.dumps({"rc": rc, "wall_s": wall,
                      "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
""")


def convert(tree: Path, argv: list[str], limit: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=f"/tmp/numba_bench_{tree.name}")
    r = subprocess.run([sys.executable, "-c", CHILD, str(limit), *argv], env=env, capture_output=True, text=True,
                       cwd=tree, timeout=1200)
    try:
        return json.loads(r.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return {"rc": f"crashed ({r.returncode})", "wall_s": float("nan"), "rss_mib": float("nan"),
                "stderr": r.stderr[-300:]}


def inputs(d: Path, real: Path) -> list[tuple[str, Path, int, bool]]:
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "tests"))
    from test_hostile_inputs import dat_jump_bomb, evt2_wrap_bomb  # the tests' crafted files

    from dataset.events import Events
    from dataset.raw.evt3_encode import write_evt3
    from dataset.readers import open_recording

    out = [("wrap.raw (EVT 2.0 wrap bomb)", d / "wrap.raw", evt2_wrap_bomb(d / "wrap.raw"), True),
           ("jump.dat (DAT jump)", d / "jump.dat", dat_jump_bomb(d / "jump.dat"), True)]
    src = real / "driving_evt3_1280x720.raw"
    tiled = d / "driving_x40.raw"
    if src.exists():
        if not tiled.exists():
            ev = Events.concat(list(open_recording(src).chunks()))
            span = int(ev.t[-1] - ev.t[0]) + 1

            def tiles():
                for k in range(40):
                    yield Events(ev.x, ev.y, ev.t + k * span, ev.p)

            write_evt3(tiled, tiles(), width=1280, height=720)
        out.append(("driving x40 (real EVT 3.0, tiled)", tiled, 40 * 219_596, False))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", required=True, help="another checkout of the project (e.g. main)")
    ap.add_argument("--real", default=str(REPO.parent / "shared" / "data" / "real"))
    ap.add_argument("--dir", default="/tmp/esuav_bench_hostile")
    ap.add_argument("--limit-gib", type=float, default=3.0)
    args = ap.parse_args()
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    limit = int(args.limit_gib * 2**30)
    print(f"| input | tree | exit | wall s | peak RSS MiB | output bytes | Mev/s |")
    print("|---|---|---|---|---|---|---|")
    for name, path, n, crafted in inputs(d, Path(args.real)):
        for label, tree in (("baseline", Path(args.baseline).resolve()), ("this", REPO)):
            out = d / f"{path.stem}.{label}.h5"
            if out.exists():
                out.unlink()
            argv = ["convert", str(path), str(out)]
            if crafted and label == "this":
                argv.insert(1, "--allow-gaps")
            r = convert(tree, argv, limit)
            size = out.stat().st_size if out.exists() else "-"
            rate = f"{n / r['wall_s'] / 1e6:.2f}" if r["rc"] == 0 else "-"
            print(f"| {name} | {label} | {r['rc']} | {r['wall_s']:.2f} | {r['rss_mib']:.0f} | {size} | {rate} |")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
