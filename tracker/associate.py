"""Event-to-blob association (AEMOT, ``angus-apps/AEMOT`` ``DataAssociation.cpp``) over a uniform spatial grid.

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
from tracker.predict import residual_a
from tracker.state import AMBIGUOUS, CANDIDATE, UNASSOCIATED, VALID


# ``*_a`` functions work on the plain arrays they use and are inlined into the chunk kernel (no per-event call
# passes the whole state tuple); the documented ``BlobState`` functions below wrap them.
@njit(cache=True, nogil=True, inline="always")
def cell_index_a(grid, px, py):
    cell = grid[0]
    ncol = grid[1]
    nrow = grid[2]
    cx = int(px // cell) if px >= 0.0 else 0
    cy = int(py // cell) if py >= 0.0 else 0
    if cx >= ncol:
        cx = ncol - 1
    if cy >= nrow:
        cy = nrow - 1
    return cy * ncol + cx


@njit(cache=True, nogil=True, inline="always")
def blob_near_a(head, grid, xi, yi):
    """Whether any blob is listed in the 3x3 grid cells around pixel (xi, yi) (ints >= 0): the only cells
    :func:`gather_a` looks at, so ``False`` means the event reaches no blob (the chunk kernels' early reject)."""
    csz = grid[0]
    ncol = grid[1]
    nrow = grid[2]
    cx = xi // csz
    cy = yi // csz
    for yy in range(max(cy - 1, 0), min(cy + 2, nrow)):
        for xx in range(max(cx - 1, 0), min(cx + 2, ncol)):
            if head[yy * ncol + xx] >= 0:
                return True
    return False


@njit(cache=True, nogil=True, inline="always")
def grid_remove_a(cell, nxt, prv, head, i):
    c = cell[i]
    if c < 0:
        return
    p = prv[i]
    n = nxt[i]
    if p >= 0:
        nxt[p] = n
    else:
        head[c] = n
    if n >= 0:
        prv[n] = p
    cell[i] = -1
    nxt[i] = -1
    prv[i] = -1


@njit(cache=True, nogil=True, inline="always")
def grid_insert_a(cell, nxt, prv, head, i, c):
    h = head[c]
    nxt[i] = h
    prv[i] = -1
    if h >= 0:
        prv[h] = i
    head[c] = i
    cell[i] = c


@njit(cache=True, nogil=True, inline="always")
def grid_place_a(X, grid, cell, nxt, prv, head, i):
    c = cell_index_a(grid, X[i, 0], X[i, 1])
    if c != cell[i]:
        grid_remove_a(cell, nxt, prv, head, i)
        grid_insert_a(cell, nxt, prv, head, i, c)


@njit(cache=True, nogil=True, inline="always")
def gather_a(X, t_pred, status, t_start, t_end, t_update, n_events, head, nxt, grid, ex, ey, sg, t, prm, slots,
             dist):
    """:func:`gather` on the arrays of the state it uses."""
    cell = grid[0]
    ncol = grid[1]
    nrow = grid[2]
    g = prm[I_COARSE]
    g2 = g * g
    inactive = prm[I_INACTIVE_US]
    # integer division where it is exact (event pixels are >= 0): float floor division is slow
    cx = int(ex) // cell if ex >= 0.0 else int(ex // cell)
    cy = int(ey) // cell if ey >= 0.0 else int(ey // cell)
    n = 0
    for yy in range(cy - 1, cy + 2):
        if yy < 0 or yy >= nrow:
            continue
        for xx in range(cx - 1, cx + 2):
            if xx < 0 or xx >= ncol:
                continue
            i = head[yy * ncol + xx]
            while i >= 0:
                dx = ex - X[i, 0]
                dy = ey - X[i, 1]
                if dx * dx + dy * dy < g2:
                    st = status[i]
                    if ((st == VALID or st == CANDIDATE) and t_start[i] <= t and t < t_end[i]
                            and t - t_update[i] <= inactive):
                        w0, w1, m = residual_a(X, t_pred, i, ex, ey, sg, t)
                        if st == CANDIDATE and n_events[i] < prm[I_CAND_MAHAL_AFTER]:
                            # candidates still gate by Euclidean distance: store it scaled onto the gate
                            dc = prm[I_CAND_DIST]
                            m = (w0 * w0 + w1 * w1) / (dc * dc) * prm[I_GATE]
                        slots[n] = i
                        dist[n] = m
                        n += 1
                i = nxt[i]
    return n


@njit(cache=True, nogil=True, inline="always")
def associate_a(status, prm, slots, dist, n):
    """:func:`associate` on the state's ``status`` array."""
    gate = prm[I_GATE]
    for tier in (VALID, CANDIDATE):
        k = 0
        for j in range(n):
            i = slots[j]
            if status[i] == tier and dist[j] < gate:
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


@njit(cache=True, nogil=True)
def cell_index(s, px, py):
    """Grid cell of a position (px), clamped to the grid."""
    return cell_index_a(s.grid, px, py)


@njit(cache=True, nogil=True)
def grid_remove(s, i):
    """Takes slot ``i`` out of its grid cell (no-op when it is in none)."""
    grid_remove_a(s.cell, s.nxt, s.prv, s.head, i)


@njit(cache=True, nogil=True)
def grid_insert(s, i, c):
    """Puts slot ``i`` at the head of cell ``c``."""
    grid_insert_a(s.cell, s.nxt, s.prv, s.head, i, c)


@njit(cache=True, nogil=True)
def grid_place(s, i):
    """Moves slot ``i`` to the cell of its current centre when it changed."""
    grid_place_a(s.x, s.grid, s.cell, s.nxt, s.prv, s.head, i)


@njit(cache=True, nogil=True)
def gather(s, ex, ey, sg, t, prm, slots, dist):
    """Active blobs near an event: fills ``slots[:n]`` (int32) and ``dist[:n]`` (squared Mahalanobis distance,
    float64) and returns ``n``.

    Kept: status CANDIDATE or VALID, ``t_start <= t < t_end``, updated within ``inactive_us``, stored centre within
    ``coarse_gate_px`` of ``(ex, ey)`` px. ``t`` is internal time, us; ``sg`` the signed polarity.
    """
    return gather_a(s.x, s.t_pred, s.status, s.t_start, s.t_end, s.t_update, s.n_events, s.head, s.nxt, s.grid,
                    ex, ey, sg, t, prm, slots, dist)


@njit(cache=True, nogil=True)
def associate(s, prm, slots, dist, n):
    """AEMOT decision over the ``n`` gathered blobs.

    Returns ``(result, k)``: ``result`` is the slot (>= 0), ``AMBIGUOUS`` or ``UNASSOCIATED``; the ``k`` gated
    blobs of the winning tier are moved to ``slots[:k]`` (for AMBIGUOUS these are the blobs to predict).
    ``dist`` is reordered with ``slots``.
    """
    return associate_a(s.status, prm, slots, dist, n)
