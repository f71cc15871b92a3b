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

Nothing here allocates per event.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tracker.associate import blob_near_a
from tracker.propagate import event_a
from tracker.state import UNASSOCIATED


@njit(cache=True, nogil=True, error_model="numpy")
def detect_events(s, prm, xs, ys, ts, ps, i0, i1, work, slots, dist,
                  T, cell_n, cell_x, cell_y, cell_t, cell,
                  ring_x, ring_y, ring_t, ring_s, ring_head, ring_n,
                  uav_ids, uav_scores, out_label, out_target, out_score):
    """Runs events ``i0..i1-1`` of a chunk (forward time) through the core and the detector's per-event state.

    The state's arrays are unpacked once and the per-event kernels inlined (as in
    :func:`tracker.propagate.process_chunk`); an event with no blob in the 3x3 grid cells around it (the only
    cells the gather looks at) goes straight to the SAE.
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
    for k in range(i0, i1):
        t = ts[k]
        xi = np.int64(xs[k])
        yi = np.int64(ys[k])
        if blob_near_a(head, grid, xi, yi):
            sg = 1.0 if ps[k] > 0 else -1.0
            ex = np.float64(xs[k])
            ey = np.float64(ys[k])
            res, tgt = event_a(X, Pc, status, reason, tgt_of, t_start, t_pred, t_update, t_end, n_events,
                                        n_ambiguous, c_ring_w, c_ring_b, rate, c_ring_head, c_ring_n, gcell, nxt,
                                        prv, head, grid, bg, prm, ex, ey, sg, t, work, slots, dist)
        else:
            res = UNASSOCIATED
            tgt = 0
        if res == UNASSOCIATED:
            T[yi, xi] = t
            gy = yi // cell
            gx = xi // cell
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
def time_ordered(t):
    """True when ``t`` never decreases."""
    for k in range(1, t.shape[0]):
        if t[k] < t[k - 1]:
            return False
    return True

