"""UAV tracks of the detector on the real recordings (none has a drone): the replay of tests/test_detector_real.py.

    python benchmarks/real_tracks.py [--data DIR] [--weights W.npz ...]

Each recording is replayed back to back (time-shifted copies, as the test does: N-CARS 20 times = 2 s, the
spinner 4 times, the street 4 times) through :class:`tracker.detector.pipeline.Detector` with the default
``DetectorConfig``; printed per recording and weights: rows of ``/tracks/uav_tracks``, distinct UAV
identities, events labelled UAV and patches scored. The target is zero rows everywhere. ``--data`` defaults to
``$ESUAV_REAL_DATA`` (tests/conftest.py).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_HERE)] + [p for p in sys.path if os.path.abspath(p or ".") != _HERE]

CASES = (("ncars_obj_004397_td.dat", 20), ("spinner_evt2.raw", 4), ("driving_evt3_1280x720.raw", 4))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=os.environ.get("ESUAV_REAL_DATA"))
    ap.add_argument("--weights", nargs="+", default=[None], help="verifier weights (default: the packaged ones)")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="DetectorConfig fields to change, e.g. --set max_speed=3000")
    args = ap.parse_args()
    if not args.data:
        print("real_tracks.py: give --data DIR or set ESUAV_REAL_DATA", file=sys.stderr)
        return 2
    from dataset.events import Events
    from dataset.readers import open_recording
    from tracker.detector.config import DetectorConfig, config_changes

    try:
        changes = config_changes(args.set)
    except ValueError as e:
        ap.error(str(e))
    from tracker.detector.pipeline import Detector
    from tracker.detector.verifier import Verifier

    print("| weights | recording | track rows | UAV ids | UAV events | patches |\n|---|---|---|---|---|---|")
    for w in args.weights:
        for name, reps in CASES:
            rec = open_recording(Path(args.data) / name)
            ev = Events.concat(list(rec.chunks(1 << 20)))
            span = int(ev.t[-1] - ev.t[0]) + 1
            t = ev.t - ev.t[0]
            ev = Events.concat([Events.from_arrays(ev.x, ev.y, t + k * span, ev.p) for k in range(reps)])
            det = Detector(width=rec.info.width, height=rec.info.height, config=DetectorConfig(**changes), verifier=Verifier(w))
            n_uav = 0
            for s in range(0, ev.size, 65536):
                label, _, _ = det.process(ev.slice(s, min(s + 65536, ev.size)))
                n_uav += int(np.count_nonzero(label))
            tr = det.finish()
            print(f"| {w or 'packaged'} | {name} x{reps} | {tr['t_us'].size} | {np.unique(tr['target']).size} | "
                  f"{n_uav} | {det.stats.patches} |", flush=True)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
