"""The shipped detector on the real recordings (no drone in any of them): no UAV track.

The recordings are short (8.8-100 ms), shorter than the detector takes to verify and promote a blob, so each is
replayed back to back (time-shifted copies) until there has been time for the verifier to be asked (with the
seed paper's C_k trigger; the defaults' compactness gate starts no candidate at all on the rotating ring): a car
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
@pytest.mark.parametrize("trigger", ["defaults", "c_rule_only"])
def test_no_uav_tracks_on_real_recordings(real_data, name, reps, trigger):
    """The defaults, and the seed paper's C_k rule alone (the compactness trigger and gate off, so that the
    verifier is asked on every recording: with the gate the rotating ring starts no candidate at all)."""
    ev, w, h = _replayed(real_data / name, reps)
    assert np.all(np.diff(ev.t) >= 0)
    cfg = DetectorConfig() if trigger == "defaults" else DetectorConfig(compact_tau=0.0, compact_gate=0.0)
    det = Detector(width=w, height=h, config=cfg, verifier=Verifier())
    for s in range(0, ev.size, 65536):
        det.process(ev.slice(s, min(s + 65536, ev.size)))
    tracks = det.finish()
    assert det.stats.mce_calls > 0, "the trigger was never asked: the replay is too short to test anything"
    if trigger == "c_rule_only":
        assert det.stats.patches > 0, "the verifier was never asked: the replay is too short to test anything"
    assert tracks["t_us"].size == 0, f"{np.unique(tracks['target']).size} UAV track(s) on {name}"
