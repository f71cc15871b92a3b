"""Motion-consistency clustering (MCC): verified blobs -> UAV-level measurements (seed paper §Motion-Consistency
Clustering).

For verified blob i (centre p_i px, velocity v_i px/s, verifier confidence y_i, consistency score C_i)::

    z_i   = (p_i, v_i),      eta_i = y_i C_i
    A_im  = lambda_p exp(-|p_i - p_m|^2 / (2 sigma_p^2)) + lambda_v exp(-|v_i - v_m|^2 / (2 sigma_v^2))
            + lambda_eta eta_i - lambda_t dt_m                       (dt_m: s since track m was last updated)

Blob i joins the track of highest affinity when that affinity exceeds tau_a (so a blob joins at most one UAV;
a UAV collects any number of blobs). Two predicted tracks whose mutual affinity (eta = 1, dt = 0) exceeds tau_a
are one UAV seen as two: the younger hands its blobs to the older (tracks are passed oldest first). Blobs that join no track are grouped among themselves the same way:
the most reliable remaining blob opens a group (a pseudo-track at its own p, v with dt = 0) and every remaining
blob whose affinity to it exceeds tau_a joins. Each group m gives::

    z_m     = sum_i eta_i z_i / (sum_i eta_i + eps)
    omega_m = sum_i eta_i / (|I_m| + eps)

and only groups with omega_m > tau_omega become measurements. ``use_mcc=False``: every blob is its own group
(each continuing the track it alone claims). The detector's ``--no-mcc`` ablation does not call this at all:
there every VALID blob is its own UAV with the blob's identity (:meth:`tracker.detector.uav.UavLayer.blob_objects`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tracker.detector.config import DetectorConfig

EPS = 1e-9


def affinity(p: np.ndarray, v: np.ndarray, eta: np.ndarray, p_trk: np.ndarray, v_trk: np.ndarray,
             dt_trk_s: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """A[N, M] between blobs (p[N,2] px, v[N,2] px/s, eta[N]) and tracks (p_trk[M,2], v_trk[M,2], dt_trk_s[M])."""
    dp2 = ((p[:, None, :] - p_trk[None, :, :]) ** 2).sum(-1)
    dv2 = ((v[:, None, :] - v_trk[None, :, :]) ** 2).sum(-1)
    return (cfg.lambda_p * np.exp(-dp2 / (2 * cfg.sigma_p ** 2))
            + cfg.lambda_v * np.exp(-dv2 / (2 * cfg.sigma_v ** 2))
            + cfg.lambda_eta * eta[:, None] - cfg.lambda_t * dt_trk_s[None, :])


class Groups(NamedTuple):
    """Result of one MCC step."""

    blob_group: np.ndarray   # int[N]: group of each blob (-1: none)
    group_track: np.ndarray  # int[G]: index of the track a group belongs to (-1: a new group)
    z: np.ndarray            # float[G, 4]: aggregated (px, py, vx, vy)
    omega: np.ndarray        # float[G]: stability weight
    stable: np.ndarray       # bool[G]: omega > tau_omega


def cluster(p: np.ndarray, v: np.ndarray, eta: np.ndarray, p_trk: np.ndarray, v_trk: np.ndarray,
            dt_trk_s: np.ndarray, cfg: DetectorConfig) -> Groups:
    """One MCC step: assigns blobs to predicted UAV tracks, groups the rest, aggregates each group.

    Blobs p[N,2] px, v[N,2] px/s, eta[N]; tracks (oldest first) p_trk[M,2], v_trk[M,2], dt_trk_s[M] s. With
    ``use_mcc`` one Numba call (:func:`cluster_kernel`); ``use_mcc=False`` the NumPy code of
    :func:`cluster_reference`."""
    if not cfg.use_mcc:
        return cluster_reference(p, v, eta, p_trk, v_trk, dt_trk_s, cfg)
    f = np.float64
    bg, gt, z, omega = cluster_kernel(
        np.ascontiguousarray(p, f).reshape(-1, 2), np.ascontiguousarray(v, f).reshape(-1, 2),
        np.ascontiguousarray(eta, f).reshape(-1), np.ascontiguousarray(p_trk, f).reshape(-1, 2),
        np.ascontiguousarray(v_trk, f).reshape(-1, 2), np.ascontiguousarray(dt_trk_s, f).reshape(-1),
        float(cfg.lambda_p), float(cfg.lambda_v), float(cfg.lambda_eta), float(cfg.lambda_t),
        float(cfg.sigma_p), float(cfg.sigma_v), float(cfg.tau_a))
    return Groups(bg, gt, z, omega, omega > cfg.tau_omega)


@njit(cache=True, nogil=True)
def _aff(px, py, vx, vy, eta, qx, qy, wx, wy, dt, lp, lv, le, lt, sp, sv):
    """A of one blob (p, v px, px/s; eta) and one track (q, w; dt s): the formula of :func:`affinity`."""
    dp2 = (px - qx) ** 2 + (py - qy) ** 2
    dv2 = (vx - wx) ** 2 + (vy - wy) ** 2
    return lp * np.exp(-dp2 / (2 * sp ** 2)) + lv * np.exp(-dv2 / (2 * sv ** 2)) + le * eta - lt * dt


@njit(cache=True, nogil=True)
def _np_sum(a, n):
    """sum(a[:n]) in NumPy's order (its pairwise sum: 8 accumulators per block of at most 128 values), so the
    aggregation equals :func:`cluster_reference`'s ``ndarray.sum`` bit for bit."""
    return _pairwise(a, 0, n)


