"""The pixel model against closed-form crossing times: a pixel whose log intensity rises linearly in time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dataset.synth import prims as P
from dataset.synth.render import render_steps

EPS = 0.02
C = 0.2
B = 40.0  # d(log I)/dt, 1/s
A = math.log(0.1 + EPS)  # log intensity at t = 0


def _run(refractory_us: int, step_us: int = 1000, b: float = B, a: float = A):
    """One 3x3 sensor under a rectangle covering the centre pixel fully; its intensity is exp(a + b t) - EPS."""
    Hh = Ww = 3
    n_steps = 40_000 // step_us  # 40 ms
    times = step_us * np.arange(n_steps + 1, dtype=np.int64)
    t1 = times[1:] / 1e6
    rows = P.empty(n_steps, 1)
    P.rect(rows, 0, np.ones(n_steps, bool), P.TAG_CLUTTER, np.exp(a + b * t1) - EPS, 1.0, 0.5, 0.5, 1.5, 1.5)
    regions = np.zeros((n_steps, 1, 5), np.int64)
    regions[:, 0] = (1, 1, 2, 2, step_us)
    ibg = np.full((Hh, Ww), math.exp(a) - EPS, np.float32)
    lmem = np.full((Hh, Ww), a, np.float32)
    ref = lmem.copy()
    con = np.full((Hh, Ww), C, np.float32)
    coff = con.copy()
    tlast = np.full((Hh, Ww), -(1 << 40), np.int64)
    trend = np.zeros((Hh, Ww), np.int64)
    owner = np.full((Hh, Ww), 1, np.int32)
    cap = 10_000
    out = (np.zeros(cap, np.uint16), np.zeros(cap, np.uint16), np.zeros(cap, np.int64), np.zeros(cap, np.uint8),
           np.zeros(cap, np.int32))
    s, n = render_steps(0, times, rows, regions, np.full(n_steps, 100, np.int64), np.zeros(4, np.float32), ibg, lmem,
                        ref, con, coff, tlast, trend, owner, EPS, np.full((Hh, Ww), refractory_us, np.int64), True,
                        *out, 0, np.zeros(1, np.int64))
    assert s == n_steps
    return out[2][:n], out[3][:n], out[0][:n], out[1][:n]


@pytest.mark.parametrize("step_us", [1000, 500])
@pytest.mark.parametrize("sign", [1, -1])
def test_events_fire_at_the_interpolated_crossing_times(step_us, sign):
    a = A if sign > 0 else math.log(0.9 + EPS)
    t, p, x, y = _run(refractory_us=0, step_us=step_us, b=sign * B, a=a)
    k = np.arange(1, t.size + 1)
    expected = k * C / B * 1e6  # log I crosses a +- k C at t = k C / B
    assert t.size in (7, 8)  # crossings every 5 ms over 40 ms; the 8th lands on the last render time
    assert np.all(p == (1 if sign > 0 else 0)) and np.all(x == 1) and np.all(y == 1)
    assert np.all(np.abs(t - expected) <= 2.0)  # float32 state, whole-us timestamps


def test_refractory_period_spaces_events_and_resets_to_the_present_level():
    natural = C / B * 1e6  # 5000 us between crossings
    t, p, _, _ = _run(refractory_us=12_000)
    assert np.all(p == 1)
    # first crossing on time, then one event per refractory period (the pixel resets to L(t) when it fires late)
    assert abs(t[0] - natural) <= 2
    assert np.all(np.diff(t) == 12_000)
