"""Chunk kernels: advance the blob state over a chunk of events, one event at a time.

Per event (internal time ``t = direction * t_us``, non-decreasing within and across chunks):

1. trajectory ticks: for every millisecond ``tau <= t`` not yet sampled, the lifecycle check
   (:mod:`tracker.lifecycle`) and one sample per active blob of its state predicted to ``tau``;
2. (:func:`event_step_a`, the step the UAV kernel shares) :func:`tracker.associate.gather` the blobs near the
   event, the label from :func:`tracker.support.support_target`, the decision from :func:`tracker.associate.associate`;
3. one gate: predict + EKF update of that blob, lifecycle check, grid move; several: predict only;
4. outputs ``assign[k]`` (blob id, ``UNASSOCIATED`` or ``AMBIGUOUS``), ``label[k]``, ``target[k]``.

Backward propagation (``direction = -1``) feeds events in non-increasing time; negating time turns it into
forward propagation, so velocities in the state are d/d(internal time) and samples report ``direction * v``.
Nothing inside the loops allocates (the chunk kernels are compiled without reference counting, see
:func:`process_chunk`); the kernels draw no random numbers, so a run resumed from a copy of the
state is bit-identical to an uninterrupted one.
"""

from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np
from numba import njit

from tracker.associate import associate_a, blob_near_a, gather_a, grid_place_a
from tracker.lifecycle import check_blob_a
from tracker.params import I_BG_TAU_US, I_HEIGHT, I_MIN_UPDATE_US, I_WIDTH
from tracker.predict import predict_a
from tracker.state import AMBIGUOUS, CANDIDATE, NO_TICK, TICK_US, UNASSOCIATED, VALID
from tracker.support import support_target_a
from tracker.update import update_a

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


@njit(cache=True, nogil=True, inline="always")
def tick_background_dt_a(clock, bg, prm, dt_us):
    """One tick of the background density estimate, ``dt_us`` us after the last: ``bg[0]`` (ev/px/s) =
    a bg[0] + (1 - a) bg[1] / (dt W H), a = min(exp(-dt / bg_tau_us), 1 - 1/n) with n the ticks so far
    (``clock[1]``; a plain mean while warming up), from the unassociated events counted in ``bg[1]`` since the
    last tick (then reset)."""
    clock[1] += 1
    a = math.exp(-dt_us / prm[I_BG_TAU_US])
    warm = 1.0 - 1.0 / clock[1]
    if warm < a:
        a = warm
    bg[0] = a * bg[0] + (1.0 - a) * bg[1] / (dt_us * 1e-6 * prm[I_WIDTH] * prm[I_HEIGHT])
    bg[1] = 0.0


@njit(cache=True, nogil=True, inline="always")
def tick_background_a(clock, bg, prm):
    tick_background_dt_a(clock, bg, prm, TICK_US)


@njit(cache=True, nogil=True)
def tick_background(s, prm):
    """Millisecond update of the background density estimate ``s.bg[0]`` (ev/px/s) from the unassociated events
    counted in ``s.bg[1]``: an exponential average with time constant ``bg_tau_us`` (a plain mean while warming up)."""
    tick_background_a(s.clock, s.bg, prm)


