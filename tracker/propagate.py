"""Chunk kernels: advance the blob state over a chunk of events, one event at a time.

Per event (internal time ``t = direction * t_us``, non-decreasing within and across chunks):

1. trajectory ticks: for every millisecond ``tau <= t`` not yet sampled, the lifecycle check
   (:mod:`tracker.lifecycle`) and one sample per active blob of its state predicted to ``tau``;
2. :func:`tracker.associate.gather` the blobs near the event, the label from
   :func:`tracker.support.support_target`, the decision from :func:`tracker.associate.associate`;
3. one gate: predict + EKF update of that blob, lifecycle check, grid move; several: predict only;
4. outputs ``assign[k]`` (blob id, ``UNASSOCIATED`` or ``AMBIGUOUS``), ``label[k]``, ``target[k]``.

Backward propagation (``direction = -1``) feeds events in non-increasing time; negating time turns it into
forward propagation, so velocities in the state are d/d(internal time) and samples report ``direction * v``.
Nothing inside the loops allocates; the kernels draw no random numbers, so a run resumed from a copy of the
state is bit-identical to an uninterrupted one.
"""

from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np
from numba import njit

from tracker.associate import associate, gather, grid_place
from tracker.lifecycle import check_blob
from tracker.params import I_BG_TAU_US, I_HEIGHT, I_WIDTH
from tracker.predict import predict_blob
from tracker.state import AMBIGUOUS, CANDIDATE, NO_TICK, TICK_US, UNASSOCIATED, VALID
from tracker.support import support_target
from tracker.update import update_blob

N_SAMPLE_VALUES = 7  # x, y, vx, vy, l1, l2, theta


class SampleBuffer(NamedTuple):
    """Preallocated trajectory samples (``S`` rows): ``blob_id`` int64, ``t_us`` int64, ``val`` float32[S, 7]
    (x, y px; vx, vy px/s; l1, l2 px; theta rad), ``status`` int8, ``n`` int64[1] rows used."""

    blob_id: np.ndarray
    t_us: np.ndarray
    val: np.ndarray
    status: np.ndarray
    n: np.ndarray


def new_samples(rows: int) -> SampleBuffer:
    rows = int(rows)
    return SampleBuffer(np.zeros(rows, np.int64), np.zeros(rows, np.int64),
                        np.zeros((rows, N_SAMPLE_VALUES), np.float32), np.zeros(rows, np.int8),
                        np.zeros(1, np.int64))


def grow_samples(b: SampleBuffer, rows: int) -> SampleBuffer:
    out = new_samples(rows)
    n = int(b.n[0])
    out.blob_id[:n] = b.blob_id[:n]
    out.t_us[:n] = b.t_us[:n]
    out.val[:n] = b.val[:n]
    out.status[:n] = b.status[:n]
    out.n[0] = n
    return out


def new_work(capacity: int):
    """Scratch for :func:`process_chunk`: ``(work float64[3,10,3], slots int32[C], dist float64[C])``."""
    return np.zeros((3, 10, 3), np.float64), np.zeros(int(capacity), np.int32), np.zeros(int(capacity), np.float64)


@njit(cache=True, nogil=True)
def tick_background(s, prm):
    """Millisecond update of the background density estimate ``s.bg[0]`` (ev/px/s) from the unassociated events
    counted in ``s.bg[1]``: an exponential average with time constant ``bg_tau_us`` (a plain mean while warming up)."""
    s.clock[1] += 1
    a = math.exp(-TICK_US / prm[I_BG_TAU_US])
    warm = 1.0 - 1.0 / s.clock[1]
    if warm < a:
        a = warm
    s.bg[0] = a * s.bg[0] + (1.0 - a) * s.bg[1] / (TICK_US * 1e-6 * prm[I_WIDTH] * prm[I_HEIGHT])
    s.bg[1] = 0.0


