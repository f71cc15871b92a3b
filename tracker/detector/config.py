"""Every threshold and weight of the ASUMOT detector in one typed, frozen dataclass.

Each field's comment gives its unit and where the default comes from: ``[paper]`` the seed paper (ASUMOT),
``[AEMOT]`` the AEMOT public code (``angus-apps/AEMOT``), ``[Vo&Ma]`` the GM-PHD paper, ``[ours]`` a value
chosen here (the paper leaves it open) and tuned on synthetic scenes with seeds 0-9 and 10-13 only
(docs/detector.md, Results; seeds 101-108 and 201 are kept for evaluation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """Configuration of :class:`tracker.detector.pipeline.Detector` (keyword-only). Units: px, us, s^-1 as stated.

    Only what the tracker core does not own: the blob filter, association, the inactivity limit of valid blobs
    (``inactive_us``), the degenerate-shape limits checked after every update (``lambda_max``,
    ``max_axis_ratio``) are :class:`tracker.params.BlobParams` fields (the detector's values:
    :func:`tracker.detector.pipeline.detector_blob_params`). ``max_lambda`` is the detector's own, tighter size
    rule, applied once per control step (:mod:`tracker.detector.promotion`)."""

    # -- switches (the paper's ablation) ----------------------------------------------------------------
    use_mcc: bool = True           # motion-consistency clustering; False: every valid blob is its own UAV
    use_mce: bool = True           # ORB motion-consistency trigger; False: linear-regression (plane fit) trigger
    use_mt: bool = True            # learned verifier; False: AEMOT covariance/size promotion, zero-velocity start
    tiny: bool = False             # ASUMOT-Tiny: intermittent motion estimation

    # -- control loop --------------------------------------------------------------------------------------
    step_us: int = 5_000           # us, period of the control layer (MCE, verifier, MCC, GM-PHD)   [ours]
    frame_us: float = 33_333.33    # us, sampling of the uav_tracks table and the boxes           [paper: FRED 33.33 ms]

    # -- Surface of Active Events and motion-consistency estimation (MCE) -----------------------------------
    sae_patch: int = 64            # px, side of the SAE patch P_k around an unassociated event    [paper]
    rho: float = 100.0             # s^-1, temporal decay of the keypoint weights alpha_j            [ours]
    sae_window_us: int = 30_000    # us, SAE pixels older than this are inactive                    [ours]
    tau_c: float = 0.8             # 1, consistency threshold on C_k                                 [ours]
    n_min: int = 1                 # 1, |K_k| must exceed this [paper symbol, ours value: chosen on validation seeds
                                   #   300-302 of the training families; 3 never started 3-7 px drones, which
                                   #   have 1-2 FAST corners after the blur, docs/detector.md]
    sae_blur: float = 2.0          # px, Gaussian sigma applied to the SAE image before ORB (0: none)
                                   #   [ours, tuned on seeds 20-23 at event_rate_scale 2.5: 1.0 left FAST
                                   #   corners on isolated noise pixels, docs/detector.md]
    orb_fast_threshold: int = 8    # 8-bit grey levels, FAST threshold of ORB on the SAE image      [ours]
    orb_patch_size: int = 11       # px, ORB orientation patch (intensity centroid)                 [ours]
    orb_max_keypoints: int = 32    # 1, ORB nfeatures on one 64x64 patch                            [ours]
    mce_cell: int = 32             # px, throttling grid: at most one MCE per cell per step          [ours]
    mce_min_events: int = 8        # 1, unassociated events a cell needs in a step to run MCE       [ours, cf. AEMOT rate 10]
    mce_max_per_step: int = 64     # 1, MCE evaluations per step at most                            [ours]
    mce_cooldown_us: int = 20_000  # us, after an evaluation a cell waits this long for the next    [ours: chosen
                                   #   with n_min 1 on validation seeds 300-302 (MOTA 0.402 -> 0.451, ids per
                                   #   drone 3.24 -> 2.56, about half the MCE evaluations), docs/detector.md]
    clutter_cooldown_us: int = 500_000  # us, cool-down of a cell whose candidates keep failing (the clutter map,
                                   #   tracker.detector.clutter; 0: off) [ours: chosen on validation seeds 300-302
                                   #   of the training families (MOTA 0.451 -> 0.493, ids per drone 2.56 -> 1.83,
                                   #   Pd 0.675 -> 0.654, about half the verifier patches), docs/detector.md]
    clutter_tau_us: int = 1_000_000  # us, forgetting time of the clutter map's failure count          [ours]
    clutter_min_fails: float = 1.0   # 1, decayed failure count from which a cell is cluttered (1: one failed
                                   #   candidate silences its cell for clutter_cooldown_us)             [ours, ibid.]
    clutter_miss_weight: float = 0.1  # 1, what an MCE evaluation that does not trigger adds to the count [ours:
                                   #   chosen with the shipped weights on validation seeds 300-302 (0.2 lost Pd),
                                   #   docs/detector.md "The clutter map"]
    compact_tau: float = 0.25      # 1, the compactness trigger: a candidate spawns when the compactness kappa_k
                                   #   (active SAE pixels within compact_radius of e_k over those of the patch, +1)
                                   #   exceeds this, whatever C_k (0: off) [ours: chosen on validation seeds
                                   #   300-302 of the training families, MOTA 0.608 -> 0.641, Pd 0.733 -> 0.792;
                                   #   C_k alone does not tell drones from clutter there, docs/detector.md
                                   #   "The compactness trigger"]
    compact_gate: float = 0.15     # 1, the C_k trigger also needs kappa_k >= this; below it ORB is not run (0: off)
                                   #   [ours, ibid.]
    compact_radius: int = 6        # px, half side of the square around e_k that kappa_k counts       [ours, ibid.]
    compact_eta: float = 1.0       # 1, the C that a compactness-triggered candidate carries into eta = y_hat C
                                   #   (its C_k is not computed)                                         [ours]
    compact_min_active: int = 3    # 1, active pixels the patch needs for kappa_k (below: kappa_k = 0)  [ours]
    mce_spawn_clearance: float = 8.0  # px, no candidate spawns this close to an existing blob      [ours]
    mce_blob_skip_px: float = 0.0  # px, no MCE on a cell whose event lies this close to a live blob (0: the
                                   #   spawn clearance alone; a speed option, docs/detector.md)  [ours]
    lr_min_points: int = 12        # 1, --no-mce: active SAE pixels the plane fit needs              [ours]
    lr_r2_threshold: float = 0.3   # 1, --no-mce: goodness of fit of the local time plane           [ours]
    max_speed: float = 600.0       # px/s, clamp of a speed estimated from the SAE plane fit: the s_spawn of the
                                   #   velocity initialisation [ours, chosen on validation seed 300 of the training
                                   #   families: 3000 flung slow drones' candidates off them, docs/detector.md]

    # -- ASUMOT-Tiny ---------------------------------------------------------------------------------------
    tiny_mce_every: int = 3        # steps; Tiny runs MCE on one step in this many    [ours, tuned on seeds 10-13]
    tiny_max_per_step: int = 8     # 1, MCE evaluations per MCE step in Tiny  [ours: 16 -> 8, docs/detector.md "Tiny at 3 Mev/s"]

    # -- verifier (MT) -------------------------------------------------------------------------------------
    patch_tau_us: float = 20_000.0 # us, exponential decay time constant of the event patch          [ours; AEMOT alpha=50/s]
    ring_len: int = 512            # events per blob kept to render its patch                       [ours]
    tau_y: float = 0.7             # 1, promotion threshold on the UAV confidence y_hat [ours; AEMOT 0.9: the operating
                                   #   point of the shipped sensor-randomised ensemble, chosen on validation seeds
                                   #   300-302 of the training families (0.6: MOTA 0.610, 0.7: 0.670), docs/detector.md
                                   #   "The sensor-randomised ensemble"]
    verify_min_events: int = 50    # 1, events between two verifications of a blob                  [AEMOT events_between_classification]
    reverify_us: int = 100_000     # us, a VALID blob is re-verified at most this often              [ours]
    verify_buffer: int = 2         # 1, verifications in the promotion buffer                        [ours; AEMOT 15]
    direction_sets: int = 1       # 1, verifications of a blob (its first ones) whose phi_hat sets its velocity
                                   #   direction (0: none; 2 x verify_buffer or more: every verification of a
                                   #   candidate, the seed paper's "initializes or corrects") [ours: chosen on
                                   #   validation seeds 300-302 of the training families, MOTA 0.641 -> 0.664,
                                   #   higher on each seed, docs/detector.md "The verifier's direction: once"]
    reject_threshold: float = 0.3  # 1, a blob is deleted when all of its buffer is below this        [ours]

    # -- --no-mt promotion (AEMOT no-classifier mode) --------------------------------------------------------
    nomt_pos_cov: float = 15.0     # px^2, P_xx and P_yy below this                                  [AEMOT]
    nomt_max_lambda: float = 10.0  # px, lambda_1 and lambda_2 below this                  [ours; AEMOT 3 for bees]
    nomt_min_events: int = 50      # 1, events before the test applies                               [ours]

    # -- per-event loop -----------------------------------------------------------------------------------
    min_update_us: int = 20        # us, a blob takes an EKF update at most this often (0: every event) [ours]
    bg_density: float = 0.0        # ev/px/s, the core's background density rho of the EKF's background weight
                                   #   beta (BlobParams.bg_density): -1 estimated from the unassociated events at
                                   #   every control step (time constant BlobParams.bg_tau_us), 0 off (beta = 1),
                                   #   > 0 fixed [ours: 0; -1, the core's default, lowered validation MOTA
                                   #   (seeds 300-301 of the training families) 0.354 -> 0.153, docs/detector.md]

    # -- blob lifecycle ------------------------------------------------------------------------------------
    candidate_timeout_us: int = 5_000   # us, a candidate with no event for this long is deleted    [AEMOT 0.5 x 10 ms]
    max_blobs: int = 256                # 1, blob capacity                                           [ours]
    max_lambda: float = 15.0            # px, at a control step a blob larger than this is deleted (not a
                                        #   small UAV; the core's per-update limit is lambda_max)    [ours]

    # -- motion-consistency clustering (MCC) -----------------------------------------------------------------
    lambda_p: float = 1.0          # 1, weight of the position term                                   [ours]
    lambda_v: float = 0.5          # 1, weight of the velocity term                                   [ours]
    lambda_eta: float = 0.3        # 1, weight of the reliability eta = y_hat * C                     [ours]
    lambda_t: float = 2.0          # s^-1, weight of the staleness dt_{i,m} (per second)              [ours]
    sigma_p: float = 25.0          # px, position scale                                               [ours]
    sigma_v: float = 150.0         # px/s, velocity scale                                             [ours]
    tau_a: float = 1.0             # 1, affinity threshold (> lambda_v + lambda_eta: position must agree) [ours]
    tau_omega: float = 0.15        # 1, stability threshold on omega                                  [ours]
    uav_termination_us: int = 300_000  # us, a UAV track with no blob group for this long ends      [ours]
    track_min_span_us: int = 200_000  # us, a UAV identity is reported in uav_tracks (and the smoother labels for
                                   #   it) only when its rows span at least this long (track confirmation; 0: every
                                   #   identity) [ours: chosen on validation seeds 300-302: 100 ms, MOTA 0.569 ->
                                   #   0.583 with the one-network verifier; 200 ms, 0.600 -> 0.608 with the
                                   #   ensemble, docs/detector.md "Track confirmation"]

    # -- fixed-lag smoothing of the output (tracker.detector.smoothing; detect_file only) ----------------------
    lag_us: int = 0                # us, the output's lag L: the events of a UAV up to L before its track starts or
                                   #   resumes are labelled by a backward blob of the core once the track is known
                                   #   (0: off, the causal detector) [ours]

    # -- re-identification of UAV tracks (tracker.detector.uav) ---------------------------------------------
    reid_us: int = 1_000_000       # us, an identity last seen this recently may pass to a new UAV track (0: off) [ours]
    reid_gate_px: float = 20.0     # px, gate radius around the old track's predicted position at zero gap [ours]
    reid_gate_px_s: float = 100.0  # px/s, gate growth per second of gap                              [ours]
    reid_gate_speed_frac: float = 0.5  # 1, extra gate growth per second of gap, times the old speed (px/s) [ours]
    reid_vel_px_s: float = 400.0   # px/s, largest velocity difference between the old and the new track [ours]

    # -- weighted GM-PHD ------------------------------------------------------------------------------------
    p_survival: float = 0.99       # 1, per step                                                       [Vo&Ma]
    p_detection: float = 0.3       # 1, per 5 ms step (events are intermittent: a miss is common)     [ours]
    clutter_density: float = 1e-9  # per (px^2 (px/s)^2), kappa of the 4-D measurement space         [ours]
    birth_weight: float = 0.2      # 1, weight of a measurement-driven birth component                [ours]
    birth_pos_std: float = 10.0    # px                                                                [ours]
    birth_vel_std: float = 300.0   # px/s                                                              [ours]
    accel_std: float = 300.0       # px/s^2, white-acceleration noise of the constant-velocity model [ours]
    meas_pos_std: float = 4.0      # px, position noise of an aggregated measurement                  [ours]
    meas_vel_std: float = 250.0    # px/s, velocity noise of an aggregated measurement [ours, tuned on seeds 10-13]
    prune_threshold: float = 1e-5  # 1                                                                 [Vo&Ma T]
    merge_threshold: float = 4.0   # 1, squared Mahalanobis distance                                  [Vo&Ma U]
    max_components: int = 100      # 1                                                                 [Vo&Ma J_max]
    extract_threshold: float = 0.5 # 1, a component above this weight is a UAV track                 [Vo&Ma]

    def replace(self, **changes) -> "DetectorConfig":
        """A copy with some fields changed (unknown names raise TypeError)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def fields_table(cls) -> list[tuple[str, str, object]]:
        """(name, type, default) of every field, for the docs."""
        return [(f.name, str(f.type), f.default) for f in dataclasses.fields(cls)]