@njit(cache=True, nogil=True)
def _pw_block(a, i0, n):
    """NumPy's pairwise-sum leaf (n <= 128): 8 accumulators, then the rest one by one."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i0 + i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[i0 + j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[i0 + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i0 + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise(a, i0, n):
    """NumPy's pairwise sum of a[i0:i0+n] (halves rounded to 8 above 128), its recursion on an explicit stack
    (a recursive function loaded from Numba's cache crashes)."""
    if n <= 128:
        return _pw_block(a, i0, n)
    fs = np.empty(64, np.int64)
    fl = np.empty(64, np.int64)
    fst = np.zeros(64, np.int64)
    vs = np.empty(64)
    nv = 0
    top = 0
    fs[0] = i0
    fl[0] = n
    while top >= 0:
        s0 = fs[top]
        ln = fl[top]
        if ln <= 128:
            vs[nv] = _pw_block(a, s0, ln)
            nv += 1
            top -= 1
            continue
        n2 = ln // 2
        n2 -= n2 % 8
        if fst[top] == 0:
            fst[top] = 1
            top += 1
            fs[top], fl[top], fst[top] = s0, n2, 0
        elif fst[top] == 1:
            fst[top] = 2
            top += 1
            fs[top], fl[top], fst[top] = s0 + n2, ln - n2, 0
        else:
            vs[nv - 2] = vs[nv - 2] + vs[nv - 1]
            nv -= 1
            top -= 1
    return vs[0]


@njit(cache=True, nogil=True)
def cluster_kernel(p, v, eta, p_trk, v_trk, dt_trk, lp, lv, le, lt, sp, sv, tau_a):
    """The ``use_mcc`` branch of :func:`cluster_reference` on plain arrays (weights lp, lv, le, lt; scales sp px,
    sv px/s; threshold tau_a). Returns (blob_group[N], group_track[G], z[G, 4], omega[G])."""
    n = p.shape[0]
    mt = p_trk.shape[0]
    blob_group = np.full(n, -1, np.int64)
    group_track = np.empty(n + mt, np.int64)
    g = 0
    if n > 0 and mt > 0:
        best = np.empty(n, np.int64)
        ok = np.zeros(n, np.bool_)
        for i in range(n):
            bm = 0
            ba = 0.0
            for m in range(mt):
                a = _aff(p[i, 0], p[i, 1], v[i, 0], v[i, 1], eta[i], p_trk[m, 0], p_trk[m, 1], v_trk[m, 0],
                         v_trk[m, 1], dt_trk[m], lp, lv, le, lt, sp, sv)
                if m == 0 or a > ba:
                    ba = a
                    bm = m
            best[i] = bm
            ok[i] = ba > tau_a
        # two motion-consistent tracks are one UAV: the younger (higher index) hands its blobs to the older
        for m2 in range(mt - 1, 0, -1):
            to = -1
            ta = 0.0
            for m in range(m2):
                a = _aff(p_trk[m2, 0], p_trk[m2, 1], v_trk[m2, 0], v_trk[m2, 1], 1.0, p_trk[m, 0], p_trk[m, 1],
                         v_trk[m, 0], v_trk[m, 1], 0.0, lp, lv, le, lt, sp, sv)
                if a > tau_a and (to < 0 or a > ta):
                    to = m
                    ta = a
            if to >= 0:
                for i in range(n):
                    if best[i] == m2:
                        best[i] = to
        for m in range(mt):
            hit = False
            for i in range(n):
                if ok[i] and best[i] == m:
                    blob_group[i] = g
                    hit = True
            if hit:
                group_track[g] = m
                g += 1
    while True:
        seed = -1
        for i in range(n):
            if blob_group[i] < 0 and (seed < 0 or eta[i] > eta[seed]):
                seed = i
        if seed < 0:
            break
        for i in range(n):
            if blob_group[i] < 0 and i != seed:
                a = _aff(p[i, 0], p[i, 1], v[i, 0], v[i, 1], eta[i], p[seed, 0], p[seed, 1], v[seed, 0],
                         v[seed, 1], 0.0, lp, lv, le, lt, sp, sv)
                if a > tau_a:
                    blob_group[i] = g
        blob_group[seed] = g
        group_track[g] = -1
        g += 1
    z = np.zeros((g, 4))
    omega = np.zeros(g)
    e = np.empty(n)
    for k in range(g):
        c = 0
        for i in range(n):
            if blob_group[i] == k:
                e[c] = eta[i]
                c += 1
        s = _np_sum(e, c)
        acc = np.zeros(4)
        for i in range(n):
            if blob_group[i] == k:
                acc[0] += eta[i] * p[i, 0]
                acc[1] += eta[i] * p[i, 1]
                acc[2] += eta[i] * v[i, 0]
                acc[3] += eta[i] * v[i, 1]
        for a in range(4):
            z[k, a] = acc[a] / (s + EPS)
        omega[k] = s / (c + EPS)
    return blob_group, group_track[:g].copy(), z, omega


def cluster_reference(p: np.ndarray, v: np.ndarray, eta: np.ndarray, p_trk: np.ndarray, v_trk: np.ndarray,
                      dt_trk_s: np.ndarray, cfg: DetectorConfig) -> Groups:
    """:func:`cluster` in NumPy (the reference of :func:`cluster_kernel`; the ``use_mcc=False`` branch)."""
    p = np.asarray(p, np.float64).reshape(-1, 2)
    v = np.asarray(v, np.float64).reshape(-1, 2)
    eta = np.asarray(eta, np.float64).reshape(-1)
    n = p.shape[0]
    blob_group = np.full(n, -1, np.int64)
    group_track: list[int] = []
    if not cfg.use_mcc:
        blob_group[:] = np.arange(n)
        group_track = [-1] * n
        if n and p_trk.shape[0]:
            # one blob, one object: each blob continues the nearest-affinity track it alone claims
            A = affinity(p, v, eta, p_trk, v_trk, dt_trk_s, cfg)
            taken: set[int] = set()
            for i in np.argsort(-A.max(axis=1), kind="stable"):
                m = int(np.argmax(A[i]))
                if A[i, m] > cfg.tau_a and m not in taken:
                    group_track[i] = m
                    taken.add(m)
    else:
        m_trk = p_trk.shape[0]
        if n and m_trk:
            A = affinity(p, v, eta, p_trk, v_trk, dt_trk_s, cfg)
            best = np.argmax(A, axis=1)
            ok = A[np.arange(n), best] > cfg.tau_a
            # two tracks that are themselves motion-consistent are one UAV: the younger (higher index; tracks
            # come oldest first) hands its blobs to the older one
            if m_trk > 1:
                At = affinity(p_trk, v_trk, np.ones(m_trk), p_trk, v_trk, np.zeros(m_trk), cfg)
                for m2 in range(m_trk - 1, 0, -1):
                    olds = np.flatnonzero(At[m2, :m2] > cfg.tau_a)
                    if olds.size:
                        best[best == m2] = olds[np.argmax(At[m2, olds])]
            for m in range(m_trk):
                members = np.flatnonzero(ok & (best == m))
                if members.size:
                    blob_group[members] = len(group_track)
                    group_track.append(m)
        rest = np.flatnonzero(blob_group < 0)
        while rest.size:
            seed = rest[np.argmax(eta[rest])]
            a = affinity(p[rest], v[rest], eta[rest], p[seed][None], v[seed][None], np.zeros(1), cfg)[:, 0]
            members = rest[(a > cfg.tau_a) | (rest == seed)]
            blob_group[members] = len(group_track)
            group_track.append(-1)
            rest = np.flatnonzero(blob_group < 0)
    g = len(group_track)
    z = np.zeros((g, 4))
    omega = np.zeros(g)
    zi = np.concatenate([p, v], axis=1)
    for k in range(g):
        members = np.flatnonzero(blob_group == k)
        s = eta[members].sum()
        z[k] = (eta[members, None] * zi[members]).sum(axis=0) / (s + EPS)
        omega[k] = s / (members.size + EPS)
    return Groups(blob_group, np.asarray(group_track, np.int64), z, omega, omega > cfg.tau_omega)
