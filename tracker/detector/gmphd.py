"""Weighted Gaussian-mixture PHD filter with labels (Vo & Ma 2006; labels after Clark, Panta & Vo 2006), the
UAV-level backend of ASUMOT (docs/detector.md).

Intensity D(x) = sum_j w_j N(x; m_j, P_j) over the state x = (px, py, vx, vy) (px, px/s). Constant velocity
with white acceleration of density sigma_a^2 over a step of dt s::

    F = [[I, dt I], [0, I]],   Q = sigma_a^2 [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]

Predict:  w <- p_S w,  m <- F m,  P <- F P F^T + Q.
Update with measurements z_i (z = H x + v, v ~ N(0, R)) of stability weights beta_i in [0, 1]::

    missed:    w_j (1 - p_D)                     (birth components' missed copies are dropped)
    detected:  w_ij = beta_i p_D w_j q_j(z_i) / (kappa + sum_l p_D w_l q_l(z_i)),   q_j(z) = N(z; H m_j, S_j)
               m_ij = m_j + K_j (z_i - H m_j),   P_ij = (I - K_j H) P_j

beta_i is the MCC stability weight omega_{k,m} (the "fractional measurement" reading: a measurement adds at most
beta_i to the expected number of targets); beta = 1 is the standard filter.

Labels: an updated or missed copy keeps its parent's label; a birth component (label 0) that a measurement
updates gets a fresh label per measurement; merging keeps the label of the heaviest member; extraction gives
each label at most once (a heavier duplicate keeps it, the lighter gets a fresh one).

Prune / merge / cap (Vo & Ma Table II): drop w < T; repeatedly take the heaviest j, merge every i with
(m_i - m_j)^T P_i^-1 (m_i - m_j) <= U; keep the J_max heaviest. A merged component's weight is capped at
``merged_weight_cap`` (1: one labelled component stands for at most one UAV; with a low p_D the missed copy
plus the detected copy would otherwise sum to up to beta / p_D). Stone Soup caps merges at 1 the same way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

BIRTH = 0  # label of a birth component not yet confirmed by a measurement


def cv_model(dt_s: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of the 2-D constant-velocity model for a step of ``dt_s`` s, state (px, py, vx, vy)."""
    dt = float(dt_s)
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    q = float(accel_std) ** 2
    Q = np.zeros((4, 4))
    Q[0, 0] = Q[1, 1] = q * dt ** 3 / 3.0
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt ** 2 / 2.0
    Q[2, 2] = Q[3, 3] = q * dt
    return F, Q


