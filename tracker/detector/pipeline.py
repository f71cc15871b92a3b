"""The ASUMOT detector (seed paper, Algorithm 1): the per-event loop on the shared tracker core and, every
``step_us`` (5 ms) of event time, the control step that calls the detector's roles in order.

Per event (Numba, :func:`tracker.detector.kernels.detect_events`): association and the EKF update of the core
(:func:`tracker.propagate.event_a`), an unassociated event into the SAE and its throttling grid, an associated
one into its blob's patch ring, and the event's label / UAV identity / score from the supports of the blobs that
belong to UAV tracks.

Control step at t_b (us), each line one role module (first, the core's background density ``bg[0]`` from the
step's unassociated events, :func:`tracker.detector.kernels.tick_background_step`, unless ``bg_density`` >= 0):

1. deletion by the lifecycle rules (:mod:`tracker.detector.promotion`, :func:`~.promotion.lifecycle_kernel`);
2. initiation: the clutter map settles the candidates that left CANDIDATE since the last step
   (:mod:`tracker.detector.clutter`), then MCE on the throttling grid, CANDIDATE spawn
   (:mod:`tracker.detector.initiation`);
3. promotion / deletion: verification and the promotion buffer, or the no-MT rule (:mod:`.promotion`);
4. the UAV layer: MCC, GM-PHD, identities (:mod:`tracker.detector.uav`);
5. reporting: the frames of ``uav_tracks`` due by t_b (:mod:`tracker.detector.reporting`).

State: the core's :class:`tracker.state.BlobState` (in :attr:`Detector.trk`), the per-slot
:class:`tracker.detector.state.DetectorState`, the :class:`tracker.detector.sae.Sae` and the MCE throttle
:class:`tracker.detector.initiation.SpawnGrid`, all preallocated for ``max_blobs`` slots (a run does not grow).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events
from tracker.blobs import BlobTracker
from tracker.detector.clutter import account_candidates, new_clutter_map
from tracker.detector.config import DetectorConfig
from tracker.detector.initiation import new_spawn_grid, spawn_candidates
from tracker.detector.kernels import detect_events, new_cell_lookup, tick_background_step, time_ordered
from tracker.detector.mce import MotionConsistencyEstimator
from tracker.detector.promotion import (apply_verification, due_for_verification, lifecycle_kernel, patch_buffer,
                                        promote_without_verifier, render_blob_patches)
from tracker.detector.reporting import TABLE_COLUMNS, DetectorStats, TrackTable
from tracker.detector.sae import new_sae
from tracker.detector.state import new_detector_state
from tracker.detector.uav import UavLayer
from tracker.detector.verifier import PATCH, Verifier
from tracker.params import BlobParams
from tracker.propagate import new_work
from tracker.specialisation import specialisation
from tracker.state import CANDIDATE, VALID

__all__ = ["Detector", "DetectorStats", "TABLE_COLUMNS", "detector_blob_params"]


def detector_blob_params() -> BlobParams:
    """Core parameters of the detector: AEMOT's defaults with a blob size start suited to small UAVs
    (``lambda_init`` 5 px), valid blobs lost after 50 ms without an event (``inactive_us``) and the core's
    degenerate-size limit ``lambda_max`` 40 px (the detector's own, tighter size rule is
    ``DetectorConfig.max_lambda``, applied at control steps)."""
    return BlobParams(lambda_init=5.0, inactive_us=50_000, lambda_max=40.0)


class Detector:
    """Streaming ASUMOT detector. Feed time-ordered chunks to :meth:`process`, then call :meth:`finish`.

    Args (keyword-only):
        width, height: sensor, px.
        config: :class:`DetectorConfig` (switches ``use_mcc``, ``use_mce``, ``use_mt``, ``tiny``).
        blob_params: core tracker parameters (default :func:`detector_blob_params`; ``min_update_us`` is taken
            from ``config``).
        verifier: a :class:`Verifier` or a weights path; default the packaged weights (unused with use_mt=False).

    Attributes: ``trk`` (the core, :class:`tracker.blobs.BlobTracker`), ``state`` (per-slot
    :class:`~tracker.detector.state.DetectorState`), ``sae``, ``uav`` (:class:`~tracker.detector.uav.UavLayer`),
    ``stats`` (:class:`DetectorStats`), ``patch_hook`` (``f(t_us, slots, cx, cy, patches)``, called at every step
    with the patches of the blobs due, for training-data collection).
    """

    def __init__(self, *, width: int, height: int, config: DetectorConfig | None = None,
                 blob_params: BlobParams | None = None, verifier: Verifier | str | None = None) -> None:
        self.cfg = cfg = config or DetectorConfig()
        self.width, self.height = int(width), int(height)
        params = replace(blob_params or detector_blob_params(), min_update_us=int(cfg.min_update_us),
                         bg_density=float(cfg.bg_density))
        self.trk = BlobTracker(width=width, height=height, params=params, capacity=cfg.max_blobs)
        self._work = new_work(self.trk.capacity)   # the core's scratch for the per-event loop
        self._lut = new_cell_lookup(self.trk.state.grid, width=self.width, height=self.height,
                                    sae_cell=cfg.mce_cell)   # the per-event loop's early rejection
        self.state = new_detector_state(self.trk.capacity, ring_len=cfg.ring_len, verify_buffer=cfg.verify_buffer)
        self.sae = new_sae(width, height, cell=cfg.mce_cell)
        self.spawn_grid = new_spawn_grid(self.sae)
        if cfg.clutter_cooldown_us > 0 and not cfg.clutter_tau_us > 0:
            raise EsuavError(f"clutter_tau_us must be > 0 us with the clutter map on, got {cfg.clutter_tau_us}")
        self.clutter = new_clutter_map(self.spawn_grid.quiet_until.shape)
        self.mce = MotionConsistencyEstimator(cfg)
        self.verifier = None
        if cfg.use_mt:
            self.verifier = verifier if isinstance(verifier, Verifier) else Verifier(verifier)
        self.uav = UavLayer(cfg)
        self.tracks = TrackTable(frame_us=cfg.frame_us, width=self.width, height=self.height)
        self.stats = DetectorStats()
        self.step_index = 0
        self.patch_hook = None
        self._patches = np.zeros((16, PATCH, PATCH), np.float32)
        self._next_blob = 1
        self._next_step: int | None = None
        self._t_last: int | None = None
        self._bind_kernels()

    def _bind_kernels(self) -> None:
        """The per-slice and per-step kernels that take the core's state, bound to their specialisation for this
        detector's argument types (:mod:`tracker.specialisation`: no type dispatch per call). The event arrays
        of the fast path are aligned, writeable and in the contract's dtypes (:meth:`process` checks)."""
        out = np.zeros(0, np.uint8), np.zeros(0, np.int32), np.zeros(0, np.float32)
        self._detect_events = specialisation(detect_events, self._event_args(*Events.empty(), 0, 0, *out))
        self._lifecycle_kernel = specialisation(lifecycle_kernel, self._lifecycle_args(0))

    def _event_args(self, x, y, t, p, i0, i1, label, target, score) -> tuple:
        ds = self.state
        work, slots, dist = self._work
        return (self.trk.state, self.trk.prm, x, y, t, p, i0, i1, work, slots, dist, *self.sae, self._lut,
                ds.ring_x, ds.ring_y, ds.ring_t, ds.ring_s, ds.ring_head, ds.ring_n, self.uav.ids,
                self.uav.scores, label, target, score)

    def _lifecycle_args(self, t_b: int) -> tuple:
        return (self.trk.state, np.int64(t_b), self.trk.prm, np.int64(self.cfg.candidate_timeout_us),
                float(self.cfg.max_lambda), self.state.uav_of)

    # -- streaming ---------------------------------------------------------------------------------------
    def process(self, events: Events) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Runs a chunk; returns per-event ``label`` uint8, ``target`` int32 and ``score`` float32."""
        x, y, t, p = Events.coerce(events)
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
            self.tracks.start(int(t[0]))
            self.uav.start(int(t[0]))
        # the bound kernel for aligned, writeable arrays (what Events.coerce gives unless the caller's arrays are
        # read-only or unaligned); Numba's dispatcher for anything else
        fast = x.flags.behaved and y.flags.behaved and t.flags.behaved and p.flags.behaved
        run = self._detect_events if fast else detect_events
        i0 = 0
        while i0 < n:
            i1 = int(t.searchsorted(self._next_step, side="left"))
            if i1 > i0:
                run(*self._event_args(x, y, t, p, i0, i1, label, target, score))
            if i1 >= n:
                break
            self._control(self._next_step)
            self._next_step += cfg.step_us
            i0 = i1
        self._t_last = int(t[-1])
        self.stats.events += n
        return label, target, score

    @property
    def t_stepped(self) -> int | None:
        """Event time (us) of the last control step run (the ``uav_tracks`` rows up to it are written), or None."""
        return None if self.stats.steps == 0 else self._next_step - self.cfg.step_us

    def finish(self) -> dict[str, np.ndarray]:
        """The ``uav_tracks`` table (one row per UAV per frame, :mod:`tracker.detector.reporting`)."""
        return self.tracks.table(min_span_us=self.cfg.track_min_span_us)

    # -- control step ------------------------------------------------------------------------------------
    def _control(self, t_b: int) -> None:
        st = self.stats
        st.steps += 1
        self.step_index += 1
        if self.cfg.bg_density < 0:
            tick_background_step(self.trk.state.clock, self.trk.state.bg, self.trk.prm, float(self.cfg.step_us))
        self._lifecycle(t_b)
        self._settle_candidates(t_b)
        self._next_blob, n_eval, n_new = spawn_candidates(
            self.trk, self.state, self.sae, self.spawn_grid, self.clutter, self.mce, self.cfg, t_b=t_b,
            step_index=self.step_index, next_blob=self._next_blob)
        st.mce_calls += n_eval
        st.candidates += n_new
        if self.cfg.use_mt:
            self._verify(t_b)
        else:
            st.promoted += promote_without_verifier(self.trk.state, self.state, self.cfg)
        if self.patch_hook is not None:
            self._collect(t_b)
        self.uav.step(self.trk.state, self.state, t_b)
        st.unstable_groups = self.uav.unstable_groups
        st.unconfirmed_groups = self.uav.unconfirmed_groups
        st.uav_tracks.update(self.uav.ids.tolist())
        self.tracks.emit_until(t_b, self.trk.state, self.uav.blobs, self.uav.score)

    def _lifecycle(self, t_b: int) -> None:
        self._lifecycle_kernel(*self._lifecycle_args(t_b))

    def _settle_candidates(self, t_b: int) -> None:
        cfg = self.cfg
        self.stats.failed += account_candidates(
            self.trk.state.status, self.state.spawn_cell, self.clutter.fails, self.clutter.t_fail,
            self.spawn_grid.quiet_until, self.spawn_grid.last_eval, np.int64(t_b), float(cfg.clutter_tau_us),
            float(cfg.clutter_min_fails), np.int64(cfg.clutter_cooldown_us))

    def render(self, act: np.ndarray, t_b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The verifier patches of slots ``act`` at ``t_b`` us: ``(patches, cx, cy)`` (a view of a buffer that the
        next call overwrites)."""
        self._patches = patch_buffer(self._patches, act.size)
        return render_blob_patches(self.trk.state, self.state, act, t_b, self.cfg.patch_tau_us, self._patches)

    def score_due(self, t_b: int):
        """The blobs due for verification at ``t_b`` us, scored: ``(act, y_hat, phi_hat)``, or None when none is
        due."""
        act = due_for_verification(self.trk.state, self.state, t_b, self.cfg)
        if act.size == 0:
            return None
        buf, _, _ = self.render(act, t_b)
        y, phi = self.verifier(buf)
        self.stats.patches += act.size
        return act, y, phi

    def _verify(self, t_b: int) -> None:
        scored = self.score_due(t_b)
        if scored is None:
            return
        promoted, rejected = apply_verification(self.trk.state, self.state, *scored, self.cfg)
        self.stats.rejected += rejected
        self.stats.promoted += promoted

    def _collect(self, t_b: int) -> None:
        s, ds = self.trk.state, self.state
        act = np.flatnonzero(((s.status == CANDIDATE) | (s.status == VALID))
                             & (s.n_events - ds.verified_at >= self.cfg.verify_min_events))
        if act.size == 0:
            return
        ds.verified_at[act] = s.n_events[act]
        buf, cx, cy = self.render(act, t_b)
        self.patch_hook(t_b, act, cx, cy, buf)
