"""Promotion and deletion of blobs: the detector's lifecycle rules, the verifier's promotion buffer (MT) and
AEMOT's no-classifier rule (seed paper §Learning-Based Verification and Dynamic Initialization).

Lifecycle, at every control step t (us), after the core's own checks (:func:`tracker.lifecycle.check_blob`:
inactive for ``BlobParams.inactive_us``, out of frame, ``max(l1, l2) > lambda_max`` or an axis ratio above
``max_axis_ratio``): a CANDIDATE idle for more than ``candidate_timeout_us`` is removed (LOST_REMOVED); any
other live blob with max(l1, l2) > ``max_lambda`` px is degenerate (LOST_DEGENERATE, not a small UAV); every
LOST slot loses its target and UAV identity.

Verification (``use_mt``): a blob is due when it has taken ``verify_min_events`` updates since its last
verification and is a CANDIDATE, or VALID and last verified at least ``reverify_us`` ago. Its 128x128 patch
(:func:`tracker.detector.verifier.render_patch`, centred on the centre predicted to t) gives
(y_k, phi_k) = f_phi(patch). With the buffer Y_i of the blob's last B = ``verify_buffer`` confidences, n_i
verifications so far (this one included) and D = ``direction_sets`` (the seed paper's phi_hat initialises the
velocity at the first D verifications; its "or corrects" is D >= 2B)::

    y_hat_i = y_k
    v_i     = s_i (cos phi_k, sin phi_k),  s_i = max(|v_EKF|, s_spawn)   (n_i <= D; a candidate, or direction unset)
    delete  if n_i >= B and all(Y_i < reject_threshold)
    promote if CANDIDATE, n_i >= B and all(Y_i > tau_y)        (CANDIDATE -> VALID)
    delete  if CANDIDATE and n_i >= 2B                          (never promoted)

No verifier (``use_mt=False``, AEMOT's test): a CANDIDATE with at least ``nomt_min_events`` updates becomes
VALID when P_xx, P_yy < ``nomt_pos_cov`` px^2 and max(l1, l2) < ``nomt_max_lambda`` px; y_hat = 1.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tracker.detector.config import DetectorConfig
from tracker.detector.state import DetectorState
from tracker.detector.verifier import PATCH, render_slots
from tracker.lifecycle import check_blob, mark_lost
from tracker.state import BlobState, CANDIDATE, LOST, LOST_DEGENERATE, LOST_REMOVED, VALID

KEEP, DELETE, PROMOTE = 0, 1, 2  # actions of promotion_kernel


@njit(cache=True, nogil=True)
def check_all(s, t, prm):
    """The core's lifecycle test (inactive, out of frame, degenerate shape) on every active slot at time t."""
    for i in range(s.status.shape[0]):
        st = s.status[i]
        if st == VALID or st == CANDIDATE:
            check_blob(s, i, t, prm)


@njit(cache=True, nogil=True)
def _max_nan(a, b):
    """np.maximum of two scalars (NaN if either is NaN)."""
    if np.isnan(a) or np.isnan(b):
        return np.nan
    return a if a >= b else b


@njit(cache=True, nogil=True)
def lifecycle_kernel(s, t, prm, candidate_timeout_us, max_lambda, uav_of):
    """The lifecycle rule of the module at time t (us), in place: :func:`check_all`, then candidates idle for
    more than ``candidate_timeout_us`` (LOST_REMOVED) and blobs with max(l1, l2) > ``max_lambda`` px
    (LOST_DEGENERATE) are marked lost (:func:`tracker.lifecycle.mark_lost`); every LOST slot loses its target
    and its UAV identity (``uav_of``)."""
    check_all(s, t, prm)
    status = s.status
    for i in range(status.shape[0]):
        st = status[i]
        if st != CANDIDATE and st != VALID:
            continue
        if st == CANDIDATE and t - s.t_update[i] > candidate_timeout_us:
            mark_lost(s, i, LOST_REMOVED)
        elif _max_nan(s.x[i, 4], s.x[i, 5]) > max_lambda:
            mark_lost(s, i, LOST_DEGENERATE)
    for i in range(status.shape[0]):
        if status[i] == LOST:
            s.target[i] = 0
            uav_of[i] = 0


def remove_blob(s: BlobState, ds: DetectorState, i: int) -> None:
    """Deletes slot ``i``: LOST_REMOVED if it is live (:func:`tracker.lifecycle.mark_lost`), no target, no UAV."""
    if s.status[i] in (CANDIDATE, VALID):
        mark_lost(s, i, LOST_REMOVED)
    s.target[i] = 0
    ds.uav_of[i] = 0


def due_for_verification(s: BlobState, ds: DetectorState, t_b: int, cfg: DetectorConfig) -> np.ndarray:
    """Slots due for verification at ``t_b`` us (the module's rule); their ``verified_t`` becomes ``t_b``."""
    due = (s.n_events - ds.verified_at >= cfg.verify_min_events) & (
        (s.status == CANDIDATE) | ((s.status == VALID) & (t_b - ds.verified_t >= cfg.reverify_us)))
    act = np.flatnonzero(due)
    ds.verified_t[act] = t_b
    return act


