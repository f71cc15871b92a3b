"""Shared fixtures: paths of the real recordings and a tmp folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = Path(os.environ.get("ESUAV_REAL_DATA", REPO.parent / "shared" / "data" / "real"))


@pytest.fixture(scope="session")
def real_data() -> Path:
    if not REAL_DATA.is_dir():
        pytest.skip(f"real recordings not found at {REAL_DATA} (set ESUAV_REAL_DATA)")
    return REAL_DATA


@pytest.fixture(scope="session", autouse=True)
def warm_propagation_kernels() -> None:
    """Compiles (or loads from ``NUMBA_CACHE_DIR``) the plain and UAV propagation kernels once per run, on a
    tiny drone in both directions, so that a test with a deadline does not pay the first compile."""
    import numpy as np

    from dataset.events import Events
    from tracker.uav.options import UavOptions
    from tracker.uav.tracker import make_tracker

    rng = np.random.default_rng(0)
    n = 4000
    t = np.sort(rng.integers(0, 200_000, n))
    x = 40 + t * 1e-4 + rng.normal(0, 1.5, n)
    y = 30 + rng.normal(0, 1.5, n)
    ev = Events.from_arrays(np.clip(x, 0, 79), np.clip(y, 0, 59), t, rng.integers(0, 2, n))
    for uavs in (None, {1: UavOptions(enabled=False)}):
        for direction in (1, -1):
            trk = make_tracker(width=80, height=60, direction=direction, uavs=uavs)
            seed_t = 0 if direction == 1 else 199_999
            trk.seed(blob_id=1, target=1, t_us=seed_t, x=float(x[0 if direction == 1 else -1]), y=30.0)
            chunk = ev if direction == 1 else Events.from_arrays(ev.x[::-1], ev.y[::-1], ev.t[::-1], ev.p[::-1])
            trk.step(chunk)
