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
there every VALID blob is its own UAV with the blob's identity (``Detector._blob_objects``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
    """One MCC step: assigns blobs to predicted UAV tracks, groups the rest, aggregates each group."""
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