def render_blob_patches(s: BlobState, ds: DetectorState, act: np.ndarray, t_b: int, tau_us: float,
                        buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The verifier patches of slots ``act`` at ``t_b`` us (decay ``tau_us``) into ``buf[:len(act)]`` (float32
    [>= len(act), 128, 128]), each centred on the blob's centre predicted to ``t_b``: ``(patches, cx, cy)``."""
    out = buf[: act.size]
    dt = (t_b - s.t_pred[act]) * 1e-6
    cx = s.x[act, 0] + dt * s.x[act, 2]
    cy = s.x[act, 1] + dt * s.x[act, 3]
    render_slots(ds.ring_x, ds.ring_y, ds.ring_t, ds.ring_s, ds.ring_n, np.asarray(act, np.int64), cx, cy,
                 np.int64(t_b), float(tau_us), out)
    return out, cx, cy


def patch_buffer(buf: np.ndarray, n: int) -> np.ndarray:
    """``buf`` when it holds ``n`` patches, else a new zeroed float32[n, 128, 128]."""
    return buf if buf.shape[0] >= n else np.zeros((n, PATCH, PATCH), np.float32)


@njit(cache=True, nogil=True)
def promotion_kernel(act, y, phi, n_events, status, X, conf, n_conf, y_hat, dir_set, spawn_speed, verified_at,
                     buffer, reject_threshold, tau_y, direction_sets, action):
    """The promotion buffer (the module's rule) for the scored blobs ``act[k]`` (confidence y[k], direction
    phi[k] rad), in place on the core's ``status``, ``X`` and the detector's per-slot arrays:

    * y_k enters the blob's confidence ring (``conf``, 2B long), y_hat = y_k, ``verified_at`` = its events;
    * at its first ``direction_sets`` verifications a candidate (or a valid blob whose direction was never set)
      gets v = s (cos phi, sin phi), s = max(|v_EKF|, spawn speed) px/s (0: never);
    * the blob's last min(B, n) confidences all < ``reject_threshold`` (n >= B): ``action[k]`` = DELETE;
      else for a candidate: all > ``tau_y`` (n >= B): ``status`` = VALID, ``action[k]`` = PROMOTE; n >= 2B:
      DELETE; otherwise KEEP.
    """
    L = conf.shape[1]
    B = buffer
    for k in range(act.shape[0]):
        i = act[k]
        verified_at[i] = n_events[i]
        conf[i, n_conf[i] % L] = y[k]
        n_conf[i] += 1
        y_hat[i] = y[k]
        nb = n_conf[i]
        low = True
        high = True
        for j in range(min(B, nb)):
            c = conf[i, (nb - 1 - j) % L]
            low = low and c < reject_threshold
            high = high and c > tau_y
        if nb <= direction_sets and (not dir_set[i] or status[i] == CANDIDATE):
            speed = np.hypot(X[i, 2], X[i, 3])
            if spawn_speed[i] > speed:
                speed = spawn_speed[i]
            X[i, 2] = speed * np.cos(phi[k])
            X[i, 3] = speed * np.sin(phi[k])
            dir_set[i] = True
        a = KEEP
        if nb >= B and low:
            a = DELETE
        elif status[i] == CANDIDATE:
            if nb >= B and high:
                status[i] = VALID
                a = PROMOTE
            elif nb >= 2 * B:
                a = DELETE
        action[k] = a


def apply_verification(s: BlobState, ds: DetectorState, act: np.ndarray, y: np.ndarray, phi: np.ndarray,
                       cfg: DetectorConfig) -> tuple[int, int]:
    """The promotion buffer for the verified slots ``act`` (y_hat ``y``, phi_hat ``phi`` rad), deleting the
    rejected blobs (:func:`remove_blob`). Returns ``(promoted, rejected)``."""
    action = np.zeros(act.size, np.int64)
    promotion_kernel(act, np.ascontiguousarray(y, np.float64), np.ascontiguousarray(phi, np.float64),
                     s.n_events, s.status, s.x, ds.conf, ds.n_conf, ds.y_hat, ds.dir_set, ds.spawn_speed,
                     ds.verified_at, int(cfg.verify_buffer), float(cfg.reject_threshold), float(cfg.tau_y),
                     int(cfg.direction_sets), action)
    rej = act[action == DELETE]
    for i in rej.tolist():
        remove_blob(s, ds, i)
    return int(np.count_nonzero(action == PROMOTE)), int(rej.size)


def promote_without_verifier(s: BlobState, ds: DetectorState, cfg: DetectorConfig) -> int:
    """AEMOT's no-classifier promotion (``use_mt=False``, the module's rule); returns the number promoted."""
    cand = np.flatnonzero((s.status == CANDIDATE) & (s.n_events >= cfg.nomt_min_events))
    n = 0
    for i in cand:
        if (s.P[i, 0, 0] < cfg.nomt_pos_cov and s.P[i, 1, 1] < cfg.nomt_pos_cov
                and max(s.x[i, 4], s.x[i, 5]) < cfg.nomt_max_lambda):
            s.status[i] = VALID
            ds.y_hat[i] = 1.0
            n += 1
    return n
