"""Local motion-consistency estimation (MCE): the candidate trigger of ASUMOT (seed paper §Method, Eq. for C_k).

For an unassociated event e_k at xi_k, ORB-oriented keypoints j in K_k are detected on the SAE patch
P_k (``sae_patch`` = 64 px square) centred on xi_k, rendered as the decayed surface 255 exp(-rho (t_k - T)).
Each keypoint has an orientation theta_j (ORB's intensity centroid) and a temporal weight::

    alpha_j = exp(-rho (t_k - T(xi_j)))                    (T: latest SAE time in the 3x3 around xi_j)
    d_j     = (cos theta_j, sin theta_j)
    d_ref   = sum_j alpha_j d_j / (|sum_j alpha_j d_j| + eps)
    C_k     = sum_j alpha_j |d_j . d_ref| / (sum_j alpha_j + eps)

A candidate spawns when C_k > tau_c and |K_k| > n_min (the seed paper's rule), or by the compactness of the
patch's activity (ours, ``compact_*`` of :class:`DetectorConfig`; 0 turns each part off)::

    kappa_k = n_near / (n_patch + 1)    n_patch: active SAE pixels of P_k (age <= sae_window_us),
                                        n_near: those within r = compact_radius px of xi_k (both axes)
                                        (kappa_k = 0 when n_patch < compact_min_active)
    spawn  if  kappa_k > compact_tau                                  (C_k not computed: NaN, |K_k| = 0)
    else   if  kappa_k >= compact_gate and C_k > tau_c and |K_k| > n_min
    (kappa_k < compact_gate: no spawn, and the blur and ORB are not run)

kappa_k is high for a small object with little activity around it (a drone) and low for extended structure
(edges, foliage, texture in motion), which C_k alone does not separate from drones on the training families
(docs/detector.md, "The compactness trigger"). The orientation describes the dominant local event
structure, not the physical motion; the speed that initialises a candidate comes from a least-squares plane
fit of the same SAE patch (``sae.sae_plane_fit``), which is also the whole trigger of the ``--no-mce`` ablation
(the paper's "linear regression": fit quality R^2 > ``lr_r2_threshold`` with enough active pixels).

Keypoints: ``cv2.ORB`` by default (``backend="opencv"``); ``backend="numba"`` uses
:func:`tracker.detector.orb.orb_detect` (FAST + intensity centroid in Numba, the whole evaluation in one call,
:func:`mce_numba`), which gives the same keypoints, angles within 0.01 degree and C_k within 1e-3 (tests). On one
core the Numba path is slower than OpenCV's SIMD FAST (``benchmarks/mce_backends.py``), hence the default.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from numba import njit

from tracker.detector.config import DetectorConfig
from tracker.detector.orb import OrbScratch, orb_detect, orb_umax
from tracker.detector.sae import (decay_lut, gaussian_kernel_q8, sae_image_blur, sae_image_lut, sae_patch_activity,
                                  sae_plane_fit)

EPS = 1e-9


def consistency(theta: np.ndarray, alpha: np.ndarray, eps: float = EPS) -> tuple[float, np.ndarray]:
    """C_k and d_ref of keypoint orientations ``theta`` (rad) with temporal weights ``alpha``.

    Returns (C, d_ref); C = 0 and d_ref = (0, 0) for no keypoints.
    """
    theta = np.ascontiguousarray(theta, np.float64)
    alpha = np.ascontiguousarray(alpha, np.float64)
    if theta.size == 0:
        return 0.0, np.zeros(2)
    c, r0, r1 = consistency_kernel(theta, alpha, float(eps))
    return float(c), np.array([r0, r1])


@njit(cache=True, nogil=True)
def consistency_kernel(theta, alpha, eps):
    """(C, d_ref x, d_ref y) of :func:`consistency` (one pass for the sums, one for C)."""
    s0 = 0.0
    s1 = 0.0
    sa = 0.0
    for j in range(theta.shape[0]):
        s0 += alpha[j] * np.cos(theta[j])
        s1 += alpha[j] * np.sin(theta[j])
        sa += alpha[j]
    nrm = np.hypot(s0, s1) + eps
    r0 = s0 / nrm
    r1 = s1 / nrm
    acc = 0.0
    for j in range(theta.shape[0]):
        acc += alpha[j] * abs(np.cos(theta[j]) * r0 + np.sin(theta[j]) * r1)
    return acc / (sa + eps), r0, r1


@njit(cache=True, nogil=True)
def keypoint_alpha(T, pts, x0, y0, t_us, rho_per_us, window_us, out):
    """alpha_j = exp(-rho (t - T_j)) of keypoints ``pts`` (patch px, ``[K, 2]``; patch origin (x0, y0) on the
    sensor), T_j the latest SAE time in the 3x3 around the keypoint, t - T_j clamped to [0, window_us]."""
    h, w = T.shape
    for j in range(pts.shape[0]):
        px = np.int64(np.rint(pts[j, 0])) + x0
        py = np.int64(np.rint(pts[j, 1])) + y0
        tj = T[min(max(py, 0), h - 1), min(max(px, 0), w - 1)]
        for dy in range(-1, 2):
            qy = min(max(py + dy, 0), h - 1)
            for dx in range(-1, 2):
                qx = min(max(px + dx, 0), w - 1)
                if T[qy, qx] > tj:
                    tj = T[qy, qx]
        dt = t_us - tj
        if dt < 0:
            dt = 0
        if dt > window_us:
            dt = window_us
        out[j] = np.exp(-rho_per_us * dt)


@njit(cache=True, nogil=True)
def keypoint_consistency(T, angle_deg, pts, x0, y0, t_us, rho_per_us, window_us, eps):
    """C_k (:func:`consistency_kernel`) of keypoints with ORB angles ``angle_deg`` (degrees, float64[K], K >= 1)
    at ``pts`` (patch px ``[K, 2]``, any float type) whose weights alpha_j come from :func:`keypoint_alpha`:
    the :meth:`MotionConsistencyEstimator.keypoints` then :func:`consistency_kernel` path of
    :meth:`MotionConsistencyEstimator.evaluate` in one call (theta = angle * (pi / 180), NumPy's ``deg2rad``)."""
    n = angle_deg.shape[0]
    theta = np.empty(n)
    alpha = np.empty(n)
    for j in range(n):
        theta[j] = angle_deg[j] * (np.pi / 180.0)
    keypoint_alpha(T, pts, x0, y0, t_us, rho_per_us, window_us, alpha)
    return consistency_kernel(theta, alpha, eps)[0]


@njit(cache=True, nogil=True)
def mce_numba(T, x, y, t_us, lut, size, kq, pad, hbuf, acc, img, fast_t, edge, max_kp, umax, half_k, score, cand,
              kx, ky, kr, angle, hist, pts, rho_per_us, window_us, eps):
    """(C_k, |K_k|, active pixels) at (x, y) px, ``t_us`` us in one call: the blurred SAE patch
    (:func:`tracker.detector.sae.sae_image_blur` into ``img``), its ORB keypoints
    (:func:`tracker.detector.orb.orb_detect`) and :func:`keypoint_consistency`; C_k = 0 below 3 active pixels or
    without keypoints. ``pts`` float64[size * size, 2] is scratch."""
    n_active = sae_image_blur(T, x, y, t_us, lut, size, kq, pad, hbuf, acc, img, 3)
    if n_active < 3:
        return 0.0, 0, n_active
    n = orb_detect(img, fast_t, edge, max_kp, umax, half_k, score, cand, kx, ky, kr, angle, hist)
    if n == 0:
        return 0.0, 0, n_active
    for q in range(n):
        pts[q, 0] = kx[q]
        pts[q, 1] = ky[q]
    half = size // 2
    c = keypoint_consistency(T, angle[:n], pts[:n], x - half, y - half, t_us, rho_per_us, window_us, eps)
    return c, n, n_active


class MceResult(NamedTuple):
    """One MCE evaluation at an unassociated event."""

    consistency: float    # C_k, 1 (0 with --no-mce: R^2 is in r2)
    n_keypoints: int      # |K_k|
    trigger: bool         # spawn a candidate here
    vx: float             # px/s, plane-fit velocity estimate (speed magnitude s_i of the paper)
    vy: float             # px/s
    r2: float             # goodness of the plane fit, 1
    n_active: int         # active SAE pixels in the patch
    compactness: float = 0.0  # 1, active pixels near the event over the patch's (+1); 0 when not computed


class MotionConsistencyEstimator:
    """Evaluates C_k on the SAE at given events. Options come from :class:`DetectorConfig`; ``backend`` is
    ``"opencv"`` (``cv2.ORB``) or ``"numba"`` (:mod:`tracker.detector.orb`, the same keypoints)."""

    def __init__(self, config: DetectorConfig | None = None, *, backend: str = "opencv") -> None:
        if backend not in ("numba", "opencv"):
            raise ValueError(f"backend must be 'numba' or 'opencv', got {backend!r}")
        self.backend = backend
        self.cfg = cfg = config or DetectorConfig()
        self._img = np.zeros((cfg.sae_patch, cfg.sae_patch), np.uint8)
        ps = int(cfg.orb_patch_size)
        self._orb = cv2.ORB_create(
            nfeatures=int(cfg.orb_max_keypoints), scaleFactor=1.2, nlevels=1, edgeThreshold=ps // 2 + 1,
            firstLevel=0, WTA_K=2, scoreType=cv2.ORB_FAST_SCORE, patchSize=ps,
            fastThreshold=int(cfg.orb_fast_threshold),
        )
        self.n_calls = 0
        self._lut = decay_lut(cfg.rho * 1e-6, int(cfg.sae_window_us))  # the SAE image's decay, per us of age
        # the blur: OpenCV's bit-exact 8-bit Gaussian, fused with the SAE rendering (sae.sae_image_blur);
        # cv2.GaussianBlur itself where the kernel radius does not fit the patch (reflect-101 needs r < size)
        self._kq = gaussian_kernel_q8(cfg.sae_blur) if cfg.sae_blur > 0 else np.zeros(1, np.int32)
        r, size = self._kq.size // 2, int(cfg.sae_patch)
        self._fused_blur = cfg.sae_blur > 0 and r < size
        self._blurred = np.zeros((size, size), np.uint8)
        self._pad = np.zeros((size + 2 * r, size + 2 * r), np.int32)
        self._hbuf = np.zeros((size + 2 * r, size), np.int32)
        self._acc = np.zeros(size, np.int32)
        # per-call constants of evaluate (hoisted; the same values the per-call expressions give)
        self._size = size
        self._half = size // 2
        self._rho_us = cfg.rho * 1e-6
        self._window_us = int(cfg.sae_window_us)
        # the Numba ORB: OpenCV's edgeThreshold = patch // 2 + 1, orientation radius patch // 2
        self._orb_edge = ps // 2 + 1
        self._umax = orb_umax(ps)
        self._half_k = ps // 2
        self._scr = OrbScratch(size)
        self._pts = np.zeros((size * size, 2), np.float64)

    def _orb_keypoints(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints of an SAE image: (angle degrees float64[K], pts px float64[K, 2]) from the backend."""
        if self.backend == "opencv":
            kps = self._orb.detect(img, None)
            if not kps:
                return np.zeros(0), np.zeros((0, 2))
            ang = np.array([kp.angle for kp in kps], np.float64)
            return ang, cv2.KeyPoint_convert(kps).astype(np.float64).reshape(-1, 2)
        sc = self._scr
        n = orb_detect(img, int(self.cfg.orb_fast_threshold), self._orb_edge, int(self.cfg.orb_max_keypoints),
                       self._umax, self._half_k, sc.score, sc.cand, sc.kx, sc.ky, sc.kr, sc.angle, sc.hist)
        return sc.angle[:n].copy(), np.stack([sc.kx[:n], sc.ky[:n]], axis=1).astype(np.float64)

    def keypoints(self, T: np.ndarray, x: int, y: int, t_us: int) -> tuple[np.ndarray, np.ndarray, int]:
        """ORB keypoints of the SAE patch at (x, y): (theta rad[K], alpha[K], active pixels)."""
        cfg = self.cfg
        rho_us = cfg.rho * 1e-6
        if self._fused_blur:
            n_active = sae_image_blur(T, int(x), int(y), int(t_us), self._lut, cfg.sae_patch, self._kq, self._pad,
                                      self._hbuf, self._acc, self._blurred, 3)
            img = self._blurred
        else:
            n_active = sae_image_lut(T, int(x), int(y), int(t_us), self._lut, cfg.sae_patch, self._img)
            img = cv2.GaussianBlur(self._img, (0, 0), cfg.sae_blur) if cfg.sae_blur > 0 else self._img
        if n_active < 3:
            return np.zeros(0), np.zeros(0), n_active
        ang, pts = self._orb_keypoints(img)
        if ang.size == 0:
            return np.zeros(0), np.zeros(0), n_active
        theta = np.deg2rad(ang)
        alpha = np.empty(ang.size)
        keypoint_alpha(T, pts, int(x) - cfg.sae_patch // 2, int(y) - cfg.sae_patch // 2, int(t_us), rho_us,
                       int(cfg.sae_window_us), alpha)
        return theta, alpha, n_active

    def evaluate(self, T: np.ndarray, x: int, y: int, t_us: int, *, always_fit: bool = False) -> MceResult:
        """Runs the trigger of the configured variant (MCE, or the plane fit with ``use_mce=False``); with MCE,
        the plane-fit speed (vx, vy, r2) is computed for a trigger only, unless ``always_fit``."""
        cfg = self.cfg
        self.n_calls += 1
        if not cfg.use_mce:
            n_pts, r2, vx, vy = self.plane_fit(T, x, y, t_us)
            trig = n_pts >= cfg.lr_min_points and r2 > cfg.lr_r2_threshold
            return MceResult(0.0, 0, bool(trig), vx, vy, r2, int(n_pts))
        compact = 0.0
        if cfg.compact_tau > 0 or cfg.compact_gate > 0:
            compact, n_active = self.compactness(T, x, y, t_us)
            if cfg.compact_tau > 0 and compact > cfg.compact_tau:
                vx, vy, r2 = self._speed(T, x, y, t_us)
                return MceResult(float("nan"), 0, True, vx, vy, r2, int(n_active), compact)
            if compact < cfg.compact_gate:   # the C_k trigger cannot fire: ORB is not run
                vx, vy, r2 = self._speed(T, x, y, t_us) if always_fit else (0.0, 0.0, 0.0)
                return MceResult(float("nan"), 0, False, vx, vy, r2, int(n_active), compact)
        c, n_kp, n_active = self._consistency_at(T, int(x), int(y), int(t_us))
        trig = c > cfg.tau_c and n_kp > cfg.n_min
        # the speed estimate only matters for a candidate that spawns: the plane fit runs on triggers alone
        vx, vy, r2 = self._speed(T, x, y, t_us) if (trig or always_fit) else (0.0, 0.0, 0.0)
        return MceResult(c, n_kp, bool(trig), vx, vy, r2, int(n_active), compact)

    def compactness(self, T: np.ndarray, x: int, y: int, t_us: int, *, radius: int | None = None) -> tuple[float, int]:
        """(kappa_k, n_patch) at (x, y) px, t_us us: the module's kappa_k with ``radius`` px (default
        ``compact_radius``), 0 when the patch has fewer than ``compact_min_active`` active pixels."""
        cfg = self.cfg
        r = int(cfg.compact_radius if radius is None else radius)
        n_active, near = sae_patch_activity(T, int(x), int(y), int(t_us), self._window_us, self._size, r)
        return (near / (n_active + 1.0) if n_active >= cfg.compact_min_active else 0.0), int(n_active)

    def _speed(self, T: np.ndarray, x: int, y: int, t_us: int) -> tuple[float, float, float]:
        """(vx px/s, vy px/s, R^2) of the plane fit (:meth:`plane_fit`)."""
        _, r2, vx, vy = self.plane_fit(T, x, y, t_us)
        return vx, vy, r2

    def _consistency_at(self, T: np.ndarray, x: int, y: int, t_us: int) -> tuple[float, int, int]:
        """(C_k, |K_k|, active pixels) at (x, y) px, t_us us (ints): :meth:`keypoints` and
        :func:`consistency_kernel` with one Numba call after ORB (:func:`keypoint_consistency`), C_k = 0 without
        keypoints."""
        if self._fused_blur and self.backend == "numba":
            sc = self._scr
            c, n_kp, n_active = mce_numba(
                T, x, y, t_us, self._lut, self._size, self._kq, self._pad, self._hbuf, self._acc, self._blurred,
                int(self.cfg.orb_fast_threshold), self._orb_edge, int(self.cfg.orb_max_keypoints), self._umax,
                self._half_k, sc.score, sc.cand, sc.kx, sc.ky, sc.kr, sc.angle, sc.hist, self._pts, self._rho_us,
                self._window_us, EPS)
            return float(c), int(n_kp), int(n_active)
        if self._fused_blur:
            n_active = sae_image_blur(T, x, y, t_us, self._lut, self._size, self._kq, self._pad, self._hbuf,
                                      self._acc, self._blurred, 3)
            img = self._blurred
        else:
            cfg = self.cfg
            n_active = sae_image_lut(T, x, y, t_us, self._lut, cfg.sae_patch, self._img)
            img = cv2.GaussianBlur(self._img, (0, 0), cfg.sae_blur) if cfg.sae_blur > 0 else self._img
        if n_active < 3:
            return 0.0, 0, n_active
        ang, pts = self._orb_keypoints(img)
        if ang.size == 0:
            return 0.0, 0, n_active
        c = keypoint_consistency(T, ang, pts, x - self._half, y - self._half, t_us, self._rho_us, self._window_us,
                                 EPS)
        return float(c), int(ang.size), n_active

    def plane_fit(self, T: np.ndarray, x: int, y: int, t_us: int) -> tuple[int, float, float, float]:
        """(active pixels, R^2, vx px/s, vy px/s) of the SAE plane fit at (x, y), the speed clamped to
        ``max_speed``."""
        cfg = self.cfg
        n_pts, r2, vx, vy = sae_plane_fit(T, int(x), int(y), int(t_us), int(cfg.sae_window_us), cfg.sae_patch)
        sp = float(np.hypot(vx, vy))
        if sp > cfg.max_speed:
            vx, vy = vx * cfg.max_speed / sp, vy * cfg.max_speed / sp
        return int(n_pts), float(r2), float(vx), float(vy)