#: The accuracy-first operating point of ``esuav detect --accurate``: MCE triggers more readily (``tau_c``) and
#: the verifier promotes more strictly (``tau_y``). Chosen on the validation seeds 300-302 with the shipped
#: sensor-randomised ensemble (MOTA 0.675 against the defaults' 0.670, IoU 0.827 against 0.787; docs/detector.md
#: "The sensor-randomised ensemble"; the pair was first chosen by a grid over both, section "Operating points").
ACCURATE = {"tau_c": 0.65, "tau_y": 0.8}


def config_changes(items: list[str]) -> dict:
    """``["FIELD=VALUE", ...]`` (numbers or true / false) as keyword arguments of :class:`DetectorConfig`;
    an unknown field or a value that is not a number raises ``ValueError`` naming it."""
    fields = {f.name for f in dataclasses.fields(DetectorConfig)}
    changes = {}
    for item in items:
        k, sep, v = item.partition("=")
        if not sep or k not in fields:
            raise ValueError(f"not a DetectorConfig field: {item!r}")
        low = v.strip().lower()
        if low in ("true", "false"):
            changes[k] = low == "true"
        else:
            try:
                changes[k] = int(v) if v.strip().lstrip("-").isdigit() else float(v)
            except ValueError:
                raise ValueError(f"{k}: not a number: {v!r}") from None
    return changes