@njit(cache=True, nogil=True)
def take_samples(s, tau, prm, smp, direction):
    """Lifecycle check and one sample per active blob at internal time ``tau`` (the buffer must have room for
    one row per slot)."""
    tick_background_a(s.clock, s.bg, prm)
    X = s.x
    t_pred = s.t_pred
    status = s.status
    t_start = s.t_start
    t_end = s.t_end
    t_update = s.t_update
    reason = s.reason
    cell = s.cell
    nxt = s.nxt
    prv = s.prv
    head = s.head
    blob_id = s.blob_id
    n = smp.n[0]
    for i in range(status.shape[0]):
        st = status[i]
        if (st == VALID or st == CANDIDATE) and t_start[i] <= tau:
            if check_blob_a(X, t_pred, t_start, t_end, t_update, status, reason, cell, nxt, prv, head, i, tau,
                            prm):
                dt = (tau - t_pred[i]) * 1e-6
                smp.blob_id[n] = blob_id[i]
                smp.t_us[n] = direction * tau
                smp.val[n, 0] = X[i, 0] + dt * X[i, 2]
                smp.val[n, 1] = X[i, 1] + dt * X[i, 3]
                smp.val[n, 2] = direction * X[i, 2]
                smp.val[n, 3] = direction * X[i, 3]
                smp.val[n, 4] = X[i, 4]
                smp.val[n, 5] = X[i, 5]
                smp.val[n, 6] = X[i, 6] + dt * X[i, 7]
                smp.status[n] = st
                n += 1
    smp.n[0] = n


@njit(cache=True, nogil=True, inline="always")
def event_step_a(X, Pc, status, reason, target, t_start, t_pred, t_update, t_end, n_events, n_ambiguous, ring_w,
                 ring_b, rate, ring_head, ring_n, cell, nxt, prv, head, grid, bg, prm, ex, ey, sg, t, work, slots,
                 dist):
    """The per-event step on the unpacked state arrays, shared by the plain chunk kernel (:func:`process_chunk`)
    and the UAV chunk kernel (``tracker.uav.propagate.process_chunk_uav``); inlined into both (at most 30
    arguments: CPython compiles a longer call as ``f(*args)``, which Numba cannot inline).

    Returns ``(result, target, n_gathered)``: the slot it updated (>= 0), ``AMBIGUOUS`` or ``UNASSOCIATED``; the
    target of the annotated support holding it (0 = none); how many blobs :func:`tracker.associate.gather_a`
    found near it (the UAV layer offers an unassociated event next to blobs to their UAVs).

    With ``prm[I_MIN_UPDATE_US]`` > 0 (the detector's throttle) a blob that has 8 events takes an EKF update at
    most once per that much event time; an event that gates to it in between is still assigned to it.
    """
    n = gather_a(X, t_pred, status, t_start, t_end, t_update, n_events, head, nxt, grid, ex, ey, sg, t, prm,
                 slots, dist)
    if n == 0:
        bg[1] += 1.0
        return UNASSOCIATED, 0, 0
    tgt = support_target_a(status, target, prm, slots, dist, n)
    res, k = associate_a(status, prm, slots, dist, n)
    if res >= 0:
        mu = prm[I_MIN_UPDATE_US]
        if mu <= 0.0 or t - t_update[res] >= mu or n_events[res] < 8:
            predict_a(X, Pc, t_pred, n_events, res, t, prm)
            update_a(X, Pc, rate, t_update, ring_w, ring_b, ring_head, ring_n, n_events, bg, res, ex, ey, sg, t,
                     prm, work)
            if check_blob_a(X, t_pred, t_start, t_end, t_update, status, reason, cell, nxt, prv, head, res, t,
                            prm):
                grid_place_a(X, grid, cell, nxt, prv, head, res)
    elif res == AMBIGUOUS:
        for j in range(k):
            i = slots[j]
            predict_a(X, Pc, t_pred, n_events, i, t, prm)
            n_ambiguous[i] += 1
            grid_place_a(X, grid, cell, nxt, prv, head, i)
    else:
        bg[1] += 1.0
    return res, tgt, n


@njit(cache=True, nogil=True, inline="always")
def event_a(X, Pc, status, reason, target, t_start, t_pred, t_update, t_end, n_events, n_ambiguous, ring_w,
            ring_b, rate, ring_head, ring_n, cell, nxt, prv, head, grid, bg, prm, ex, ey, sg, t, work, slots, dist):
    """:func:`event_step_a` returning ``(result, target)`` (the detector's loop, :func:`process_event`)."""
    res, tgt, _ = event_step_a(X, Pc, status, reason, target, t_start, t_pred, t_update, t_end, n_events,
                               n_ambiguous, ring_w, ring_b, rate, ring_head, ring_n, cell, nxt, prv, head, grid, bg,
                               prm, ex, ey, sg, t, work, slots, dist)
    return res, tgt


