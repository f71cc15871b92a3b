"""The chunk kernels (the core's and the detector's per-event loop) run without Numba's reference counting
(tracker.propagate.process_chunk docstring), and a tracker that goes through them leaves the arrays it passes
with the reference counts they had."""

from __future__ import annotations

import sys

import numpy as np

from tracker.blobs import BlobTracker
from tracker.propagate import process_chunk
from tracker.testing import GaussBlob, blob_scene
from tracker.uav.propagate import process_chunk_uav
from tracker.uav.tracker import UavTracker


def test_chunk_kernels_are_compiled_without_reference_counting():
    from tracker.detector.kernels import detect_events

    for kernel in (process_chunk, process_chunk_uav, detect_events):
        assert kernel.targetoptions.get("_nrt") is False, kernel.__name__


def test_stepping_keeps_reference_counts():
    blobs = [GaussBlob(x0=100, y0=100, vx=200, vy=50, s1=3, s2=2, rate=5000, target=1)]
    ev, _ = blob_scene(blobs, width=320, height=240, duration_us=200_000, noise_rate=5e4, seed=3)
    for cls in (BlobTracker, UavTracker):
        trk = cls(width=320, height=240)
        trk.seed(blob_id=1, target=1, t_us=0, x=100.0, y=100.0)
        trk.step(ev.slice(0, 1000))  # compile / load before counting
        arrays = list(trk.state) + list(trk._smp) + list(trk._work) + [ev.x, ev.y, ev.t, ev.p]
        before = [sys.getrefcount(a) for a in arrays]
        for s in range(1000, ev.size, 4096):
            trk.step(ev.slice(s, s + 4096))
        assert [sys.getrefcount(a) for a in arrays] == before, cls.__name__
        assert int(np.count_nonzero(trk.samples()["blob_id"] == 1)) > 100
