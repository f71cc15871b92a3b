"""Parameters of the per-event blob tracker (AEB EKF + AEMOT association and lifecycle).

Defaults follow AEMOT's ``configs/bees.yaml`` (a 1280x720 sensor, like the EVK5 of ES-UAV), see
the public code ``angus-apps/AEMOT``, with the deliberate changes listed in ``docs/tracker.md``:
true squared Mahalanobis distance for the gate, a unit projector in the anisotropic velocity noise, a smaller
coarse gate (the spatial-grid cell size) and an absolute inactivity limit for seeded blobs.

Kernels do not take the dataclass: :meth:`BlobParams.to_array` packs it into a ``float64`` vector whose layout
is given by the ``I_*`` constants of this module (Numba treats them as compile-time constants).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from dataset.errors import EsuavError

N_STATE = 10
# state vector layout
S_PX, S_PY, S_VX, S_VY, S_L1, S_L2, S_TH, S_OM, S_DX, S_DY = range(N_STATE)

# packed parameter vector layout (float64)
I_VAR = 0  # 10 entries: P0 diagonal
I_Q = 10  # 10 entries: Q diagonal (continuous time, multiplied by dt in s)
I_Q_VEL = 20
I_Q_VEL_RATIO = 21
I_Q_VEL_SWITCH = 22
I_LAMBDA_INIT = 23
I_GATE = 24
I_SUPPORT_GATE = 25
I_COARSE = 26
I_LAMBDA_MIN = 27
I_LAMBDA_MAX = 28
I_AXIS_RATIO = 29
I_INACTIVE_US = 30
I_BORDER = 31
I_CAND_DIST = 32
I_CAND_MAHAL_AFTER = 33
I_WIDTH = 34
I_HEIGHT = 35
I_BG_DENSITY = 36
I_BG_TAU_US = 37
I_RATE_TAU_US = 38
I_RATE_INIT = 39
I_MIN_UPDATE_US = 40
N_PARAMS = 41


@dataclass(frozen=True, kw_only=True)
class BlobParams:
    """Tracker settings; units are px, s and us as named.

    Filter (AEB EKF, state ``[px, py, vx, vy, l1, l2, theta, omega, dx, dy]``):
        lambda_init: initial principal-axis scales (standard deviations), px.
        var_pos, var_vel, var_lambda, var_theta, var_omega, var_delta: initial covariance diagonal,
            px^2, (px/s)^2, px^2, rad^2, (rad/s)^2, px^2.
        q_pos, q_vel_init, q_lambda, q_theta, q_omega, q_delta: process-noise densities (multiplied by dt in s).
        q_vel, q_vel_ratio, q_vel_switch_events: after ``q_vel_switch_events`` updates the velocity noise becomes
            ``q_vel * (r u u^T + (1 - r)(I - u u^T))`` with ``u`` the unit velocity direction and ``r`` the ratio.
        ring_len: events in the ring buffer of the shape pseudo-measurement.
        lambda_min, lambda_max: clamp after each update (min) and degenerate-shape limit (max), px.
        max_axis_ratio: a blob whose ``max(l1,l2)/min(l1,l2)`` exceeds this is degenerate (lost).

    Association (AEMOT):
        gate: squared Mahalanobis distance ``e~^T Sigma^-1 e~`` (``Sigma = R diag(l1^2, l2^2) R^T``) below which an
            event gates to a valid blob (13.82 = chi^2_2 99.9 %).
        coarse_gate_px: events farther than this from a blob's last updated centre never touch it; also the
            spatial-grid cell size, px.
        candidate_dist_px, candidate_mahal_after: candidates gate by Euclidean distance until they have this many
            updates, then by ``gate``.

    Projection:
        support_gate: squared Mahalanobis radius of the support used for labels (see docs/tracker.md for the
            measurement that chose it).

    Background weighting (not in AEB/AEMOT, see docs/tracker.md): each update is weighted by the probability
    that the event came from the blob rather than from background activity,
    ``beta = r / (r + rho 2 pi l1 l2 exp(m / 2))`` (``r`` the blob's event rate, ``rho`` the background density):
        bg_density: ``rho`` in ev/px/s; -1 estimates it online from the unassociated events (time constant
            ``bg_tau_us``); 0 switches the weighting off (the plain AEB EKF).
        rate_tau_us, rate_init: time constant (us) and initial value (ev/s) of each blob's event-rate estimate.

    Lifecycle:
        inactive_us: a blob with no update for longer than this is lost, us.
        border_px: a blob whose centre leaves ``[border, W-1-border] x [border, H-1-border]`` is lost, px.

    Throttle (the detector's, 0 elsewhere):
        min_update_us: once a blob has 8 events it takes an EKF update at most once per this much event time;
            an event that gates to it in between is still assigned to it (labels, the detector's patch ring), us.
    """

    lambda_init: float = 4.0
    var_pos: float = 50.0
    var_vel: float = 1.0e5
    var_lambda: float = 5.0
    var_theta: float = 0.5
    var_omega: float = 2.0
    var_delta: float = 50.0
    q_pos: float = 50.0
    q_vel_init: float = 2.0e5
    q_vel: float = 2000.0
    q_vel_ratio: float = 0.7
    q_vel_switch_events: int = 1000
    q_lambda: float = 0.1
    q_theta: float = 0.01
    q_omega: float = 0.1
    q_delta: float = 5.0
    ring_len: int = 20
    gate: float = 13.82
    support_gate: float = 9.21
    coarse_gate_px: float = 48.0
    lambda_min: float = 1.0
    lambda_max: float = 40.0
    max_axis_ratio: float = 10.0
    inactive_us: int = 50_000
    border_px: float = 0.0
    candidate_dist_px: float = 10.0
    candidate_mahal_after: int = 50
    bg_density: float = -1.0
    bg_tau_us: int = 100_000
    rate_tau_us: int = 20_000
    rate_init: float = 2000.0
    min_update_us: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "bg_density" and v == -1.0:
                continue
            if not np.isfinite(v) or v < 0:
                raise EsuavError(f"tracker parameter {f.name} must be finite and >= 0, got {v!r}")
        if self.ring_len < 2:
            raise EsuavError("tracker parameter ring_len must be >= 2")
        if self.lambda_init <= 0 or self.gate <= 0 or self.support_gate <= 0 or self.coarse_gate_px < 1:
            raise EsuavError("tracker parameters lambda_init, gate, support_gate must be > 0, coarse_gate_px >= 1")
        if not 0.0 <= self.q_vel_ratio <= 1.0:
            raise EsuavError("tracker parameter q_vel_ratio must lie in [0, 1]")

    def to_array(self, width: int, height: int) -> np.ndarray:
        """The packed ``float64[N_PARAMS]`` vector the kernels take (layout: the ``I_*`` constants)."""
        a = np.zeros(N_PARAMS, np.float64)
        a[I_VAR:I_VAR + N_STATE] = [self.var_pos, self.var_pos, self.var_vel, self.var_vel, self.var_lambda,
                                   self.var_lambda, self.var_theta, self.var_omega, self.var_delta, self.var_delta]
        a[I_Q:I_Q + N_STATE] = [self.q_pos, self.q_pos, self.q_vel_init, self.q_vel_init, self.q_lambda,
                               self.q_lambda, self.q_theta, self.q_omega, self.q_delta, self.q_delta]
        a[I_Q_VEL] = self.q_vel
        a[I_Q_VEL_RATIO] = self.q_vel_ratio
        a[I_Q_VEL_SWITCH] = self.q_vel_switch_events
        a[I_LAMBDA_INIT] = self.lambda_init
        a[I_GATE] = self.gate
        a[I_SUPPORT_GATE] = self.support_gate
        a[I_COARSE] = self.coarse_gate_px
        a[I_LAMBDA_MIN] = self.lambda_min
        a[I_LAMBDA_MAX] = self.lambda_max
        a[I_AXIS_RATIO] = self.max_axis_ratio
        a[I_INACTIVE_US] = self.inactive_us
        a[I_BORDER] = self.border_px
        a[I_CAND_DIST] = self.candidate_dist_px
        a[I_CAND_MAHAL_AFTER] = self.candidate_mahal_after
        a[I_WIDTH] = width
        a[I_HEIGHT] = height
        a[I_BG_DENSITY] = self.bg_density
        a[I_BG_TAU_US] = max(1, self.bg_tau_us)
        a[I_RATE_TAU_US] = max(1, self.rate_tau_us)
        a[I_RATE_INIT] = self.rate_init
        a[I_MIN_UPDATE_US] = self.min_update_us
        return a

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BlobParams":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise EsuavError(f"unknown tracker parameter(s): {', '.join(sorted(unknown))}")
        return cls(**d)
