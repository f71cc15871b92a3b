"""The clutter map of track initiation (tracker.detector.clutter): its count against a direct computation of the
exponential forgetting, which candidates count as failures, the cool-down it gives, and what it does in the
detector on a scene with stationary clutter."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.detector.clutter import account_candidates, new_clutter_map, set_cooldowns
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene
from tracker.state import CANDIDATE, FREE, LOST, VALID

TAU = 1e6
CLUTTER_Q = 500_000


def _settle(status, spawn_cell, cmap, quiet, last, t, *, min_fails=1.0):
    return account_candidates(np.asarray(status, np.int8), spawn_cell, cmap.fails, cmap.t_fail, quiet, last,
                              np.int64(t), TAU, min_fails, np.int64(CLUTTER_Q))


def _grid(shape=(3, 4)):
    return new_clutter_map(shape), np.zeros(shape, np.int64), np.zeros(shape, np.int64)


def test_failure_count_is_the_exponentially_forgotten_sum_of_failures():
    cmap, quiet, last = _grid()
    times = [10_000, 250_000, 900_000, 1_700_000]
    for t in times:
        cell = np.array([1 * 4 + 2], np.int64)          # cell (1, 2)
        assert _settle([LOST], cell, cmap, quiet, last, t, min_fails=99.0) == 1
        assert cell[0] == -1                               # settled once
    ref = sum(np.exp(-(times[-1] - t) / TAU) for t in times)
    assert cmap.fails[1, 2] == pytest.approx(ref, rel=1e-12)
    assert cmap.t_fail[1, 2] == times[-1]
    assert np.count_nonzero(cmap.fails) == 1


def test_only_candidates_that_end_without_promotion_are_failures():
    cmap, quiet, last = _grid()
    status = np.array([CANDIDATE, VALID, LOST, FREE, LOST], np.int8)
    cells = np.array([0, 1, 2, 3, -1], np.int64)           # the last slot has nothing pending
    last[0, 2] = 40_000
    n = _settle(status, cells, cmap, quiet, last, 50_000)
    assert n == 2                                          # the LOST and the FREE slot
    assert cells.tolist() == [0, -1, -1, -1, -1]           # the candidate still pending, the rest settled
    assert cmap.fails[0, 0] == 0 and cmap.fails[0, 1] == 0
    assert cmap.fails[0, 2] == 1.0 and cmap.fails[0, 3] == 1.0
    # a failure that makes the cell cluttered pushes its next evaluation to last_eval + the clutter cool-down
    assert quiet[0, 2] == 40_000 + CLUTTER_Q and quiet[0, 3] == CLUTTER_Q


def test_cool_down_of_a_cluttered_cell_and_of_a_missed_evaluation():
    cmap, quiet, last = _grid()
    cmap.fails[0, 0], cmap.t_fail[0, 0] = 2.0, 0            # two failures at t = 0
    t = 300_000                                            # decayed: 2 exp(-0.3) = 1.48
    gy, gx = np.array([0, 0, 1]), np.array([0, 1, 1])
    trig = np.array([True, True, False])

    def run(min_fails, miss_weight, clutter_q=CLUTTER_Q):
        q, le = quiet.copy(), last.copy()
        f, tf = cmap.fails.copy(), cmap.t_fail.copy()
        set_cooldowns(gy, gx, trig, f, tf, q, le, np.int64(t), TAU, min_fails, miss_weight, np.int64(20_000),
                      np.int64(clutter_q))
        assert (le[gy, gx] == t).all()
        return q[gy, gx] - t, f

    cool, _ = run(1.4, 0.0)
    assert cool.tolist() == [CLUTTER_Q, 20_000, 20_000]
    cool, _ = run(1.5, 0.0)                                # 1.48 < 1.5: not cluttered
    assert cool.tolist() == [20_000, 20_000, 20_000]
    cool, f = run(0.5, 0.5)                                # the missed evaluation adds 0.5 and reaches 0.5
    assert cool.tolist() == [CLUTTER_Q, 20_000, CLUTTER_Q] and f[1, 1] == 0.5
    cool, _ = run(0.5, 0.5, clutter_q=0)                   # the map off: the plain cool-down everywhere
    assert cool.tolist() == [20_000, 20_000, 20_000]


def _run(scene, cfg):
    det = Detector(width=scene.width, height=scene.height, config=cfg)
    ev = scene.events
    label = np.concatenate([det.process(ev.slice(s, min(s + 40_000, ev.size)))[0]
                            for s in range(0, ev.size, 40_000)])
    det.finish()
    return det.stats, label


def test_map_spends_fewer_evaluations_and_candidates_on_stationary_clutter_and_keeps_the_drones():
    """Toy scenes (seeds 1 and 2): two drones, four edges oscillating in place (structured clutter the verifier
    keeps rejecting, though it accepts part of it). Against the same detector with the map off: on each scene far
    fewer candidates (verifier patches) and most of the drones' events still found (the map delays a drone that
    crosses a silenced cell: on these toy scenes it keeps 0.78-1.0 of the drone recall, docs/detector.md); over
    both scenes fewer MCE evaluations and fewer clutter events labelled UAV. (The compactness gate already ends most
    clutter evaluations before ORB, so the map now saves candidates more than evaluations: 176 against 249 and
    341 against 345 evaluations; clutter labels 5 % more on one scene and 30 % fewer on the other.)"""
    clutter_on = clutter_off = evals_on = evals_off = 0
    for seed in (1, 2):
        scene = toy_scene(seed=seed, duration_s=1.5, drones=2, clutter=4, clutter_rate=60_000.0)
        drone = scene.label == 1
        off, lab_off = _run(scene, DetectorConfig(clutter_cooldown_us=0))
        on, lab_on = _run(scene, DetectorConfig())
        assert DetectorConfig().clutter_cooldown_us > 0
        assert off.failed >= 10                                # the scene does exercise the map
        assert on.candidates < 0.8 * off.candidates
        assert np.mean(lab_on[drone] == 1) >= 0.75 * np.mean(lab_off[drone] == 1) > 0.3
        evals_on += on.mce_calls
        evals_off += off.mce_calls
        clutter_on += np.count_nonzero(lab_on[~drone])
        clutter_off += np.count_nonzero(lab_off[~drone])
    assert evals_on < 0.9 * evals_off
    assert clutter_on < 0.95 * clutter_off


def test_a_map_that_is_off_never_delays_a_cell_and_a_map_without_forgetting_is_refused():
    cmap, quiet, last = _grid()
    quiet[0, 0], last[0, 0] = 30_000, 10_000
    account_candidates(np.array([LOST], np.int8), np.array([0], np.int64), cmap.fails, cmap.t_fail, quiet, last,
                       np.int64(40_000), TAU, 1.0, np.int64(0))
    assert cmap.fails[0, 0] == 1.0 and quiet[0, 0] == 30_000      # counted, but the plain cool-down stands
    from dataset.errors import EsuavError
    with pytest.raises(EsuavError, match="clutter_tau_us"):
        Detector(width=64, height=64, config=DetectorConfig(clutter_tau_us=0))
    Detector(width=64, height=64, config=DetectorConfig(clutter_tau_us=0, clutter_cooldown_us=0))  # map off: fine
