"""The ASUMOT detector: the per-event loop on the shared tracker core plus the control layer (Algorithm 1).

Per event (Numba, :mod:`tracker.detector.kernels`): association with valid then candidate blobs and the EKF
update (the core), SAE update for an unassociated event, the blob's patch ring, and the event's label from the
supports of the blobs that belong to UAV tracks.

Every ``step_us`` (5 ms) of event time, the control layer (Python, batched):

1. blob lifecycle: the core's checks (inactive, out of frame, degenerate), candidates idle for
   ``candidate_timeout_us``, blobs larger than ``max_lambda``;
2. MCE on the throttling grid (at most one evaluation per ``mce_cell`` cell with >= ``mce_min_events``
   unassociated events in the step and no evaluation in the last ``mce_cooldown_us``, at its latest event,
   far from existing blobs; least recently evaluated cells first, at most ``mce_max_per_step`` evaluations);
   a trigger spawns a CANDIDATE (zero velocity; ``--tiny`` runs MCE on one step in ``tiny_mce_every``, at most
   ``tiny_max_per_step`` evaluations);
3. verification (MT): blobs with ``verify_min_events`` new events get their 128x128 patch scored; a candidate
   whose last ``verify_buffer`` confidences all exceed ``tau_y`` becomes VALID and its velocity is set to
   s (cos phi_hat, sin phi_hat), s = max(|v_EKF|, plane-fit speed at its spawn); a blob whose buffer is all below
   ``reject_threshold`` (or a candidate that stays unpromoted for 2 buffers) is deleted. ``use_mt=False``: AEMOT's
   test (P_xx, P_yy < ``nomt_pos_cov`` and lambda < ``nomt_max_lambda``), y_hat = 1;
4. MCC of the VALID blobs against the predicted UAV tracks, then the weighted GM-PHD (predict, measurement-
   driven births for new groups, update with omega, prune/merge, extract); the blobs of a group take its UAV
   identity (the core's ``target``, which labels the events in their supports from then on); a UAV with no
   associated group for ``uav_termination_us`` ends. ``use_mcc=False`` (the ablation, one blob, one object):
   no MCC, no GM-PHD; every VALID blob is a UAV with its own identity.

Every ``frame_us`` (33.33 ms): one row per live UAV in ``uav_tracks`` (t_us, target, cx, cy, x0, y0, x1, y1,
score) with the box the union of its blobs' 2-sigma ellipses.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from dataset.errors import EsuavError
from dataset.events import Events
from tracker.associate import grid_remove
from tracker.blobs import BlobTracker
from tracker.lifecycle import free_slot, initiate_slot
from tracker.detector.config import DetectorConfig
from tracker.detector.gmphd import BIRTH, GmPhd
from tracker.detector.kernels import check_all, detect_events, lifecycle_kernel, time_ordered
from tracker.detector.mcc import cluster
from tracker.detector.mce import MotionConsistencyEstimator
from tracker.detector.sae import new_sae
from tracker.detector.verifier import Verifier, promotion_kernel, render_slots
from tracker.params import BlobParams
from tracker.state import CANDIDATE, LOST, LOST_DEGENERATE, LOST_REMOVED, NO_END, VALID

TABLE_COLUMNS = ("t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1", "score")


@njit(cache=True, nogil=True)
def seed_candidate(s, prm, blob_id, t_us, x, y, lambda_init, rate_init, width, height):
    """:meth:`tracker.blobs.BlobTracker.seed` of a CANDIDATE (forward time, no end, l1 = l2 = ``lambda_init``
    px, theta = 0, rate ``rate_init`` ev/s) at (x, y) px, t_us us, in one call and without growing the state.

    Returns the slot (the first FREE one, else the first LOST one), or -1 when there is none (nothing changes),
    -2 when ``blob_id`` is already active, -3 when (x, y) lies outside the ``width`` x ``height`` sensor."""
    i = free_slot(s.status)
    if i < 0:
        return -1
    if not (0.0 <= x <= width - 1 and 0.0 <= y <= height - 1):
        return -3
    for k in range(s.status.shape[0]):
        if s.blob_id[k] == blob_id and (s.status[k] == VALID or s.status[k] == CANDIDATE):
            return -2
    initiate_slot(s, prm, i, blob_id, 0, CANDIDATE, t_us, NO_END, x, y, lambda_init, lambda_init, 0.0, rate_init)
    return i


@njit(cache=True, nogil=True)
def near_blobs(order, k0, k1, ex, ey, bx, by, clear2, out):
    """For the cells ``j = order[k0:k1]`` (event at (ex[j], ey[j]) px): ``out[j]`` = the squared distance to the
    nearest blob (bx, by px; at least one) is below ``clear2`` px^2, as NumPy's
    ``np.min((bx - ex) ** 2 + (by - ey) ** 2) < clear2`` (a NaN distance gives False)."""
    for q in range(k0, min(k1, order.shape[0])):
        j = order[q]
        x = np.float64(ex[j])
        y = np.float64(ey[j])
        m = (bx[0] - x) ** 2 + (by[0] - y) ** 2
        nan = m != m
        for b in range(1, bx.shape[0]):
            d = (bx[b] - x) ** 2 + (by[b] - y) ** 2
            if d != d:
                nan = True
            elif d < m:
                m = d
        out[j] = (not nan) and m < clear2


@njit(cache=True, nogil=True)
def valid_measurements(status, X, t_pred, y_hat, c_score, t_b):
    """The MCC inputs of the VALID blobs at t_b us, in slot order: (slots int64[N], p[N, 2] px (the centre
    predicted to t_b: p = x + (t_b - t_pred) 1e-6 v), v[N, 2] px/s, eta[N] = y_hat c_score), bit for bit the
    values of the NumPy expressions ``valid = np.flatnonzero(status == VALID)``, ``dtp = (t_b - t_pred[valid]) *
    1e-6``, ``p = X[valid, :2] + dtp[:, None] * X[valid, 2:4]``, ``eta = y_hat[valid] * c_score[valid]``."""
    n = 0
    for i in range(status.shape[0]):
        if status[i] == VALID:
            n += 1
    valid = np.empty(n, np.int64)
    p = np.empty((n, 2))
    v = np.empty((n, 2))
    eta = np.empty(n)
    k = 0
    for i in range(status.shape[0]):
        if status[i] == VALID:
            dtp = (t_b - t_pred[i]) * 1e-6
            p[k, 0] = X[i, 0] + dtp * X[i, 2]
            p[k, 1] = X[i, 1] + dtp * X[i, 3]
            v[k, 0] = X[i, 2]
            v[k, 1] = X[i, 3]
            eta[k] = y_hat[i] * c_score[i]
            valid[k] = i
            k += 1
    return valid, p, v, eta


def detector_blob_params() -> BlobParams:
    """Core parameters used by the detector (AEMOT defaults; blob size start suited to small UAVs)."""
    return BlobParams(lambda_init=5.0, inactive_us=50_000, lambda_max=40.0)


@dataclass
class DetectorStats:
    """Counters of one run (for docs and benchmarks)."""

    events: int = 0
    steps: int = 0
    mce_calls: int = 0
    candidates: int = 0
    promoted: int = 0
    rejected: int = 0
    patches: int = 0
    unstable_groups: int = 0      # MCC groups with omega <= tau_omega (not UAV measurements), summed over steps
    unconfirmed_groups: int = 0   # stable groups whose label the GM-PHD did not extract, summed over steps
    uav_tracks: set = field(default_factory=set)


class Detector:
    """Streaming ASUMOT detector. Feed time-ordered chunks to :meth:`process`, then call :meth:`finish`.

    Args (keyword-only):
        width, height: sensor, px.
        config: :class:`DetectorConfig` (switches ``use_mcc``, ``use_mce``, ``use_mt``, ``tiny``).
        blob_params: core tracker parameters (default :func:`detector_blob_params`).
        verifier: a :class:`Verifier` or a weights path; default the packaged weights (unused with use_mt=False).
    """

    def __init__(self, *, width: int, height: int, config: DetectorConfig | None = None,
                 blob_params: BlobParams | None = None, verifier: Verifier | str | None = None) -> None:
        self.cfg = cfg = config or DetectorConfig()
        self.width, self.height = int(width), int(height)
        params = replace(blob_params or detector_blob_params(), min_update_us=int(cfg.min_update_us))
        self.trk = BlobTracker(width=width, height=height, params=params, capacity=cfg.max_blobs)
        C = self.trk.capacity
        R = int(cfg.ring_len)
        self.sae = new_sae(width, height, cell=cfg.mce_cell)
        self._cell_quiet_until = np.zeros_like(self.sae[1], dtype=np.int64)  # per cell: no MCE before, us
        self._cell_last_eval = np.full_like(self.sae[1], -(2 ** 62), dtype=np.int64)  # per cell: last MCE, us
        self.mce = MotionConsistencyEstimator(cfg)
        self.verifier = None
        if cfg.use_mt:
            self.verifier = verifier if isinstance(verifier, Verifier) else Verifier(verifier)
        self.ring_x = np.zeros((C, R), np.float32)
        self.ring_y = np.zeros((C, R), np.float32)
        self.ring_t = np.zeros((C, R), np.int64)
        self.ring_s = np.zeros((C, R), np.float32)
        self.ring_head = np.zeros(C, np.int32)
        self.ring_n = np.zeros(C, np.int32)
        B = max(1, int(cfg.verify_buffer))
        self.conf = np.zeros((C, 2 * B))          # confidence history (ring of 2B)
        self.n_conf = np.zeros(C, np.int64)
        self.y_hat = np.zeros(C)
        self.c_score = np.zeros(C)                 # C_k at spawn (1 with --no-mce)
        self.spawn_speed = np.zeros(C)
        self.verified_at = np.zeros(C, np.int64)   # n_events at the last verification
        self.verified_t = np.zeros(C, np.int64)    # time of the last verification, us
        self.dir_set = np.zeros(C, bool)
        self.uav_of = np.zeros(C, np.int64)        # UAV label of the blob (0: none)
        self.phd = GmPhd(
            H=np.eye(4), R=np.diag([cfg.meas_pos_std ** 2] * 2 + [cfg.meas_vel_std ** 2] * 2),
            p_survival=cfg.p_survival, p_detection=cfg.p_detection, clutter_density=cfg.clutter_density,
            prune_threshold=cfg.prune_threshold, merge_threshold=cfg.merge_threshold,
            max_components=cfg.max_components, extract_threshold=cfg.extract_threshold)
        # birth covariance of the GM-PHD (constant, built once)
        self._birth_P = np.diag([cfg.birth_pos_std ** 2] * 2 + [cfg.birth_vel_std ** 2] * 2)
        self.uav_last: dict[int, int] = {}         # label -> last time a blob group was associated, us
        self.uav_score: dict[int, float] = {}
        self.uav_blobs: dict[int, np.ndarray] = {}
        self._uav_ids = np.zeros(0, np.int32)
        self._uav_scores = np.zeros(0, np.float32)
        self._next_blob = 1
        self._next_step: int | None = None
        self._next_frame: float | None = None
        self._t_last: int | None = None
        self._phd_t: int | None = None
        self._rows: dict[str, list] = {k: [] for k in TABLE_COLUMNS}
        self._patch_buf = np.zeros((16, 128, 128), np.float32)
        self.stats = DetectorStats()
        self.step_index = 0
        self.patch_hook = None  # f(t_us, slots, cx, cy, vx, vy, patches): training-data collection

    # -- streaming ---------------------------------------------------------------------------------------
    def process(self, events: Events) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Runs a chunk; returns per-event ``label`` uint8, ``target`` int32 and ``score`` float32."""
        x, y, t, p = Events.from_arrays(*events)
        n = t.shape[0]
        label = np.zeros(n, np.uint8)
        target = np.zeros(n, np.int32)
        score = np.zeros(n, np.float32)
        if n == 0:
            return label, target, score
        if (self._t_last is not None and int(t[0]) < self._t_last) or not time_ordered(t):
            raise EsuavError("event timestamps decrease; the detector needs time-ordered events")
        cfg = self.cfg
        if self._next_step is None:
            self._next_step = (int(t[0]) // cfg.step_us + 1) * cfg.step_us
            self._next_frame = float(int(t[0]) // 1000 * 1000) + cfg.frame_us
            self._phd_t = int(t[0])
        s = self.trk.state
        prm = self.trk.prm
        work, slots, dist = self.trk._work
        i0 = 0
        while i0 < n:
            i1 = int(t.searchsorted(self._next_step, side="left"))
            if i1 > i0:
                detect_events(s, prm, x, y, t, p, i0, i1, work, slots, dist, *self.sae, cfg.mce_cell,
                              self.ring_x, self.ring_y, self.ring_t, self.ring_s, self.ring_head, self.ring_n,
                              self._uav_ids, self._uav_scores, label, target, score)
            if i1 >= n:
                break
            self._control(self._next_step)
            self._next_step += cfg.step_us
            i0 = i1
        self._t_last = int(t[-1])
        self.stats.events += n
        return label, target, score

    def finish(self) -> dict[str, np.ndarray]:
        """The ``uav_tracks`` table (one row per UAV per frame)."""
        r = self._rows
        return {
            "t_us": np.asarray(r["t_us"], np.int64), "target": np.asarray(r["target"], np.int32),
            **{k: np.asarray(r[k], np.float32) for k in ("cx", "cy", "x0", "y0", "x1", "y1", "score")},
        }

    # -- control layer -----------------------------------------------------------------------------------
    def _control(self, t_b: int) -> None:
        self.stats.steps += 1
        self.step_index += 1
        self._lifecycle(t_b)
        self._spawn(t_b)
        if self.cfg.use_mt:
            self._verify(t_b)
        else:
            self._promote_nomt()
        if self.patch_hook is not None:
            self._collect(t_b)
        self._uav_step(t_b)
        while self._next_frame is not None and self._next_frame <= t_b:
            self._emit_frame(int(round(self._next_frame)))
            self._next_frame += self.cfg.frame_us

    def _free(self, i: int, reason: int = LOST_REMOVED) -> None:
        s = self.trk.state
        if s.status[i] in (CANDIDATE, VALID):
            s.status[i] = LOST
            s.reason[i] = reason
            grid_remove(s, i)
        s.target[i] = 0
        self.uav_of[i] = 0

    def _lifecycle(self, t_b: int) -> None:
        cfg = self.cfg
        lifecycle_kernel(self.trk.state, np.int64(t_b), self.trk.prm, np.int64(cfg.candidate_timeout_us),
                         np.int64(cfg.valid_timeout_us), float(cfg.max_lambda), self.uav_of)

    def _lifecycle_reference(self, t_b: int) -> None:
        """:meth:`_lifecycle` in NumPy (the reference of :func:`lifecycle_kernel`)."""
        cfg = self.cfg
        s = self.trk.state
        check_all(s, t_b, self.trk.prm)
        act = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
        idle = t_b - s.t_update[act]
        st = s.status[act]
        drop = ((st == CANDIDATE) & (idle > cfg.candidate_timeout_us)) | ((st == VALID) & (idle > cfg.valid_timeout_us))
        big = ~drop & (np.maximum(s.x[act, 4], s.x[act, 5]) > cfg.max_lambda)
        for i in act[drop]:
            self._free(int(i))
        for i in act[big]:
            self._free(int(i), LOST_DEGENERATE)
        lost = np.flatnonzero(s.status == LOST)
        s.target[lost] = 0
        self.uav_of[lost] = 0

    def _spawn(self, t_b: int) -> None:
        cfg = self.cfg
        T, cell_n, cell_x, cell_y, cell_t = self.sae
        if cfg.tiny and (self.step_index % cfg.tiny_mce_every) != 0:
            cell_n[:] = 0
            return
        cap = cfg.tiny_max_per_step if cfg.tiny else cfg.mce_max_per_step
        gy, gx = np.nonzero((cell_n >= cfg.mce_min_events) & (self._cell_quiet_until <= t_b))
        if gy.size:
            # least recently evaluated cells first, then the busiest: with a budget smaller than the number of
            # busy cells (Tiny, dense clutter) the evaluations rotate over all of them instead of returning to
            # the same busiest (clutter) cells at every MCE step
            # (the budget counts evaluations: a cell skipped for being next to a blob costs nothing)
            order_a = np.lexsort((-cell_n[gy, gx], self._cell_last_eval[gy, gx]))
            s = self.trk.state
            act = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
            bx, by = s.x[act, 0], s.x[act, 1]
            clear2 = float(cfg.mce_spawn_clearance ** 2)
            order = order_a.tolist()
            ecx, ecy = cell_x[gy, gx], cell_y[gy, gx]
            cxs, cys, cts = ecx.tolist(), ecy.tolist(), cell_t[gy, gx].tolist()
            # squared distance from the busy cells' events to the nearest live blob, one Numba call per chunk of
            # cells in evaluation order (near_blobs; the blobs do not move during the loop; the candidates
            # spawned in it are checked one by one)
            near = np.zeros(gy.size, np.bool_)
            chunk = 2 * cap

            def near_chunk(k0: int) -> None:
                if bx.size:
                    near_blobs(order_a, k0, k0 + chunk, ecx, ecy, bx, by, clear2, near)

            spawned: list[tuple[int, int]] = []
            evaluated: list[int] = []   # the cells evaluated (their cooldown and last evaluation are set below)
            evaluate = self.mce.evaluate
            for k, j in enumerate(order):
                if len(evaluated) >= cap:
                    break
                if k % chunk == 0:
                    near_chunk(k)
                if near[j]:
                    continue
                ex, ey, et = cxs[j], cys[j], cts[j]
                if spawned and any((qx - ex) ** 2 + (qy - ey) ** 2 < clear2 for qx, qy in spawned):
                    continue
                evaluated.append(j)
                r = evaluate(T, ex, ey, et)
                if not r.trigger:
                    continue
                i = self._new_candidate(ex, ey, et, r)
                if i is None:
                    break
                spawned.append((ex, ey))
            if evaluated:
                self.stats.mce_calls += len(evaluated)
                ev = np.asarray(evaluated, np.int64)
                ey_, ex_ = gy[ev], gx[ev]
                self._cell_quiet_until[ey_, ex_] = t_b + cfg.mce_cooldown_us
                self._cell_last_eval[ey_, ex_] = t_b
        cell_n[:] = 0

    def _new_candidate(self, x: int, y: int, t: int, r) -> int | None:
        trk = self.trk
        # BlobTracker.seed of a CANDIDATE in one Numba call (seed_candidate)
        i = seed_candidate(trk.state, trk.prm, self._next_blob, int(t), float(x), float(y),
                           float(trk.params.lambda_init), float(trk.params.rate_init), trk.width, trk.height)
        if i == -1:
            return None  # capacity reached: no growth inside a run
        if i < 0:
            raise EsuavError(f"cannot seed blob {self._next_blob} at ({x}, {y})")
        self._next_blob += 1
        self.ring_head[i] = self.ring_n[i] = 0
        self.n_conf[i] = 0
        self.y_hat[i] = 0.0 if self.cfg.use_mt else 1.0
        self.c_score[i] = r.consistency if self.cfg.use_mce else 1.0  # --no-mce has no C_k: eta = y_hat
        self.spawn_speed[i] = float(np.hypot(r.vx, r.vy))
        self.verified_at[i] = 0
        self.verified_t[i] = t
        self.dir_set[i] = False
        self.uav_of[i] = 0
        self.stats.candidates += 1
        return i

    def _render(self, act: np.ndarray, t_b: int):
        s = self.trk.state
        if act.size > self._patch_buf.shape[0]:
            self._patch_buf = np.zeros((act.size, 128, 128), np.float32)
        buf = self._patch_buf[: act.size]
        dt = (t_b - s.t_pred[act]) * 1e-6
        cx = s.x[act, 0] + dt * s.x[act, 2]
        cy = s.x[act, 1] + dt * s.x[act, 3]
        render_slots(self.ring_x, self.ring_y, self.ring_t, self.ring_s, self.ring_n, np.asarray(act, np.int64),
                     cx, cy, np.int64(t_b), float(self.cfg.patch_tau_us), buf)
        return buf, cx, cy

    def _collect(self, t_b: int) -> None:
        s = self.trk.state
        act = np.flatnonzero(((s.status == CANDIDATE) | (s.status == VALID))
                             & (s.n_events - self.verified_at >= self.cfg.verify_min_events))
        if act.size == 0:
            return
        self.verified_at[act] = s.n_events[act]
        buf, cx, cy = self._render(act, t_b)
        self.patch_hook(t_b, act, cx, cy, buf)

    def _score_due(self, t_b: int):
        """The blobs due for verification at t_b us, scored: ``(act, y, phi)``, or None when none is due."""
        cfg = self.cfg
        s = self.trk.state
        due = (s.n_events - self.verified_at >= cfg.verify_min_events) & (
            (s.status == CANDIDATE) | ((s.status == VALID) & (t_b - self.verified_t >= cfg.reverify_us)))
        act = np.flatnonzero(due)
        if act.size == 0:
            return None
        self.verified_t[act] = t_b
        buf, _, _ = self._render(act, t_b)
        y, phi = self.verifier(buf)
        self.stats.patches += act.size
        return act, y, phi

    def _verify(self, t_b: int) -> None:
        scored = self._score_due(t_b)
        if scored is None:
            return
        act, y, phi = scored
        cfg = self.cfg
        s = self.trk.state
        action = np.zeros(act.size, np.int64)
        promotion_kernel(act, np.ascontiguousarray(y, np.float64), np.ascontiguousarray(phi, np.float64),
                         s.n_events, s.status, s.x, self.conf, self.n_conf, self.y_hat, self.dir_set,
                         self.spawn_speed, self.verified_at, int(cfg.verify_buffer), float(cfg.reject_threshold),
                         float(cfg.tau_y), CANDIDATE, VALID, action)
        rej = act[action == 1]
        for i in rej.tolist():
            self._free(i)
        self.stats.rejected += rej.size
        self.stats.promoted += int(np.count_nonzero(action == 2))

    def _verify_reference(self, t_b: int) -> None:
        """:meth:`_verify` with the promotion buffer in Python (the reference of :func:`promotion_kernel`)."""
        scored = self._score_due(t_b)
        if scored is None:
            return
        act, y, phi = scored
        cfg = self.cfg
        s = self.trk.state
        B = int(cfg.verify_buffer)
        L = self.conf.shape[1]
        for k, i in enumerate(act):
            i = int(i)
            self.verified_at[i] = s.n_events[i]
            self.conf[i, self.n_conf[i] % L] = y[k]
            self.n_conf[i] += 1
            self.y_hat[i] = y[k]
            nb = self.n_conf[i]
            last = self.conf[i, [(nb - 1 - j) % L for j in range(min(B, nb))]]
            if not self.dir_set[i] or s.status[i] == CANDIDATE:
                speed = max(float(np.hypot(s.x[i, 2], s.x[i, 3])), self.spawn_speed[i])
                s.x[i, 2], s.x[i, 3] = speed * np.cos(phi[k]), speed * np.sin(phi[k])
                self.dir_set[i] = True
            if nb >= B and np.all(last < cfg.reject_threshold):
                self._free(i)
                self.stats.rejected += 1
            elif s.status[i] == CANDIDATE:
                if nb >= B and np.all(last > cfg.tau_y):
                    s.status[i] = VALID
                    self.stats.promoted += 1
                elif nb >= 2 * B:
                    self._free(i)
                    self.stats.rejected += 1

    def _promote_nomt(self) -> None:
        cfg = self.cfg
        s = self.trk.state
        cand = np.flatnonzero((s.status == CANDIDATE) & (s.n_events >= cfg.nomt_min_events))
        for i in cand:
            if (s.P[i, 0, 0] < cfg.nomt_pos_cov and s.P[i, 1, 1] < cfg.nomt_pos_cov
                    and max(s.x[i, 4], s.x[i, 5]) < cfg.nomt_max_lambda):
                s.status[i] = VALID
                self.y_hat[i] = 1.0
                self.stats.promoted += 1

    def _blob_objects(self) -> None:
        """``use_mcc=False`` (the paper's ablation, AEMOT's one blob, one object): every VALID blob is a UAV
        of its own, whose identity is the blob's (a blob that is lost and re-spawned is a new UAV); no MCC, no
        GM-PHD. Score: the blob's y_hat (1 with --no-mt)."""
        s = self.trk.state
        valid = np.flatnonzero(s.status == VALID)
        lab = s.blob_id[valid].astype(np.int64)
        s.target[valid] = lab
        self.uav_of[valid] = lab
        self.uav_blobs = {int(l): np.array([i], np.int64) for l, i in zip(lab, valid)}
        self.uav_score = {int(l): float(min(1.0, self.y_hat[i])) for l, i in zip(lab, valid)}
        ids = sorted(self.uav_blobs)
        self._uav_ids = np.asarray(ids, np.int32)
        self._uav_scores = np.asarray([self.uav_score[l] for l in ids], np.float32)
        self.stats.uav_tracks.update(ids)

    def _uav_step(self, t_b: int) -> None:
        cfg = self.cfg
        if not cfg.use_mcc:
            self._blob_objects()
            return
        s = self.trk.state
        phd = self.phd
        dt_s = max(1e-6, (t_b - self._phd_t) * 1e-6)
        self._phd_t = t_b
        phd.predict_cv(dt_s, cfg.accel_std)
        valid, p, v, eta = valid_measurements(s.status, s.x, s.t_pred, self.y_hat, self.c_score, np.int64(t_b))
        # predicted UAV tracks: the heaviest component of each confirmed label
        labels, means = self._tracks()
        labels_l = labels.tolist()
        dt_trk = np.array([(t_b - self.uav_last.get(l, t_b)) * 1e-6 for l in labels_l])
        g = cluster(p, v, eta, means[:, :2], means[:, 2:], dt_trk, cfg)
        stable = np.flatnonzero(g.stable)
        self.stats.unstable_groups += int(g.z.shape[0] - stable.size)
        owner = np.full(g.z.shape[0], -1, np.int64)
        if stable.size:
            new = [k for k in stable if g.group_track[k] < 0]
            if new:
                phd.add(np.full(len(new), cfg.birth_weight), g.z[new],
                        np.broadcast_to(self._birth_P, (len(new), 4, 4)), label=BIRTH)
            owner[stable] = phd.update(g.z[stable], g.omega[stable])
        else:
            phd.update(np.zeros((0, 4)))
        phd.prune_merge()
        ext_labels, _, ext_w = phd.extract()
        live = {int(l): float(w) for l, w in zip(ext_labels, ext_w)}
        # identities of the groups
        s.target[valid] = 0
        self.uav_of[valid] = 0
        members_of: dict[int, list[int]] = {}
        # (Python lists of the per-group arrays: no NumPy scalars in the loop)
        track_l, owner_l = g.group_track.tolist(), owner.tolist()
        for k in stable.tolist():
            gt = track_l[k]
            lab = labels_l[gt] if gt >= 0 else owner_l[k]
            if lab not in live:
                lab = owner_l[k]
            if lab not in live:
                self.stats.unconfirmed_groups += 1
                continue
            members_of.setdefault(lab, []).extend(valid[g.blob_group == k].tolist())
            self.uav_last[lab] = t_b
        for lab, idx in members_of.items():
            s.target[idx] = lab
            self.uav_of[idx] = lab
            # the UAV's confidence: the verifier's best y_hat among its blobs (1 with --no-mt); omega, the
            # stability weight, is a clustering quantity, not a probability
            self.uav_score[lab] = float(min(1.0, self.y_hat[idx].max()))
        for lab in list(self.uav_last):  # termination: no blob group for uav_termination_us
            if t_b - self.uav_last[lab] > cfg.uav_termination_us:
                phd.remove_label(lab)
                self.uav_last.pop(lab)
                self.uav_score.pop(lab, None)
        members_of = {lab: idx for lab, idx in members_of.items() if lab in live}
        self.uav_blobs = {lab: np.asarray(idx, np.int64) for lab, idx in members_of.items()}
        ids = sorted(self.uav_blobs)
        self._uav_ids = np.asarray(ids, np.int32)
        self._uav_scores = np.asarray([self.uav_score.get(l, 0.0) for l in ids], np.float32)
        self.stats.uav_tracks.update(ids)

    def _tracks(self) -> tuple[np.ndarray, np.ndarray]:
        """(labels ascending, means[K, 4]) of the live UAV tracks: the heaviest component of each label."""
        live = np.fromiter(self.uav_last, np.int64, len(self.uav_last))
        return self.phd.heaviest_per_label(live)

    def _emit_frame(self, t_f: int) -> None:
        s = self.trk.state
        r = self._rows
        for lab, idx in self.uav_blobs.items():
            idx = idx[s.status[idx] == VALID]
            if idx.size == 0:
                continue
            dt = (t_f - s.t_pred[idx]) * 1e-6
            cx = s.x[idx, 0] + dt * s.x[idx, 2]
            cy = s.x[idx, 1] + dt * s.x[idx, 3]
            l1, l2, th = s.x[idx, 4], s.x[idx, 5], s.x[idx, 6]
            hx = 2.0 * np.sqrt((l1 * np.cos(th)) ** 2 + (l2 * np.sin(th)) ** 2)
            hy = 2.0 * np.sqrt((l1 * np.sin(th)) ** 2 + (l2 * np.cos(th)) ** 2)
            x0, x1 = float(np.min(cx - hx)), float(np.max(cx + hx))
            y0, y1 = float(np.min(cy - hy)), float(np.max(cy + hy))
            x0, y0 = max(0.0, x0), max(0.0, y0)
            x1, y1 = min(self.width - 1.0, x1), min(self.height - 1.0, y1)
            r["t_us"].append(t_f); r["target"].append(lab)
            r["cx"].append(0.5 * (x0 + x1)); r["cy"].append(0.5 * (y0 + y1))
            r["x0"].append(x0); r["y0"].append(y0); r["x1"].append(x1); r["y1"].append(y1)
            r["score"].append(self.uav_score.get(lab, 0.0))
