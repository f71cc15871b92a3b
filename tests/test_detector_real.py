"""The shipped detector on the real recordings (no drone in any of them): no UAV track.

The recordings are short (8.8-100 ms), shorter than the detector takes to verify and promote a blob, so each is
replayed back to back (time-shifted copies) until there has been time for the verifier to be asked: a car
driving past (N-CARS) for 2 s, the rotating ring for 0.2 s, the street for 35 ms. (Per-event labels are not
asserted: a verified blob whose UAV track never reaches extraction still labels its events, docs/detector.md
"The real recordings" gives the counts, from ``benchmarks/real_tracks.py``.)
"""

from __future__ import annotations

import numpy as np
import pytest

from dataset.events import Events
from dataset.readers import open_recording
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.verifier import Verifier

CASES = [("ncars_obj_004397_td.dat", 20), ("spinner_evt2.raw", 4), ("driving_evt3_1280x720.raw", 4)]


def _replayed(path, reps: int) -> tuple[Events, int, int]:
    rec = open_recording(path)
    ev = Events.concat(list(rec.chunks(1 << 20)))
    span = int(ev.t[-1] - ev.t[0]) + 1
    t = ev.t - ev.t[0]
    out = Events.concat([Events.from_arrays(ev.x, ev.y, t + k * span, ev.p) for k in range(reps)])
    return out, rec.info.width, rec.info.height


@pytest.mark.parametrize("name,reps", CASES)
def test_no_uav_tracks_on_real_recordings(real_data, name, reps):
    ev, w, h = _replayed(real_data / name, reps)
    assert np.all(np.diff(ev.t) >= 0)
    det = Detector(width=w, height=h, config=DetectorConfig(), verifier=Verifier())
    for s in range(0, ev.size, 65536):
        det.process(ev.slice(s, min(s + 65536, ev.size)))
    tracks = det.finish()
    assert det.stats.patches > 0, "the verifier was never asked: the replay is too short to test anything"
    assert tracks["t_us"].size == 0, f"{np.unique(tracks['target']).size} UAV track(s) on {name}"
