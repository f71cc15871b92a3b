"""Loading every kernel of a detector configuration before a live stream starts.

Numba loads a cached kernel the first time it is called. A detector that meets its first candidate, first
verification or first UAV half a second into a live stream therefore stalls there while those kernels load
(0.10-0.17 CPU s in all on one core, docs/detector.md "Real-time factor"). :func:`warm_up` moves those loads
before the stream: it runs a throwaway detector with the same configuration (and verifier) on a small built-in
scene (:func:`tracker.detector.toyscene.toy_scene`: one drone, oscillating edges, uniform noise) that reaches
every role: MCE, spawn, verification, promotion and deletion, the clutter map, MCC and GM-PHD, the track table.
The detector that then runs the stream starts with every kernel loaded (tested: it loads none). The cached
kernels load as ``esuav detect`` loads them, without the compiler's registry refresh
(:func:`dataset.numba_start.lean_cache_loads`; a kernel missing from the cache compiles as usual).
"""

from __future__ import annotations

import numpy as np

from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.verifier import Verifier
from tracker.lifecycle import mark_lost
from tracker.specialisation import specialisation
from tracker.state import LOST_REMOVED

# the warm-up scene: small and short, enough for drones to be verified and promoted and for clutter to fail
WARM_SCENE = dict(seed=0, duration_s=0.3, drones=2, width=256, height=192, clutter=3, clutter_rate=60_000.0,
                  noise_rate=20_000.0, drone_rate=80_000.0, size=20.0)
WARM_SLICE_US = 1000  # fed in 1 ms slices, as a live stream comes


def warm_up(config: DetectorConfig | None = None, *, verifier: Verifier | None = None) -> None:
    """Runs a throwaway detector of ``config`` on the warm-up scene so that every kernel it uses is loaded.

    ``verifier``: the verifier the live detector will use (its patch counter is left as it was); default: the
    packaged weights (loaded here and dropped). Nothing else is shared with later detectors."""
    from dataset.numba_start import lean_cache_loads
    from tracker.detector.toyscene import toy_scene

    with lean_cache_loads():  # cached kernels load without the compiler's registry refresh (dataset/numba_start.py)
        _run_warm_scene(config or DetectorConfig(), verifier, toy_scene(**WARM_SCENE))


def _run_warm_scene(config: DetectorConfig, verifier: Verifier | None, sc) -> None:
    n_before = verifier.n_patches if verifier is not None else 0
    det = Detector(width=sc.width, height=sc.height, config=config, verifier=verifier)
    ev = sc.events
    edges = np.searchsorted(ev.t, np.arange(int(ev.t[0]), int(ev.t[-1]) + WARM_SLICE_US + 1, WARM_SLICE_US))
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            det.process(ev.slice(int(a), int(b)))
    det.finish()
    # the verifier's deletion of a live blob calls mark_lost from Python; whether the scene has one depends on the
    # variant, so its specialisation is loaded directly (without running it)
    specialisation(mark_lost, (det.trk.state, 0, LOST_REMOVED))
    if verifier is not None:
        verifier.n_patches = n_before