@njit(cache=True, nogil=True)
def process_event(s, prm, ex, ey, sg, t, work, slots, dist):
    """One event through association, projection and the EKF (internal time ``t``, us; ``sg`` = +-1.0).

    Returns ``(result, target)``: the slot it updated (>= 0), ``AMBIGUOUS`` or ``UNASSOCIATED``, and the target
    of the annotated support holding it (0 = none). For use inside other kernels (the detector's loop).
    """
    return event_a(s.x, s.P, s.status, s.reason, s.target, s.t_start, s.t_pred, s.t_update, s.t_end, s.n_events,
                   s.n_ambiguous, s.ring_w, s.ring_b, s.rate, s.ring_head, s.ring_n, s.cell, s.nxt, s.prv, s.head,
                   s.grid, s.bg, prm, ex, ey, sg, t, work, slots, dist)


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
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

    Speed: the state's arrays are unpacked once per chunk and the per-event kernels (the ``*_a`` functions of
    the role modules) are inlined, so that no per-event call passes (and reference-counts) the whole state
    tuple; an event whose 3x3 grid neighbourhood holds no blob costs a few integer operations. The kernel is
    compiled without Numba's reference counting (``_nrt=False``; it allocates nothing): every inlined call that
    takes arrays would otherwise incref and decref each of them with an atomic operation (the per-event step
    inlines a dozen kernels of up to 25 arrays each), about 60 % of the kernel's time with 16 blobs
    (``benchmarks/track.py``). Arrays it gets from Python carry no reference count then; the functions it calls
    (``take_samples``, the UAV tick) are compiled as usual and skip counting for them.
    """
    X = s.x
    Pc = s.P
    status = s.status
    reason = s.reason
    tgt_of = s.target
    t_start = s.t_start
    t_pred = s.t_pred
    t_update = s.t_update
    t_end = s.t_end
    n_events = s.n_events
    n_ambiguous = s.n_ambiguous
    ring_w = s.ring_w
    ring_b = s.ring_b
    rate = s.rate
    ring_head = s.ring_head
    ring_n = s.ring_n
    cell = s.cell
    nxt = s.nxt
    prv = s.prv
    head = s.head
    grid = s.grid
    clock = s.clock
    bg = s.bg
    blob_id = s.blob_id
    cap = status.shape[0]
    rows = smp.blob_id.shape[0]
    for k in range(start, ts.shape[0]):
        t = direction * ts[k]
        if clock[0] == NO_TICK:
            clock[0] = -((-t) // TICK_US) * TICK_US
        while clock[0] <= t:
            if smp.n[0] + cap > rows:
                return k
            take_samples(s, clock[0], prm, smp, direction)
            clock[0] += TICK_US
        # early reject: no blob in the 3x3 grid cells around the event (the only cells gather looks at)
        if not blob_near_a(head, grid, np.int64(xs[k]), np.int64(ys[k])):
            bg[1] += 1.0
            assign[k] = UNASSOCIATED
            label[k] = 0
            target[k] = 0
            continue
        sg = 1.0 if ps[k] > 0 else -1.0
        res, tgt, _ = event_step_a(X, Pc, status, reason, tgt_of, t_start, t_pred, t_update, t_end, n_events,
                                   n_ambiguous, ring_w, ring_b, rate, ring_head, ring_n, cell, nxt, prv, head, grid,
                                   bg, prm, np.float64(xs[k]), np.float64(ys[k]), sg, t, work, slots, dist)
        if res >= 0:
            assign[k] = blob_id[res]
        else:
            assign[k] = res
        if tgt > 0:
            label[k] = 1
            target[k] = tgt
        else:
            label[k] = 0
            target[k] = 0
    return ts.shape[0]
