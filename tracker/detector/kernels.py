"""Numba kernels of the detector's per-event loop on the shared tracker core.

Per event (``detect_events``), in time order:

1. the core's step, :func:`tracker.propagate.event_a` (association valid-then-candidates over the spatial grid,
   EKF predict + update of a uniquely associated blob, predict-only for an ambiguous event, and the support
   test that gives the event's UAV identity from the VALID blobs whose ``target`` the MCC set), with the
   detector's throttle (``prm[I_MIN_UPDATE_US]``): a blob takes an EKF update at most once per ``min_update_us`` of event time (events in
   between are still assigned to it: patch ring, labels);
2. an unassociated event goes into the SAE and the MCE throttling grid (:func:`tracker.detector.sae.sae_add`);
3. an event that updated a blob goes into that blob's patch ring (x, y, t, polarity) for the verifier;
4. outputs: label (1 inside the support of a blob of a UAV track), target (the UAV id), score (the UAV's score).

Every unassociated event (early-rejected or not) is counted in the core's ``bg[1]``; the control step turns the
count into the background density ``bg[0]`` (:func:`tick_background_step`).

Early rejection: an event whose pixel has no blob listed in the 3x3 cells of the core's spatial grid around it
(the only cells :func:`tracker.associate.gather_a` looks at) goes straight to step 2. The test reads one byte,
``near[cell(x, y)]``, of a :class:`CellLookup`: ``occ[c]`` = 1 when grid cell c lists a blob (``head[c] >= 0``)
and ``near[c] = sum_{c' in 3x3(c)} occ[c']``, with cell indices and the SAE cells from per-row / per-column
tables (no integer division per event). ``near`` is rebuilt from ``head`` when the kernel starts (the control
step moves blobs) and kept exact inside it: only an event that reaches :func:`tracker.propagate.event_a` can move
blobs between cells (the blobs it gated, all listed in the 3x3 cells around it, to the cells ``cell`` now gives),
so after such an event those cells' occupancy is compared with ``head`` and every change is added to ``near``.
The outputs are those of a scan with :func:`tracker.associate.blob_near_a` (test against it on random blobs).

Nothing here allocates per event.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from typing import NamedTuple

from tracker.params import I_GATE
from tracker.propagate import event_a, tick_background_dt_a
from tracker.state import AMBIGUOUS, UNASSOCIATED


class CellLookup(NamedTuple):
    """Per-pixel tables of the per-event loop for a sensor of ``W x H`` px, a core grid of ``G`` cells and the
    SAE's throttling grid.

    Fields:
        occ      uint8[G]   1 when the core's grid cell lists a blob (``head[c] >= 0``)
        near     uint8[G]   occupied cells among the 3x3 cells around c (0..9)
        row_off  int64[H]   ``(y // cell_px) * n_cols`` of the core's grid
        col      int64[W]   ``x // cell_px``
        sae_row  int64[H]   ``y // mce_cell``; ``sae_col`` int64[W] ``x // mce_cell``
    """

    occ: np.ndarray
    near: np.ndarray
    row_off: np.ndarray
    col: np.ndarray
    sae_row: np.ndarray
    sae_col: np.ndarray


def new_cell_lookup(grid: np.ndarray, *, width: int, height: int, sae_cell: int) -> CellLookup:
    """Tables for the core grid ``grid`` (``BlobState.grid``: ``[cell_px, n_cols, n_rows]``) on a ``width x
    height`` px sensor and an SAE grid of ``sae_cell`` px; ``occ`` and ``near`` are filled by the kernel."""
    cell, ncol, nrow = (int(v) for v in grid)
    g = ncol * nrow
    return CellLookup(np.zeros(g, np.uint8), np.zeros(g, np.uint8),
                      (np.arange(int(height), dtype=np.int64) // cell) * ncol,
                      np.arange(int(width), dtype=np.int64) // cell,
                      np.arange(int(height), dtype=np.int64) // int(sae_cell),
                      np.arange(int(width), dtype=np.int64) // int(sae_cell))


@njit(cache=True, nogil=True)
def rebuild_near(head, grid, occ, near):
    """``occ`` and ``near`` of :class:`CellLookup` from the grid's ``head`` (every cell)."""
    ncol = grid[1]
    nrow = grid[2]
    for c in range(ncol * nrow):
        occ[c] = 1 if head[c] >= 0 else 0
        near[c] = 0
    for cy in range(nrow):
        for cx in range(ncol):
            if occ[cy * ncol + cx] != 0:
                for yy in range(max(cy - 1, 0), min(cy + 2, nrow)):
                    for xx in range(max(cx - 1, 0), min(cx + 2, ncol)):
                        near[yy * ncol + xx] += 1


@njit(cache=True, nogil=True, inline="always")
def sync_cell_a(head, grid, occ, near, c):
    """Brings ``occ[c]`` in line with ``head[c]`` and adds the change to ``near`` of the 3x3 cells around c."""
    now = 1 if head[c] >= 0 else 0
    if now == occ[c]:
        return
    occ[c] = now
    ncol = grid[1]
    nrow = grid[2]
    cy = c // ncol
    cx = c - cy * ncol
    for yy in range(max(cy - 1, 0), min(cy + 2, nrow)):
        for xx in range(max(cx - 1, 0), min(cx + 2, ncol)):
            if now:
                near[yy * ncol + xx] += 1
            else:
                near[yy * ncol + xx] -= 1


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def detect_events(s, prm, xs, ys, ts, ps, i0, i1, work, slots, dist,
                  T, cell_n, cell_x, cell_y, cell_t, lut,
                  ring_x, ring_y, ring_t, ring_s, ring_head, ring_n,
                  uav_ids, uav_scores, out_label, out_target, out_score):
    """Runs events ``i0..i1-1`` of a chunk (forward time) through the core and the detector's per-event state.

    The state's arrays are unpacked once and the per-event kernels inlined (as in
    :func:`tracker.propagate.process_chunk`); an event with no blob in the 3x3 grid cells around it (the only
    cells the gather looks at) goes straight to the SAE (``lut``: :class:`CellLookup`, the module's early
    rejection). Compiled without Numba's reference counting (``_nrt=False``; it allocates nothing), as the
    core's chunk kernels are: otherwise every inlined call that takes arrays increments and decrements their
    counts, about half of this kernel's time (``python benchmarks/detect_profile.py``).
    """
    X = s.x
    Pc = s.P
    status = s.status
    reason = s.reason
    tgt_of = s.target
    t_start = s.t_start
    t_pred = s.t_pred
    t_update = s.t_update
    t_end = s.t_end
    n_events = s.n_events
    n_ambiguous = s.n_ambiguous
    c_ring_w = s.ring_w
    c_ring_b = s.ring_b
    rate = s.rate
    c_ring_head = s.ring_head
    c_ring_n = s.ring_n
    gcell = s.cell
    nxt = s.nxt
    prv = s.prv
    head = s.head
    grid = s.grid
    bg = s.bg
    rlen = ring_x.shape[1]
    n_uav = uav_ids.shape[0]
    occ, near, row_off, col, sae_row, sae_col = lut
    ncol = grid[1]
    nrow = grid[2]
    rebuild_near(head, grid, occ, near)
    for k in range(i0, i1):
        t = ts[k]
        xi = np.int64(xs[k])
        yi = np.int64(ys[k])
        if near[row_off[yi] + col[xi]] == 0:
            # early reject: no blob in the 3x3 grid cells around the event (counted as background, as the
            # core's unassociated events are)
            bg[1] += 1.0
            res = UNASSOCIATED
            tgt = 0
        else:
            sg = 1.0 if ps[k] > 0 else -1.0
            ex = np.float64(xs[k])
            ey = np.float64(ys[k])
            res, tgt = event_a(X, Pc, status, reason, tgt_of, t_start, t_pred, t_update, t_end, n_events,
                               n_ambiguous, c_ring_w, c_ring_b, rate, c_ring_head, c_ring_n, gcell, nxt,
                               prv, head, grid, bg, prm, ex, ey, sg, t, work, slots, dist)
        if res != UNASSOCIATED:
            # the blobs this event moved left cells among the 3x3 around it and entered the cells gcell gives
            ccx = col[xi]
            ccy = row_off[yi] // ncol
            for yy in range(max(ccy - 1, 0), min(ccy + 2, nrow)):
                for xx in range(max(ccx - 1, 0), min(ccx + 2, ncol)):
                    sync_cell_a(head, grid, occ, near, yy * ncol + xx)
            if res >= 0:
                if gcell[res] >= 0:
                    sync_cell_a(head, grid, occ, near, gcell[res])
            elif res == AMBIGUOUS:
                # the predicted blobs lead ``slots`` (associate_a's order, statuses unchanged); a stale entry
                # after them that passes the same test only costs a redundant sync
                tier = status[slots[0]]
                gate = prm[I_GATE]
                for j in range(slots.shape[0]):
                    q = slots[j]
                    if status[q] != tier or not dist[j] < gate:
                        break
                    if gcell[q] >= 0:
                        sync_cell_a(head, grid, occ, near, gcell[q])
        if res == UNASSOCIATED:
            T[yi, xi] = t
            gy = sae_row[yi]
            gx = sae_col[xi]
            cell_n[gy, gx] += 1
            cell_x[gy, gx] = xi
            cell_y[gy, gx] = yi
            cell_t[gy, gx] = t
        elif res >= 0:
            h = ring_head[res]
            ring_x[res, h] = xs[k]
            ring_y[res, h] = ys[k]
            ring_t[res, h] = t
            ring_s[res, h] = 1.0 if ps[k] > 0 else -1.0
            h += 1
            if h == rlen:
                h = 0
            ring_head[res] = h
            if ring_n[res] < rlen:
                ring_n[res] += 1
        if tgt > 0:
            out_label[k] = 1
            out_target[k] = tgt
            sc = 0.0
            for u in range(n_uav):
                if uav_ids[u] == tgt:
                    sc = uav_scores[u]
                    break
            out_score[k] = sc
        else:
            out_label[k] = 0
            out_target[k] = 0
            out_score[k] = 0.0


@njit(cache=True, nogil=True)
def tick_background_step(clock, bg, prm, dt_us):
    """The core's background density estimate (:func:`tracker.propagate.tick_background_dt_a`) on the detector's
    control clock, every ``dt_us`` us; the EKF's background weight beta (:func:`tracker.update.update_a`) reads
    ``bg[0]`` when ``BlobParams.bg_density`` is -1."""
    tick_background_dt_a(clock, bg, prm, dt_us)


@njit(cache=True, nogil=True)
def time_ordered(t):
    """True when ``t`` never decreases."""
    for k in range(1, t.shape[0]):
        if t[k] < t[k - 1]:
            return False
    return True

