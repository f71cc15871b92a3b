"""Track initiation: the MCE trigger on the throttling grid of the SAE, and the CANDIDATE blob it spawns (seed
paper, Algorithm 1, lines "if e_k unassociated: MCE; if C_k > tau_c: spawn").

Once per control step at time t_b (us), over the cells g of the SAE's ``mce_cell`` px grid
(:class:`tracker.detector.sae.Sae`)::

    busy(g)  = cell_n(g) >= mce_min_events  and  quiet_until(g) <= t_b
    order    = busy cells by (last_eval ascending, cell_n descending)       (least recently evaluated first)
    skip g   if  min_b |xi_g - c_b|^2 < d^2   (c_b: a live blob's centre, d = max(d_clear, d_skip); or a
             candidate spawned this step, d = d_clear)
    evaluate MCE at xi_g, the cell's latest unassociated event, for at most ``mce_max_per_step`` cells
    spawn    a CANDIDATE at xi_g when the MCE triggers (C_k > tau_c and |K_k| > n_min, :mod:`.mce`)
    after:   quiet_until(g) = t_b + cooldown(g), last_eval(g) = t_b for every evaluated cell; cell_n = 0

(cooldown(g) = ``mce_cooldown_us``, or ``clutter_cooldown_us`` in a cell whose candidates keep failing: the
clutter map, :mod:`tracker.detector.clutter`; d_clear = ``mce_spawn_clearance`` px, d_skip =
``mce_blob_skip_px`` px, 0 by default: a cell a live blob already explains; a cell skipped for being near a
blob costs no evaluation.) ASUMOT-Tiny
evaluates on one step in ``tiny_mce_every`` only, at most ``tiny_max_per_step`` cells. The candidate is the
core's blob (:func:`tracker.lifecycle.initiate_slot`: zero velocity, l1 = l2 = ``lambda_init`` px, rate
``rate_init``); its detector state (:class:`tracker.detector.state.DetectorState`) starts from the MCE result:
C_k (1 with ``use_mce=False``, the plane-fit trigger, so eta = y_hat; ``compact_eta`` for a candidate of the
compactness trigger, which has no C_k), the plane-fit speed |v| px/s, y_hat = 0 (1 with ``use_mt=False``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from dataset.errors import EsuavError
from tracker.blobs import BlobTracker
from tracker.detector.clutter import ClutterMap, set_cooldowns
from tracker.detector.config import DetectorConfig
from tracker.detector.mce import MceResult, MotionConsistencyEstimator
from tracker.detector.sae import NEVER, Sae
from tracker.detector.state import DetectorState
from tracker.lifecycle import free_slot, initiate_slot
from tracker.state import CANDIDATE, NO_END, VALID


class SpawnGrid(NamedTuple):
    """Per-cell throttle of the MCE, on the SAE's grid: ``quiet_until`` int64[GH, GW] (no evaluation before
    this time, us) and ``last_eval`` int64[GH, GW] (time of the last evaluation, us; ``NEVER`` when none)."""

    quiet_until: np.ndarray
    last_eval: np.ndarray


def new_spawn_grid(sae: Sae) -> SpawnGrid:
    """An empty throttle for the grid of ``sae``."""
    return SpawnGrid(np.zeros_like(sae.cell_n, dtype=np.int64), np.full_like(sae.cell_n, NEVER, dtype=np.int64))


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


def reset_slot(ds: DetectorState, i: int, *, t_us: int, result: MceResult, cfg: DetectorConfig, cell: int) -> None:
    """The detector state of a candidate that has just taken slot ``i`` at ``t_us`` us from MCE ``result`` in
    the grid cell of flat index ``cell``."""
    ds.ring_head[i] = ds.ring_n[i] = 0
    ds.n_conf[i] = 0
    ds.y_hat[i] = 0.0 if cfg.use_mt else 1.0
    c = result.consistency
    # --no-mce has no C_k (eta = y_hat); a candidate the compactness trigger spawned has none either (NaN)
    ds.c_score[i] = 1.0 if not cfg.use_mce else (cfg.compact_eta if np.isnan(c) else c)
    ds.spawn_speed[i] = float(np.hypot(result.vx, result.vy))
    ds.verified_at[i] = 0
    ds.verified_t[i] = t_us
    ds.dir_set[i] = False
    ds.uav_of[i] = 0
    ds.spawn_cell[i] = cell


def spawn_candidates(trk: BlobTracker, ds: DetectorState, sae: Sae, grid: SpawnGrid, clutter: ClutterMap,
                     mce: MotionConsistencyEstimator, cfg: DetectorConfig, *, t_b: int, step_index: int,
                     next_blob: int) -> tuple[int, int, int]:
    """One initiation step at ``t_b`` us (the module's rule), in place on the core's state, ``ds``, ``sae``
    (its step counters are cleared) and ``grid`` (cool-downs from ``clutter``). New blobs take the ids
    ``next_blob``, ``next_blob + 1``, ...; at capacity the step stops spawning (the state does not grow inside a run).

    Returns ``(next_blob, evaluations, candidates)``."""
    T, cell_n, cell_x, cell_y, cell_t = sae
    if cfg.tiny and (step_index % cfg.tiny_mce_every) != 0:
        cell_n[:] = 0
        return next_blob, 0, 0
    cap = cfg.tiny_max_per_step if cfg.tiny else cfg.mce_max_per_step
    gy, gx = np.nonzero((cell_n >= cfg.mce_min_events) & (grid.quiet_until <= t_b))
    n_eval = n_new = 0
    if gy.size:
        # least recently evaluated cells first, then the busiest: with a budget smaller than the number of
        # busy cells (Tiny, dense clutter) the evaluations rotate over all of them instead of returning to
        # the same busiest (clutter) cells at every MCE step
        order_a = np.lexsort((-cell_n[gy, gx], grid.last_eval[gy, gx]))
        s = trk.state
        act = np.flatnonzero((s.status == CANDIDATE) | (s.status == VALID))
        bx, by = s.x[act, 0], s.x[act, 1]
        clear2 = float(cfg.mce_spawn_clearance ** 2)
        skip2 = float(max(cfg.mce_spawn_clearance, cfg.mce_blob_skip_px) ** 2)   # live blobs
        order = order_a.tolist()
        ecx, ecy = cell_x[gy, gx], cell_y[gy, gx]
        cxs, cys, cts = ecx.tolist(), ecy.tolist(), cell_t[gy, gx].tolist()
        # squared distance from the busy cells' events to the nearest live blob, one Numba call per chunk of
        # cells in evaluation order (near_blobs; the blobs do not move during the loop; the candidates
        # spawned in it are checked one by one)
        near = np.zeros(gy.size, np.bool_)
        chunk = 2 * cap
        spawned: list[tuple[int, int]] = []
        evaluated: list[int] = []   # the cells evaluated (their cooldown and last evaluation are set below)
        triggered: list[bool] = []
        evaluate = mce.evaluate
        lam, rate = float(trk.params.lambda_init), float(trk.params.rate_init)
        for k, j in enumerate(order):
            if len(evaluated) >= cap:
                break
            if k % chunk == 0 and bx.size:
                near_blobs(order_a, k, k + chunk, ecx, ecy, bx, by, skip2, near)
            if near[j]:
                continue
            ex, ey, et = cxs[j], cys[j], cts[j]
            if spawned and any((qx - ex) ** 2 + (qy - ey) ** 2 < clear2 for qx, qy in spawned):
                continue
            evaluated.append(j)
            r = evaluate(T, ex, ey, et)
            triggered.append(r.trigger)
            if not r.trigger:
                continue
            i = seed_candidate(s, trk.prm, next_blob, int(et), float(ex), float(ey), lam, rate, trk.width,
                               trk.height)
            if i == -1:
                break  # capacity reached: no growth inside a run
            if i < 0:
                raise EsuavError(f"cannot seed blob {next_blob} at ({ex}, {ey})")
            next_blob += 1
            reset_slot(ds, i, t_us=et, result=r, cfg=cfg, cell=int(gy[j]) * cell_n.shape[1] + int(gx[j]))
            n_new += 1
            spawned.append((ex, ey))
        if evaluated:
            n_eval = len(evaluated)
            ev = np.asarray(evaluated, np.int64)
            set_cooldowns(gy[ev], gx[ev], np.asarray(triggered, np.bool_), clutter.fails, clutter.t_fail,
                          grid.quiet_until, grid.last_eval, np.int64(t_b), float(cfg.clutter_tau_us),
                          float(cfg.clutter_min_fails), float(cfg.clutter_miss_weight),
                          np.int64(cfg.mce_cooldown_us), np.int64(cfg.clutter_cooldown_us))
    cell_n[:] = 0
    return next_blob, n_eval, n_new
