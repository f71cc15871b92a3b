"""Event-to-blob association (AEMOT, reference §2.1-2.2) over a uniform spatial grid.

Grid: square cells of ``coarse_gate_px`` px; every active blob sits in the cell of its *last updated* centre
(doubly linked lists ``head``/``nxt``/``prv``). An event looks only at the 3x3 cells around its pixel and keeps
the blobs whose stored centre lies within ``coarse_gate_px`` (Euclidean, px) -- exactly the set a brute-force
scan with the same coarse test would keep, at a cost that does not grow with the number of blobs elsewhere.

Gating of the kept blobs, each predicted to the event's own time (:func:`tracker.predict.predicted_residual`):

* VALID blob: ``m = e~^T Sigma^-1 e~ < gate`` (true squared Mahalanobis distance, ``Sigma = R diag(l^2) R^T``;
  AEMOT's code uses ``diag(1/l)``, see docs/tracker.md).
* CANDIDATE with fewer than ``candidate_mahal_after`` updates: ``|e~| < candidate_dist_px``; afterwards as VALID.

Decision: valid blobs first, then candidates. Exactly one gate -> that blob (update); several -> AMBIGUOUS (the
gated blobs are only predicted); none -> UNASSOCIATED.
"""

from __future__ import annotations

from numba import njit

from tracker.params import (I_CAND_DIST, I_CAND_MAHAL_AFTER, I_COARSE, I_GATE, I_INACTIVE_US)
from tracker.predict import predicted_residual
from tracker.state import AMBIGUOUS, CANDIDATE, UNASSOCIATED, VALID


@njit(cache=True, nogil=True)
def cell_index(s, px, py):
    """Grid cell of a position (px), clamped to the grid."""
    cell = s.grid[0]
    ncol = s.grid[1]
    nrow = s.grid[2]
    cx = int(px // cell) if px >= 0.0 else 0
    cy = int(py // cell) if py >= 0.0 else 0
    if cx >= ncol:
        cx = ncol - 1
    if cy >= nrow:
        cy = nrow - 1
    return cy * ncol + cx


@njit(cache=True, nogil=True)
def grid_remove(s, i):
    """Takes slot ``i`` out of its grid cell (no-op when it is in none)."""
    c = s.cell[i]
    if c < 0:
        return
    p = s.prv[i]
    n = s.nxt[i]
    if p >= 0:
        s.nxt[p] = n
    else:
        s.head[c] = n
    if n >= 0:
        s.prv[n] = p
    s.cell[i] = -1
    s.nxt[i] = -1
    s.prv[i] = -1


@njit(cache=True, nogil=True)
def grid_insert(s, i, c):
    """Puts slot ``i`` at the head of cell ``c``."""
    h = s.head[c]
    s.nxt[i] = h
    s.prv[i] = -1
    if h >= 0:
        s.prv[h] = i
    s.head[c] = i
    s.cell[i] = c


@njit(cache=True, nogil=True)
def grid_place(s, i):
    """Moves slot ``i`` to the cell of its current centre when it changed."""
    c = cell_index(s, s.x[i, 0], s.x[i, 1])
    if c != s.cell[i]:
        grid_remove(s, i)
        grid_insert(s, i, c)


@njit(cache=True, nogil=True)
def gather(s, ex, ey, sg, t, prm, slots, dist):
    """Active blobs near an event: fills ``slots[:n]`` (int32) and ``dist[:n]`` (squared Mahalanobis distance,
    float64) and returns ``n``.

    Kept: status CANDIDATE or VALID, ``t_start <= t < t_end``, updated within ``inactive_us``, stored centre within
    ``coarse_gate_px`` of ``(ex, ey)`` px. ``t`` is internal time, us; ``sg`` the signed polarity.
    """
    cell = s.grid[0]
    ncol = s.grid[1]
    nrow = s.grid[2]
    g = prm[I_COARSE]
    g2 = g * g
    inactive = prm[I_INACTIVE_US]
    cx = int(ex // cell)
    cy = int(ey // cell)
    n = 0
    for yy in range(cy - 1, cy + 2):
        if yy < 0 or yy >= nrow:
            continue
        for xx in range(cx - 1, cx + 2):
            if xx < 0 or xx >= ncol:
                continue
            i = s.head[yy * ncol + xx]
            while i >= 0:
                dx = ex - s.x[i, 0]
                dy = ey - s.x[i, 1]
                if dx * dx + dy * dy < g2:
                    st = s.status[i]
                    if ((st == VALID or st == CANDIDATE) and s.t_start[i] <= t and t < s.t_end[i]
                            and t - s.t_update[i] <= inactive):
                        w0, w1, m = predicted_residual(s, i, ex, ey, sg, t)
                        if st == CANDIDATE and s.n_events[i] < prm[I_CAND_MAHAL_AFTER]:
                            # candidates still gate by Euclidean distance: store it scaled onto the gate
                            dc = prm[I_CAND_DIST]
                            m = (w0 * w0 + w1 * w1) / (dc * dc) * prm[I_GATE]
                        slots[n] = i
                        dist[n] = m
                        n += 1
                i = s.nxt[i]
    return n


@njit(cache=True, nogil=True)
def associate(s, prm, slots, dist, n):
    """AEMOT decision over the ``n`` gathered blobs.

    Returns ``(result, k)``: ``result`` is the slot (>= 0), ``AMBIGUOUS`` or ``UNASSOCIATED``; the ``k`` gated
    blobs of the winning tier are moved to ``slots[:k]`` (for AMBIGUOUS these are the blobs to predict).
    ``dist`` is reordered with ``slots``.
    """
    gate = prm[I_GATE]
    for tier in (VALID, CANDIDATE):
        k = 0
        for j in range(n):
            i = slots[j]
            if s.status[i] == tier and dist[j] < gate:
                # swap into the front
                si = slots[k]
                sd = dist[k]
                slots[k] = i
                dist[k] = dist[j]
                slots[j] = si
                dist[j] = sd
                k += 1
        if k == 1:
            return slots[0], 1
        if k > 1:
            return AMBIGUOUS, k
    return UNASSOCIATED, 0
