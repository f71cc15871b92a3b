"""Plain NumPy / Python versions of the detector's Numba control kernels, the oracles of the tests.

Each function does what the named kernel does, written out directly, on the same objects:

* :func:`lifecycle_reference` - ``Detector._lifecycle`` (:func:`tracker.detector.promotion.lifecycle_kernel`);
* :func:`verify_reference` - ``Detector._verify`` with the promotion buffer in Python
  (:func:`tracker.detector.promotion.promotion_kernel`);
* :func:`prune_merge_reference` - :meth:`tracker.detector.gmphd.GmPhd.prune_merge` with NumPy's inverse
  (:func:`tracker.detector.gmphd.prune_merge_kernel`).
"""

from __future__ import annotations

import numpy as np

from tracker.associate import grid_remove
from tracker.detector.gmphd import GmPhd, _merge
from tracker.detector.pipeline import Detector
from tracker.detector.promotion import check_all
from tracker.state import CANDIDATE, LOST, LOST_DEGENERATE, LOST_REMOVED, VALID


def _lose(det: Detector, i: int, reason: int) -> None:
    """Slot ``i`` LOST with ``reason`` (if live) and out of the core's grid; no target, no UAV identity."""
    s = det.trk.state
    if s.status[i] in (CANDIDATE, VALID):
        s.status[i] = LOST
        s.reason[i] = reason
        grid_remove(s, i)
    s.target[i] = 0
    det.state.uav_of[i] = 0


def lifecycle_reference(det: Detector, t_b: int) -> None:
    """The core's checks, then candidates idle > ``candidate_timeout_us`` removed and blobs with an axis over
    ``max_lambda`` degenerate; every LOST slot without target and UAV identity."""
    cfg = det.cfg
    s = det.trk.state
    check_all(s, t_b, det.trk.prm)
    act = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
    idle = t_b - s.t_update[act]
    drop = (s.status[act] == CANDIDATE) & (idle > cfg.candidate_timeout_us)
    big = ~drop & (np.maximum(s.x[act, 4], s.x[act, 5]) > cfg.max_lambda)
    for i in act[drop]:
        _lose(det, int(i), LOST_REMOVED)
    for i in act[big]:
        _lose(det, int(i), LOST_DEGENERATE)
    lost = np.flatnonzero(s.status == LOST)
    s.target[lost] = 0
    det.state.uav_of[lost] = 0


def verify_reference(det: Detector, t_b: int) -> None:
    """Verification at ``t_b`` us with the promotion buffer (the rule of :mod:`tracker.detector.promotion`)
    written out per blob."""
    scored = det.score_due(t_b)
    if scored is None:
        return
    act, y, phi = scored
    cfg = det.cfg
    s, ds = det.trk.state, det.state
    B = int(cfg.verify_buffer)
    L = ds.conf.shape[1]
    for k, i in enumerate(act):
        i = int(i)
        ds.verified_at[i] = s.n_events[i]
        ds.conf[i, ds.n_conf[i] % L] = y[k]
        ds.n_conf[i] += 1
        ds.y_hat[i] = y[k]
        nb = ds.n_conf[i]
        last = ds.conf[i, [(nb - 1 - j) % L for j in range(min(B, nb))]]
        if nb <= cfg.direction_sets and (not ds.dir_set[i] or s.status[i] == CANDIDATE):
            speed = max(float(np.hypot(s.x[i, 2], s.x[i, 3])), ds.spawn_speed[i])
            s.x[i, 2], s.x[i, 3] = speed * np.cos(phi[k]), speed * np.sin(phi[k])
            ds.dir_set[i] = True
        if nb >= B and np.all(last < cfg.reject_threshold):
            _lose(det, i, LOST_REMOVED)
            det.stats.rejected += 1
        elif s.status[i] == CANDIDATE:
            if nb >= B and np.all(last > cfg.tau_y):
                s.status[i] = VALID
                det.stats.promoted += 1
            elif nb >= 2 * B:
                _lose(det, i, LOST_REMOVED)
                det.stats.rejected += 1


def prune_merge_reference(f: GmPhd) -> None:
    """Prune (w < T), merge with NumPy's inverses (the merge loop itself is the shared ``_merge``), cap at
    J_max by weight, in place on ``f``."""
    keep = f.w >= f.prune_t
    w, m, P, lab = f.w[keep], f.m[keep], f.P[keep], f.label[keep]
    if w.size == 0:
        f.w, f.m, f.P, f.label = w, m, P, lab
        return
    ow, om, oP, ol, k = _merge(np.ascontiguousarray(w), np.ascontiguousarray(m), np.ascontiguousarray(P),
                               np.ascontiguousarray(lab), np.linalg.inv(P), f.merge_u, f.w_cap)
    w, m, P, lab = ow[:k], om[:k], oP[:k], ol[:k]
    if w.size > f.j_max:
        top = np.argsort(-w, kind="stable")[: f.j_max]
        w, m, P, lab = w[top], m[top], P[top], lab[top]
    f.w, f.m, f.P, f.label = w, m, P, lab
