"""sha256 of ``esuav label`` outputs on fixed projects: the check that a change leaves the labels byte-identical.

Writes into OUT a 640x480 blob scene (two moving Gaussian blobs over noise, 1 s) with five projects (forward
seeds; seeds at 500 ms with ``start_us``; scales ``l1 / l2`` with a backward limit; ``end_us``; tracker
``params``) and the synthetic drone scenes 3 and 4 of ``dataset.synth`` (1.5 s; one seed per visible part with
its scales, forward, and 400 ms later with a backward part), runs ``esuav label`` on each and prints
``name exit-code sha256``. The labelled file stores the project's absolute path, so compare two trees by
running both on the same OUT, one after the other, each from its root (as a module: run as a file, the script's
folder comes first on ``sys.path`` and ``benchmarks/annotator.py`` hides the ``annotator`` package)::

    cd /path/to/tree_a && PYTHONPATH=$PWD python -m benchmarks.label_digests /tmp/digests > /tmp/a.txt
    cd /path/to/tree_b && PYTHONPATH=$PWD python -m benchmarks.label_digests /tmp/digests > /tmp/b.txt
    diff <(grep -v '^/' /tmp/a.txt) <(grep -v '^/' /tmp/b.txt)
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from dataset import synth
from dataset.cli import main
from dataset.eventfile import EventFile, write_event_file
from tracker.testing import GaussBlob, blob_scene, drone_blobs, seeds_from_parts

W, H = 640, 480


def projects(out: Path) -> dict[str, dict]:
    blobs = drone_blobs(x0=100, y0=200, vx=300, vy=20, target=1, rate=5000) + [
        GaussBlob(x0=500, y0=100, vx=-150, vy=150, s1=4, s2=2.5, rate=8000, target=2)]
    rec = out / "rec.h5"
    if not rec.exists():
        ev, _ = blob_scene(blobs, width=W, height=H, duration_us=1_000_000, noise_rate=2e5, seed=21)
        write_event_file(rec, ev, width=W, height=H)

    def trackers(t_us, **kw):
        return [{"id": k + 1, "target": b.target, "seed": {"t_us": t_us, "x": float(b.centre(t_us)[0]),
                                                           "y": float(b.centre(t_us)[1])}, "end_us": None, **kw}
                for k, b in enumerate(blobs)]

    with EventFile(rec) as f:
        t0 = int(f.read(0, 1).t[0])
    out_p = {
        "fwd": {"recording": rec.name, "trackers": trackers(t0)},
        "back": {"recording": rec.name, "trackers": trackers(500_000, start_us=0)},
        "scales": {"recording": rec.name, "trackers": trackers(300_000, start_us=100_000, l1=3.0, l2=2.0)},
        "ends": {"recording": rec.name,
                 "trackers": [dict(t, end_us=600_000 + 10_000 * i) for i, t in enumerate(trackers(t0))]},
        "params": {"recording": rec.name, "trackers": trackers(t0), "params": {"support_gate": 6.0}},
    }
    for seed in (3, 4):
        sc = synth.generate_scene(seed=seed, duration_s=1.5, drones=2)
        r = out / f"synth{seed}.h5"
        if not r.exists():
            write_event_file(r, sc.events, width=sc.width, height=sc.height)
        trs = seeds_from_parts(sc.tables["gt_parts"], width=sc.width, height=sc.height)
        out_p[f"synth{seed}"] = {"recording": r.name, "trackers": trs}
        out_p[f"synth{seed}_back"] = {"recording": r.name, "trackers": [
            dict(t, seed=dict(t["seed"], t_us=t["seed"]["t_us"] + 400_000), start_us=0) for t in trs]}
    return out_p


def run(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name, d in projects(out).items():
        pj = out / f"{name}.json"
        pj.write_text(json.dumps(d))
        o = out / f"{name}.out.h5"
        rc = main(["label", str(pj), "--out", str(o)])
        print(name, rc, hashlib.sha256(o.read_bytes()).hexdigest() if rc == 0 else "-", flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    from dataset.errors import run_main

    raise SystemExit(run_main(lambda: run(Path(sys.argv[1]))))