@njit(cache=True, nogil=True)
def take_samples(s, tau, prm, smp, direction):
    """Lifecycle check and one sample per active blob at internal time ``tau`` (the buffer must have room for
    one row per slot)."""
    tick_background(s, prm)
    n = smp.n[0]
    for i in range(s.status.shape[0]):
        st = s.status[i]
        if (st == VALID or st == CANDIDATE) and s.t_start[i] <= tau:
            if check_blob(s, i, tau, prm):
                x = s.x[i]
                dt = (tau - s.t_pred[i]) * 1e-6
                smp.blob_id[n] = s.blob_id[i]
                smp.t_us[n] = direction * tau
                smp.val[n, 0] = x[0] + dt * x[2]
                smp.val[n, 1] = x[1] + dt * x[3]
                smp.val[n, 2] = direction * x[2]
                smp.val[n, 3] = direction * x[3]
                smp.val[n, 4] = x[4]
                smp.val[n, 5] = x[5]
                smp.val[n, 6] = x[6] + dt * x[7]
                smp.status[n] = st
                n += 1
    smp.n[0] = n


@njit(cache=True, nogil=True)
def process_event(s, prm, ex, ey, sg, t, work, slots, dist):
    """One event through association, projection and the EKF (internal time ``t``, us; ``sg`` = +-1.0).

    Returns ``(result, target)``: the slot it updated (>= 0), ``AMBIGUOUS`` or ``UNASSOCIATED``, and the target
    of the annotated support holding it (0 = none). For use inside other kernels (the detector's loop).
    """
    n = gather(s, ex, ey, sg, t, prm, slots, dist)
    if n == 0:
        s.bg[1] += 1.0
        return UNASSOCIATED, 0
    tgt = support_target(s, prm, slots, dist, n)
    res, k = associate(s, prm, slots, dist, n)
    if res >= 0:
        predict_blob(s, res, t, prm)
        update_blob(s, res, ex, ey, sg, t, prm, work)
        if check_blob(s, res, t, prm):
            grid_place(s, res)
    elif res == AMBIGUOUS:
        for j in range(k):
            i = slots[j]
            predict_blob(s, i, t, prm)
            s.n_ambiguous[i] += 1
            grid_place(s, i)
    else:
        s.bg[1] += 1.0
    return res, tgt


@njit(cache=True, nogil=True)
def process_chunk(s, prm, xs, ys, ts, ps, direction, start, assign, label, target, smp, work, slots, dist):
    """Advances the state over events ``start..N-1`` of a chunk and writes the per-event outputs.

    Args:
        s: :class:`tracker.state.BlobState`; prm: packed parameters (:meth:`BlobParams.to_array`).
        xs, ys (uint16), ts (int64 us), ps (uint8): the chunk, ``direction * ts`` non-decreasing.
        direction: +1 forward, -1 backward. start: first event to process.
        assign (int64), label (uint8), target (int32): per-event outputs, length N.
        smp: :class:`SampleBuffer`; work, slots, dist: scratch from :func:`new_work`.
    Returns:
        Index of the first event not processed: ``N`` when done, less when the sample buffer needs to grow
        (grow it and call again with that ``start``).
    """
    cap = s.status.shape[0]
    rows = smp.blob_id.shape[0]
    for k in range(start, ts.shape[0]):
        t = direction * ts[k]
        if s.clock[0] == NO_TICK:
            s.clock[0] = -((-t) // TICK_US) * TICK_US
        while s.clock[0] <= t:
            if smp.n[0] + cap > rows:
                return k
            take_samples(s, s.clock[0], prm, smp, direction)
            s.clock[0] += TICK_US
        sg = 1.0 if ps[k] > 0 else -1.0
        res, tgt = process_event(s, prm, np.float64(xs[k]), np.float64(ys[k]), sg, t, work, slots, dist)
        if res >= 0:
            assign[k] = s.blob_id[res]
        else:
            assign[k] = res
        if tgt > 0:
            label[k] = 1
            target[k] = tgt
        else:
            label[k] = 0
            target[k] = 0
    return ts.shape[0]
