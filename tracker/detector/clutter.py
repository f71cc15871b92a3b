"""Clutter map of track initiation: a cell of the MCE throttling grid whose candidates keep failing is evaluated
less often.

A candidate *fails* when it leaves the CANDIDATE status without becoming VALID (the verifier rejected it, it
timed out, it grew degenerate; :mod:`tracker.detector.promotion`). Per cell g of the grid
(:class:`tracker.detector.initiation.SpawnGrid`, ``mce_cell`` px), the map keeps an exponentially forgotten
count of the failures of the candidates spawned in g, and of its MCE evaluations that did not trigger::

    n_g(t) = n_g(t_f) exp(-(t - t_f) / tau) + 1        at each failure, t_f the time of the previous update
    n_g(t) = n_g(t_f) exp(-(t - t_f) / tau) + w        at each MCE evaluation of g that does not trigger
    cluttered(g, t)  <=>  n_g(t_f) exp(-(t - t_f) / tau) >= n_fail
    cooldown(g, t)   =   clutter_cooldown_us if cluttered(g, t) else mce_cooldown_us

(tau = ``clutter_tau_us`` > 0, n_fail = ``clutter_min_fails``, w = ``clutter_miss_weight``). A failure that
makes g cluttered also pushes its next evaluation to ``last_eval(g) + clutter_cooldown_us``. The map is the
per-cell, exponentially averaged clutter estimate of radar detection (clutter-map CFAR; Nitzberg, IEEE Trans.
AES 22(4), 1986) applied to the verifier's verdicts: stationary clutter (foliage, facades, hot pixels) fails at the same cells again and again,
a drone crosses a cell in a fraction of a second and, once a blob holds it, its events no longer reach the grid.
``clutter_cooldown_us`` = 0 turns the map off. The accounting runs once per control step on event time only, so
its result does not depend on chunking.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tracker.state import CANDIDATE, VALID


class ClutterMap(NamedTuple):
    """Per cell of the throttling grid: ``fails`` float64[GH, GW], the decayed count n_g at ``t_fail``
    int64[GH, GW] (us, time of the count's latest update: a failure or an evaluation that did not trigger)."""

    fails: np.ndarray
    t_fail: np.ndarray


def new_clutter_map(shape: tuple[int, int]) -> ClutterMap:
    """An empty map for a grid of ``shape`` cells."""
    return ClutterMap(np.zeros(shape, np.float64), np.zeros(shape, np.int64))


@njit(cache=True, nogil=True, inline="always")
def decayed_fails(fails, t_fail, gy, gx, t, tau_us):
    """n_g(t) of cell (gy, gx) at ``t`` us (the module's equation)."""
    c = fails[gy, gx]
    if c > 0.0 and t > t_fail[gy, gx]:
        c *= np.exp(-(t - t_fail[gy, gx]) / tau_us)
    return c


@njit(cache=True, nogil=True, inline="always")
def add_to_count(fails, t_fail, gy, gx, t, tau_us, w):
    """n_g(t) + ``w`` stored as cell (gy, gx)'s count at ``t`` us (the module's update); returns it."""
    c = decayed_fails(fails, t_fail, gy, gx, t, tau_us) + w
    fails[gy, gx] = c
    t_fail[gy, gx] = t
    return c


@njit(cache=True, nogil=True)
def account_candidates(status, spawn_cell, fails, t_fail, quiet_until, last_eval, t, tau_us, min_fails,
                       clutter_cooldown_us):
    """Settles every slot whose ``spawn_cell`` (flat cell index, -1: nothing pending) is set and whose
    ``status`` is no longer CANDIDATE: a VALID one was promoted (nothing to count), any other failed, and its
    cell's count takes the failure at ``t`` us; a cell that becomes cluttered waits until ``last_eval +
    clutter_cooldown_us``. ``spawn_cell`` of a settled slot becomes -1. Returns the number of failures."""
    gw = fails.shape[1]
    n = 0
    for i in range(status.shape[0]):
        g = spawn_cell[i]
        if g < 0:
            continue
        st = status[i]
        if st == CANDIDATE:
            continue
        spawn_cell[i] = -1
        if st == VALID:
            continue
        gy = g // gw
        gx = g - gy * gw
        c = add_to_count(fails, t_fail, gy, gx, t, tau_us, 1.0)
        n += 1
        if clutter_cooldown_us > 0 and c >= min_fails:
            q = last_eval[gy, gx] + clutter_cooldown_us
            if q > quiet_until[gy, gx]:
                quiet_until[gy, gx] = q
    return n


@njit(cache=True, nogil=True)
def set_cooldowns(gy, gx, trig, fails, t_fail, quiet_until, last_eval, t, tau_us, min_fails, miss_weight,
                  cooldown_us, clutter_cooldown_us):
    """After the evaluations at ``t`` us of the cells (gy[k], gx[k]), ``trig[k]`` whether the MCE triggered:
    an evaluation that did not trigger adds ``miss_weight`` to its cell's count; ``last_eval`` = t and
    ``quiet_until`` = t + cooldown(g, t) (the module's rule; ``clutter_cooldown_us`` <= 0: always
    ``cooldown_us``)."""
    for k in range(gy.shape[0]):
        a, b = gy[k], gx[k]
        q = cooldown_us
        if clutter_cooldown_us > 0:
            if miss_weight > 0.0 and not trig[k]:
                c = add_to_count(fails, t_fail, a, b, t, tau_us, miss_weight)
            else:
                c = decayed_fails(fails, t_fail, a, b, t, tau_us)
            if c >= min_fails:
                q = clutter_cooldown_us
        quiet_until[a, b] = t + q
        last_eval[a, b] = t