class GmPhd:
    """Weighted, labelled GM-PHD over (px, py, vx, vy).

    Args (keyword-only):
        H: measurement matrix ``[m, 4]``; R: measurement covariance ``[m, m]``.
        p_survival, p_detection: probabilities per step.
        clutter_density: kappa, per unit volume of the measurement space.
        prune_threshold, merge_threshold (squared Mahalanobis), max_components, extract_threshold,
        merged_weight_cap (``float("inf")``: Vo & Ma's plain sum).
    """

    def __init__(self, *, H: np.ndarray, R: np.ndarray, p_survival: float = 0.99, p_detection: float = 0.9,
                 clutter_density: float = 1e-9, prune_threshold: float = 1e-5, merge_threshold: float = 4.0,
                 max_components: int = 100, extract_threshold: float = 0.5, merged_weight_cap: float = 1.0) -> None:
        self.H = np.asarray(H, np.float64)
        self._H_identity = self.H.shape == (4, 4) and bool(np.array_equal(self.H, np.eye(4)))
        self.R = np.asarray(R, np.float64)
        self.p_s, self.p_d = float(p_survival), float(p_detection)
        self.kappa = float(clutter_density)
        self.prune_t, self.merge_u = float(prune_threshold), float(merge_threshold)
        self.j_max, self.extract_t = int(max_components), float(extract_threshold)
        self.w_cap = float(merged_weight_cap)
        self.w = np.zeros(0)
        self.m = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.label = np.zeros(0, np.int64)
        self._next_label = 1

    # -- bookkeeping ------------------------------------------------------------------------------------
    def new_label(self) -> int:
        lab = self._next_label
        self._next_label += 1
        return lab

    def add(self, w, m, P, label=BIRTH) -> None:
        """Appends components (``w[K]``, ``m[K,4]``, ``P[K,4,4]``, labels scalar or ``[K]``)."""
        w = np.atleast_1d(np.asarray(w, np.float64))
        m = np.asarray(m, np.float64).reshape(-1, 4)
        P = np.asarray(P, np.float64).reshape(-1, 4, 4)
        lab = np.broadcast_to(np.asarray(label, np.int64), w.shape)
        self.w = np.concatenate([self.w, w])
        self.m = np.concatenate([self.m, m])
        self.P = np.concatenate([self.P, P])
        self.label = np.concatenate([self.label, lab])

    def remove_label(self, label: int) -> None:
        keep = self.label != label
        self.w, self.m, self.P, self.label = self.w[keep], self.m[keep], self.P[keep], self.label[keep]

    @property
    def n_expected(self) -> float:
        return float(self.w.sum())

    # -- filter -------------------------------------------------------------------------------------------
    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        self.w = self.w * self.p_s
        self.m = self.m @ F.T
        self.P = F @ self.P @ F.T + Q

    def predict_cv(self, dt_s: float, accel_std: float) -> None:
        """:meth:`predict` with the (F, Q) of :func:`cv_model` (``dt_s`` s, ``accel_std`` px/s^2), in place and
        without the products by the zeros and ones of F (:func:`predict_cv_kernel`)."""
        if self.w.size:
            predict_cv_kernel(self.w, self.m, self.P, self.p_s, float(dt_s), float(accel_std) ** 2)

    def update(self, Z: np.ndarray, beta: np.ndarray | None = None) -> np.ndarray:
        """Updates with measurements ``Z[M, m]`` of weights ``beta[M]`` (default 1).

        Returns ``owner[M]``: the label of the heaviest updated component of each measurement (fresh labels for
        births), or -1 when a measurement updated nothing of weight.
        """
        Z = np.asarray(Z, np.float64).reshape(-1, self.H.shape[0])
        M, J = Z.shape[0], self.w.shape[0]
        beta = np.ones(M) if beta is None else np.asarray(beta, np.float64)
        if J == 0:
            return np.full(M, -1, np.int64)
        H, R = self.H, self.R
        if self._H_identity:
            # H = I (the detector's full-state measurement): one Numba pass, no products by I
            w, m, P, lab, owner, self._next_label = update_identity_kernel(
                np.ascontiguousarray(self.w), np.ascontiguousarray(self.m), np.ascontiguousarray(self.P),
                np.ascontiguousarray(self.label), np.ascontiguousarray(Z), np.ascontiguousarray(beta, np.float64),
                np.ascontiguousarray(R), self.p_d, self.kappa, self._next_label)
            self.w, self.m, self.P, self.label = w, m, P, lab
            return owner
        else:
            eta = self.m @ H.T                               # [J, m]
            S = H @ self.P @ H.T + R                         # [J, m, m]
            S_inv = np.linalg.inv(S)
            K = self.P @ H.T @ S_inv                         # [J, 4, m]
            P_upd = (np.eye(4)[None] - K @ H) @ self.P       # [J, 4, 4]
        d = Z[:, None, :] - eta[None, :, :]                  # [M, J, m]
        maha = np.einsum("mja,jab,mjb->mj", d, S_inv, d)
        det = np.linalg.det(S)
        q = np.exp(-0.5 * maha) / np.sqrt((2 * np.pi) ** H.shape[0] * det)[None, :]
        num = self.p_d * self.w[None, :] * q                 # [M, J]
        w_det = beta[:, None] * num / (self.kappa + num.sum(axis=1, keepdims=True))
        m_det = self.m[None] + np.einsum("jam,ijm->ija", K, d)
        is_birth = self.label == BIRTH
        # labels of detected copies: parent's; births get one fresh label per measurement
        lab_det = np.broadcast_to(self.label[None, :], (M, J)).copy()
        owner = np.full(M, -1, np.int64)
        for i in range(M):
            if is_birth.any() and w_det[i, is_birth].sum() > 0:
                lab_det[i, is_birth] = self.new_label()
            if w_det[i].max() > 0:
                owner[i] = lab_det[i, int(np.argmax(w_det[i]))]
        keep_missed = ~is_birth
        self.w = np.concatenate([self.w[keep_missed] * (1.0 - self.p_d), w_det.ravel()])
        self.m = np.concatenate([self.m[keep_missed], m_det.reshape(-1, 4)])
        self.P = np.concatenate([self.P[keep_missed], np.broadcast_to(P_upd[None], (M, J, 4, 4)).reshape(-1, 4, 4)])
        self.label = np.concatenate([self.label[keep_missed], lab_det.ravel()])
        return owner

    def prune_merge(self) -> None:
        """Vo & Ma Table II with labels (merged component takes the heaviest member's label)."""
        self.w, self.m, self.P, self.label = prune_merge_kernel(
            np.ascontiguousarray(self.w), np.ascontiguousarray(self.m), np.ascontiguousarray(self.P),
            np.ascontiguousarray(self.label), self.prune_t, self.merge_u, self.w_cap, self.j_max)

    def extract(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(labels[K], means[K,4], weights[K]) of components above the extraction threshold, one per label."""
        sel, self._next_label = extract_kernel(self.w, self.label, self.extract_t, self._next_label)
        return self.label[sel], self.m[sel], self.w[sel]

    def heaviest_per_label(self, live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(labels[K] ascending, means[K, 4]): the heaviest component (the first on ties) of each label in
        ``live`` (int64, any order) that the mixture holds; births excluded."""
        j = heaviest_per_label_kernel(self.w, self.label, np.ascontiguousarray(live, np.int64))
        return self.label[j], self.m[j]


@njit(cache=True, nogil=True)
def _merge(w, m, P, lab, P_inv, merge_u, w_cap):
    """Vo & Ma's merge loop: repeatedly the heaviest alive component j (the first on ties) absorbs every alive i
    with (m_i - m_j)^T P_i^-1 (m_i - m_j) <= merge_u. Returns (w, m, P, label, count) of the merged components,
    heaviest-first order of their seeds; the weight is capped at ``w_cap``."""
    n = w.shape[0]
    alive = np.ones(n, np.bool_)
    ow = np.empty(n)
    om = np.empty((n, 4))
    oP = np.empty((n, 4, 4))
    ol = np.empty(n, np.int64)
    members = np.empty(n, np.int64)
    k = 0
    left = n
    while left > 0:
        j = -1
        for i in range(n):
            if alive[i] and (j < 0 or w[i] > w[j]):
                j = i
        nm = 0
        for i in range(n):
            if not alive[i]:
                continue
            d = 0.0
            for a in range(4):
                da = m[i, a] - m[j, a]
                for b in range(4):
                    d += da * P_inv[i, a, b] * (m[i, b] - m[j, b])
            if d <= merge_u:
                members[nm] = i
                nm += 1
        wt = 0.0
        for q in range(nm):
            wt += w[members[q]]
        for a in range(4):
            acc = 0.0
            for q in range(nm):
                acc += w[members[q]] * m[members[q], a]
            om[k, a] = acc / wt
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for q in range(nm):
                    i = members[q]
                    acc += w[i] * (P[i, a, b] + (om[k, a] - m[i, a]) * (om[k, b] - m[i, b]))
                oP[k, a, b] = acc / wt
        ow[k] = min(wt, w_cap)
        ol[k] = lab[j]
        for q in range(nm):
            alive[members[q]] = False
        left -= nm
        k += 1
    return ow, om, oP, ol, k


@njit(cache=True, nogil=True)
def predict_cv_kernel(w, m, P, p_s, dt, q):
    """In place, the constant-velocity predict of :func:`cv_model` (q = sigma_a^2, px^2/s^3; dt s)::

        w <- p_S w,   m <- F m,   P <- F P F^T + Q,   F = [[I, dt I], [0, I]]

    computed as (F P)_a. = P_a. + dt P_(a+2). (a < 2), then (F P F^T)_.b = (F P)_.b + dt (F P)_.(b+2) (b < 2)."""
    q3 = q * dt ** 3 / 3.0
    q2 = q * dt ** 2 / 2.0
    q1 = q * dt
    for j in range(w.shape[0]):
        w[j] = w[j] * p_s
        m[j, 0] = m[j, 0] + dt * m[j, 2]
        m[j, 1] = m[j, 1] + dt * m[j, 3]
        for b in range(4):
            P[j, 0, b] = P[j, 0, b] + dt * P[j, 2, b]
            P[j, 1, b] = P[j, 1, b] + dt * P[j, 3, b]
        for a in range(4):
            P[j, a, 0] = P[j, a, 0] + dt * P[j, a, 2]
            P[j, a, 1] = P[j, a, 1] + dt * P[j, a, 3]
        P[j, 0, 0] += q3
        P[j, 1, 1] += q3
        P[j, 0, 2] += q2
        P[j, 2, 0] += q2
        P[j, 1, 3] += q2
        P[j, 3, 1] += q2
        P[j, 2, 2] += q1
        P[j, 3, 3] += q1


@njit(cache=True, nogil=True)
def inv_det4(A, out):
    """Inverse of the 4x4 matrix ``A`` into ``out`` and its determinant (Gauss-Jordan, partial pivoting)."""
    a = np.empty((4, 8))
    for r in range(4):
        for c in range(4):
            a[r, c] = A[r, c]
            a[r, 4 + c] = 1.0 if r == c else 0.0
    det = 1.0
    for c in range(4):
        p = c
        for r in range(c + 1, 4):
            if abs(a[r, c]) > abs(a[p, c]):
                p = r
        if p != c:
            det = -det
            for k in range(8):
                tmp = a[c, k]
                a[c, k] = a[p, k]
                a[p, k] = tmp
        piv = a[c, c]
        det *= piv
        for k in range(8):
            a[c, k] /= piv
        for r in range(4):
            if r != c:
                f = a[r, c]
                if f != 0.0:
                    for k in range(8):
                        a[r, k] -= f * a[c, k]
    for r in range(4):
        for c in range(4):
            out[r, c] = a[r, 4 + c]
    return det


@njit(cache=True, nogil=True)
def update_identity_kernel(w, m, P, label, Z, beta, R, p_d, kappa, next_label):
    """The update of :meth:`GmPhd.update` for H = I (z = x + v, v ~ N(0, R)), J > 0 components::

        S_j = P_j + R,  K_j = P_j S_j^-1,  P'_j = (I - K_j) P_j,  q_j(z) = N(z; m_j, S_j)
        w_ij = beta_i p_D w_j q_j(z_i) / (kappa + sum_l p_D w_l q_l(z_i)),  m_ij = m_j + K_j (z_i - m_j)

    Returns (w, m, P, label, owner[M], next_label) of the posterior: the missed copies of the non-birth
    components (w_j (1 - p_D)) first, then the detected copies measurement-major; a measurement that gives a birth
    component positive weight gives all birth components one fresh label."""
    J = w.shape[0]
    M = Z.shape[0]
    Sinv = np.empty((J, 4, 4))
    K = np.empty((J, 4, 4))
    Pu = np.empty((J, 4, 4))
    norm = np.empty(J)
    S = np.empty((4, 4))
    c = (2.0 * np.pi) ** 4
    n_birth = 0
    for j in range(J):
        if label[j] == BIRTH:
            n_birth += 1
        for a in range(4):
            for b in range(4):
                S[a, b] = P[j, a, b] + R[a, b]
        det = inv_det4(S, Sinv[j])
        norm[j] = np.sqrt(c * det)
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for k in range(4):
                    acc += P[j, a, k] * Sinv[j, k, b]
                K[j, a, b] = acc
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for k in range(4):
                    acc += ((1.0 if a == k else 0.0) - K[j, a, k]) * P[j, k, b]
                Pu[j, a, b] = acc
    n_miss = J - n_birth
    n_out = n_miss + M * J
    ow = np.empty(n_out)
    om = np.empty((n_out, 4))
    oP = np.empty((n_out, 4, 4))
    ol = np.empty(n_out, np.int64)
    owner = np.full(M, -1, np.int64)
    k = 0
    for j in range(J):
        if label[j] != BIRTH:
            ow[k] = w[j] * (1.0 - p_d)
            om[k] = m[j]
            oP[k] = P[j]
            ol[k] = label[j]
            k += 1
    d = np.empty(4)
    num = np.empty(J)
    for i in range(M):
        tot = 0.0
        for j in range(J):
            for a in range(4):
                d[a] = Z[i, a] - m[j, a]
            maha = 0.0
            for a in range(4):
                for b in range(4):
                    maha += d[a] * Sinv[j, a, b] * d[b]
            num[j] = p_d * w[j] * (np.exp(-0.5 * maha) / norm[j])
            tot += num[j]
            r = n_miss + i * J + j
            for a in range(4):
                acc = 0.0
                for b in range(4):
                    acc += K[j, a, b] * d[b]
                om[r, a] = m[j, a] + acc
            oP[r] = Pu[j]
        best = -1
        wb = 0.0
        sb = 0.0
        for j in range(J):
            r = n_miss + i * J + j
            ow[r] = beta[i] * num[j] / (kappa + tot)
            ol[r] = label[j]
            if label[j] == BIRTH:
                sb += ow[r]
            if ow[r] > wb:
                wb = ow[r]
                best = j
        if n_birth > 0 and sb > 0:
            for j in range(J):
                if label[j] == BIRTH:
                    ol[n_miss + i * J + j] = next_label
            next_label += 1
        if best >= 0:
            owner[i] = ol[n_miss + i * J + best]
    return ow, om, oP, ol, owner, next_label


@njit(cache=True, nogil=True)
def prune_merge_kernel(w, m, P, lab, prune_t, merge_u, w_cap, j_max):
    """Vo & Ma Table II: drop w < prune_t, merge (:func:`_merge`, each P_i^-1 by :func:`inv_det4`), keep the
    j_max heaviest (stable order). Returns (w, m, P, label)."""
    n = 0
    for i in range(w.shape[0]):
        if w[i] >= prune_t:
            n += 1
    kw = np.empty(n)
    km = np.empty((n, 4))
    kP = np.empty((n, 4, 4))
    kl = np.empty(n, np.int64)
    kinv = np.empty((n, 4, 4))
    k = 0
    for i in range(w.shape[0]):
        if w[i] >= prune_t:
            kw[k] = w[i]
            km[k] = m[i]
            kP[k] = P[i]
            kl[k] = lab[i]
            inv_det4(P[i], kinv[k])
            k += 1
    if n == 0:
        return kw, km, kP, kl
    ow, om, oP, ol, k = _merge(kw, km, kP, kl, kinv, merge_u, w_cap)
    if k > j_max:
        top = np.argsort(-ow[:k], kind="mergesort")[:j_max]
        return ow[top], om[top], oP[top], ol[top]
    return ow[:k], om[:k], oP[:k], ol[:k]


@njit(cache=True, nogil=True)
def extract_kernel(w, label, extract_t, next_label):
    """Indices (heaviest first, stable) of the non-birth components with w > extract_t; a label already given
    to a heavier one is replaced (in ``label``, in place) by a fresh one. Returns (indices, next_label)."""
    n = 0
    for j in range(w.shape[0]):
        if w[j] > extract_t and label[j] != BIRTH:
            n += 1
    sel = np.empty(n, np.int64)
    k = 0
    for j in range(w.shape[0]):
        if w[j] > extract_t and label[j] != BIRTH:
            sel[k] = j
            k += 1
    negw = np.empty(n)
    for q in range(n):
        negw[q] = -w[sel[q]]
    sel = sel[np.argsort(negw, kind="mergesort")]
    for q in range(n):
        lab = label[sel[q]]
        for r in range(q):
            if label[sel[r]] == lab:
                label[sel[q]] = next_label
                next_label += 1
                break
    return sel, next_label


@njit(cache=True, nogil=True)
def heaviest_per_label_kernel(w, label, live):
    """Index of the heaviest component (first on ties) of each label of ``live`` present in ``label``, in
    ascending label order (births, label 0, excluded)."""
    lv = np.sort(live)
    idx = np.full(lv.shape[0], -1, np.int64)
    for j in range(w.shape[0]):
        lab = label[j]
        if lab == BIRTH:
            continue
        q = np.searchsorted(lv, lab)
        if q < lv.shape[0] and lv[q] == lab and (idx[q] < 0 or w[j] > w[idx[q]]):
            idx[q] = j
    n = 0
    for q in range(idx.shape[0]):
        if idx[q] >= 0:
            n += 1
    out = np.empty(n, np.int64)
    n = 0
    for q in range(idx.shape[0]):
        if idx[q] >= 0:
            out[n] = idx[q]
            n += 1
    return out
