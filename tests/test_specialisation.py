"""tracker.specialisation: the bound specialisation of a Numba kernel computes what the dispatcher computes, is
found without running the kernel, and the detector falls back to the dispatcher for event arrays of other types."""

from __future__ import annotations

import numpy as np
from numba import njit

from dataset.events import Events
from tracker.detector.config import DetectorConfig
from tracker.detector.kernels import detect_events
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene
from tracker.specialisation import specialisation


@njit(cache=False)
def _add_into(a, b, k):
    for i in range(a.shape[0]):
        a[i] += b[i] * k
    return a.shape[0]


def test_bound_kernel_equals_the_dispatcher_and_binding_runs_nothing():
    a = np.zeros(5)
    b = np.arange(5.0)
    f = specialisation(_add_into, (a, b, 2.0))
    assert np.all(a == 0)  # looked up (compiled) without a call
    assert f(a, b, 2.0) == 5 and np.array_equal(a, 2 * b)
    c = np.zeros(5)
    assert _add_into(c, b, 2.0) == 5 and np.array_equal(a, c)
    assert specialisation(_add_into, (a, b, 3.0)) is f  # the same types: the same compiled function


def _labels(det: Detector, chunks) -> tuple[np.ndarray, ...]:
    out = [det.process(c) for c in chunks]
    det.finish()
    return tuple(np.concatenate([o[k] for o in out]) for k in range(3))


def test_detector_runs_read_only_events_through_the_dispatcher_with_the_same_labels():
    sc = toy_scene(seed=3, duration_s=0.3, drones=1, clutter=3, width=320, height=240)
    ev = sc.events
    edges = np.searchsorted(ev.t, np.arange(int(ev.t[0]), int(ev.t[-1]) + 2000, 2000))
    chunks = [ev.slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
    cfg = DetectorConfig()
    fast = Detector(width=sc.width, height=sc.height, config=cfg)
    assert fast._detect_events is not detect_events
    ref = _labels(fast, chunks)
    assert ref[0].any()  # the scene has labelled events: the comparison can fail

    def read_only(c):
        arrs = [np.array(a) for a in c]
        for a in arrs:
            a.flags.writeable = False
        return Events(*arrs)

    slow = Detector(width=sc.width, height=sc.height, config=cfg)
    calls = []
    slow._detect_events = lambda *a: calls.append(1)  # must not be used for read-only arrays
    got = _labels(slow, [read_only(c) for c in chunks])
    assert not calls
    for r, g in zip(ref, got):
        assert np.array_equal(r, g)
