"""Numba kernels of the detector's per-event loop on the shared tracker core.

Per event (``detect_events``), in time order:

1. :func:`detector_event` (the core's step: association valid-then-candidates over the spatial grid,
   EKF predict + update of a uniquely associated blob, predict-only for an ambiguous event, and the support
   test that gives the event's UAV identity from the VALID blobs whose ``target`` the MCC set);
2. an unassociated event goes into the SAE and the MCE throttling grid (:func:`tracker.detector.sae.sae_add`);
3. an event that updated a blob goes into that blob's patch ring (x, y, t, polarity) for the verifier;
4. outputs: label (1 inside the support of a blob of a UAV track), target (the UAV id), score (the UAV's score).

Nothing here allocates per event.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tracker.associate import associate, gather, grid_place
from tracker.lifecycle import check_blob
from tracker.predict import predict_blob
from tracker.state import AMBIGUOUS, CANDIDATE, UNASSOCIATED, VALID
from tracker.support import support_target
from tracker.update import update_blob


@njit(cache=True, nogil=True)
def detector_event(s, prm, ex, ey, sg, t, work, slots, dist, min_update_us):
    """The core's per-event step (:func:`tracker.propagate.process_event`: gather, support target, AEMOT
    association, EKF predict + update or predict-only) with one addition: a blob takes an EKF update at most once
    per ``min_update_us`` of event time; an event that gates to it in between is still assigned to it (it
    feeds the blob's patch and gets its label) but does not update the filter. 0 = every event updates."""
    n = gather(s, ex, ey, sg, t, prm, slots, dist)
    if n == 0:
        return UNASSOCIATED, 0
    tgt = support_target(s, prm, slots, dist, n)
    res, k = associate(s, prm, slots, dist, n)
    if res >= 0:
        if t - s.t_update[res] >= min_update_us or s.n_events[res] < 8:
            predict_blob(s, res, t, prm)
            update_blob(s, res, ex, ey, sg, t, prm, work)
            if check_blob(s, res, t, prm):
                grid_place(s, res)
    elif res == AMBIGUOUS:
        for j in range(k):
            i = slots[j]
            predict_blob(s, i, t, prm)
            s.n_ambiguous[i] += 1
            grid_place(s, i)
    return res, tgt


@njit(cache=True, nogil=True)
def detect_events(s, prm, xs, ys, ts, ps, i0, i1, work, slots, dist,
                  T, cell_n, cell_x, cell_y, cell_t, cell,
                  ring_x, ring_y, ring_t, ring_s, ring_head, ring_n,
                  uav_ids, uav_scores, out_label, out_target, out_score, min_update_us):
    """Runs events ``i0..i1-1`` of a chunk (forward time) through the core and the detector's per-event state."""
    rlen = ring_x.shape[1]
    n_uav = uav_ids.shape[0]
    for k in range(i0, i1):
        t = ts[k]
        sg = 1.0 if ps[k] > 0 else -1.0
        ex = np.float64(xs[k])
        ey = np.float64(ys[k])
        res, tgt = detector_event(s, prm, ex, ey, sg, t, work, slots, dist, min_update_us)
        if res == UNASSOCIATED:
            xi = np.int64(xs[k])
            yi = np.int64(ys[k])
            T[yi, xi] = t
            gy = yi // cell
            gx = xi // cell
            cell_n[gy, gx] += 1
            cell_x[gy, gx] = xi
            cell_y[gy, gx] = yi
            cell_t[gy, gx] = t
        elif res >= 0:
            h = ring_head[res]
            ring_x[res, h] = ex
            ring_y[res, h] = ey
            ring_t[res, h] = t
            ring_s[res, h] = sg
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
def check_all(s, t, prm):
    """The core's lifecycle test (inactive, out of frame, degenerate shape) on every active slot at time t."""
    for i in range(s.status.shape[0]):
        st = s.status[i]
        if st == VALID or st == CANDIDATE:
            check_blob(s, i, t, prm)
