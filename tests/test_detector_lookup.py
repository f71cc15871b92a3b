"""The early rejection of the detector's per-event loop (tracker.detector.kernels.CellLookup) answers exactly what
the core's scan of the 3x3 grid cells (tracker.associate.blob_near_a) answers, on random blobs and events, after
random moves, and inside a detector run where blobs move between cells during a chunk."""

from __future__ import annotations

import numpy as np

from tracker.associate import blob_near_a, grid_place, grid_remove
from tracker.detector.config import DetectorConfig
from tracker.detector.kernels import new_cell_lookup, rebuild_near, sync_cell_a
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene
from tracker.state import VALID, new_state

W, H = 333, 217   # not a multiple of the cell size: partial cells at the right and bottom border


def _brute(s, xs, ys):
    return np.array([blob_near_a(s.head, s.grid, int(x), int(y)) for x, y in zip(xs, ys)])


def _lookup(lut, xs, ys):
    return lut.near[lut.row_off[ys] + lut.col[xs]] > 0


def _scatter(s, rng, n):
    for i in range(n):
        s.status[i] = VALID
        s.x[i, 0], s.x[i, 1] = rng.uniform(-5, W + 5), rng.uniform(-5, H + 5)   # clamped into border cells
        grid_place(s, i)


def test_lookup_equals_the_scan_on_random_blobs_and_events():
    rng = np.random.default_rng(3)
    for cell_px, n_blobs in ((48.0, 6), (48.0, 0), (20.0, 25), (7.0, 40)):
        s = new_state(64, width=W, height=H, ring_len=4, cell_px=cell_px)
        _scatter(s, rng, n_blobs)
        lut = new_cell_lookup(s.grid, width=W, height=H, sae_cell=32)
        rebuild_near(s.head, s.grid, lut.occ, lut.near)
        xs, ys = rng.integers(0, W, 4000), rng.integers(0, H, 4000)
        expect = _brute(s, xs, ys)
        np.testing.assert_array_equal(_lookup(lut, xs, ys), expect)
        assert n_blobs == 0 or 0 < expect.sum() < expect.size  # both answers occur
        np.testing.assert_array_equal(lut.sae_col[xs], xs // 32)
        np.testing.assert_array_equal(lut.sae_row[ys], ys // 32)


def test_synced_cells_follow_random_moves_and_removals():
    rng = np.random.default_rng(4)
    s = new_state(64, width=W, height=H, ring_len=4, cell_px=20.0)
    _scatter(s, rng, 30)
    lut = new_cell_lookup(s.grid, width=W, height=H, sae_cell=32)
    rebuild_near(s.head, s.grid, lut.occ, lut.near)
    xs, ys = rng.integers(0, W, 3000), rng.integers(0, H, 3000)
    for step in range(300):
        i = int(rng.integers(0, 30))
        old = int(s.cell[i])
        if rng.random() < 0.15 and old >= 0:
            grid_remove(s, i)
        else:
            s.x[i, 0] = np.clip(s.x[i, 0] + rng.normal(0, 25), 0, W - 1)
            s.x[i, 1] = np.clip(s.x[i, 1] + rng.normal(0, 25), 0, H - 1)
            grid_place(s, i)
        for c in {old, int(s.cell[i])} - {-1}:
            sync_cell_a(s.head, s.grid, lut.occ, lut.near, c)
        if step % 30 == 0:
            np.testing.assert_array_equal(_lookup(lut, xs, ys), _brute(s, xs, ys))
    ref = new_cell_lookup(s.grid, width=W, height=H, sae_cell=32)
    rebuild_near(s.head, s.grid, ref.occ, ref.near)
    np.testing.assert_array_equal(lut.occ, ref.occ)
    np.testing.assert_array_equal(lut.near, ref.near)


def test_lookup_stays_exact_through_a_detector_run():
    sc = toy_scene(seed=11, duration_s=0.3, drones=2, clutter=4, width=480, height=320)
    det = Detector(width=sc.width, height=sc.height, config=DetectorConfig())
    ev = sc.events
    moved = 0
    cells0 = det.trk.state.cell.copy()
    for a in range(0, ev.size, 1500):   # chunks end inside control steps: the kernel's own syncs are checked
        b = min(a + 1500, ev.size)
        det.process(ev.slice(a, b))
        s = det.trk.state
        moved += int(np.sum((s.cell != cells0) & (s.cell >= 0) & (cells0 >= 0)))
        cells0 = s.cell.copy()
        ref = new_cell_lookup(s.grid, width=sc.width, height=sc.height, sae_cell=det.cfg.mce_cell)
        rebuild_near(s.head, s.grid, ref.occ, ref.near)
        np.testing.assert_array_equal(det._lut.occ, ref.occ)
        np.testing.assert_array_equal(det._lut.near, ref.near)
    assert moved > 0 and det.stats.candidates > 0   # blobs did cross cells inside chunks
