"""Tracking metrics: a hand-computed MOT case, equality with motmetrics' own, and track sampling/derivation."""

from __future__ import annotations

import motmetrics as mm
import numpy as np
import pytest

from eval.tracking import (EventTrackAccumulator, Tracks, identities_per_object, identity_summary, mot_accumulator,
                           mot_metrics, tracks_from_table)


def _tracks(rows, source="test"):
    rows = sorted(rows)
    k, i, x, y = (np.array(c) for c in zip(*rows))
    return Tracks(k.astype(np.int64), i.astype(np.int64), x.astype(float), y.astype(float), source)


GT = [(k, 1, 0, 0) for k in range(4)] + [(k, 2, 500, 500) for k in range(4)] + [(1, 3, 200, 200)]
PRED = ([(k, 10, 1, 0) for k in range(4)] + [(0, 20, 500, 502), (1, 20, 500, 502), (2, 30, 500, 501),
        (3, 30, 500, 501), (3, 40, 1000, 50), (1, 50, 301, 200)])


def test_hand_computed_mot():
    m = mot_metrics([mot_accumulator(_tracks(GT), _tracks(PRED), n_frames=4, gate_px=100)], ["s"])
    # 9 gt points; matches A-10 x4, B-20 x2, B-30 x2 (one switch); misses: C (pred 50 is 101 px away: gated);
    # false positives: 40 and 50
    assert (m["num_objects"], m["num_misses"], m["num_false_positives"], m["num_switches"]) == (9, 1, 2, 1)
    assert m["mota"] == pytest.approx(1 - (1 + 2 + 1) / 9)
    assert m["recall"] == pytest.approx(8 / 9)
    assert m["precision"] == pytest.approx(8 / 10)
    # identities: A<->10 (4), B<->20 or 30 (2) => IDTP 6, IDFN 3, IDFP 4
    assert m["idf1"] == pytest.approx(2 * 6 / (2 * 6 + 4 + 3))
    # a 99 px gap is inside the gate: C is matched to 50 now
    pred = [r if r[1] != 50 else (1, 50, 299, 200) for r in PRED]
    m2 = mot_metrics([mot_accumulator(_tracks(GT), _tracks(pred), n_frames=4, gate_px=100)], ["s"])
    assert (m2["num_misses"], m2["num_false_positives"]) == (0, 1)
    # and a 50 px gate turns the 99 px pair back into a miss and a false positive
    m3 = mot_metrics([mot_accumulator(_tracks(GT), _tracks(pred), n_frames=4, gate_px=50)], ["s"])
    assert (m3["num_misses"], m3["num_false_positives"]) == (1, 2)


def test_identities_per_object_counts_distinct_matched_ids():
    acc = mot_accumulator(_tracks(GT), _tracks(PRED), n_frames=4, gate_px=100)
    # A is matched to 10 only; B to 20 then 30; C never (its only candidate is gated out)
    assert identities_per_object(acc) == {1: 1, 2: 2, 3: 0}
    # a drone lost for a frame and re-acquired under a new id counts both; re-acquired under its old id, one
    gt = [(k, 1, 0, 0) for k in range(6)]
    new_id = [(k, 10 if k < 2 else 11, 0, 1) for k in (0, 1, 3, 4, 5)]
    same_id = [(k, 10, 0, 1) for k in (0, 1, 3, 4, 5)]
    per = [identities_per_object(mot_accumulator(_tracks(gt), _tracks(p), n_frames=6)) for p in (new_id, same_id)]
    assert per == [{1: 2}, {1: 1}]
    s = identity_summary([identities_per_object(acc), per[0]])
    assert (s["ids_per_gt"], s["ids_per_gt_max"], s["gt_matched"], s["gt_objects"]) == ((1 + 2 + 2) / 3, 2, 3, 4)


def test_equals_motmetrics_directly():
    rng = np.random.default_rng(0)
    gt = [(k, i, 100 * i + rng.normal(0, 5), 50 + k) for k in range(30) for i in (1, 2, 3) if rng.random() < 0.8]
    pr = [(k, 10 + i + (k > 15), 100 * i + rng.normal(0, 40), 50 + k) for k in range(30) for i in (1, 2, 3)
          if rng.random() < 0.7]
    g, p = _tracks(gt), _tracks(pr)
    ours = mot_metrics([mot_accumulator(g, p, n_frames=30, gate_px=60)], ["s"])
    acc = mm.MOTAccumulator(auto_id=False)
    for k in range(30):
        gs = [r for r in sorted(gt) if r[0] == k]
        ps = [r for r in sorted(pr) if r[0] == k]
        if not gs and not ps:
            continue
        d = mm.distances.norm2squared_matrix(np.array([r[2:] for r in gs]).reshape(-1, 2),
                                             np.array([r[2:] for r in ps]).reshape(-1, 2), max_d2=60 ** 2)
        acc.update([r[1] for r in gs], [r[1] for r in ps], np.sqrt(d), frameid=k)
    ref = mm.metrics.create().compute(acc, metrics=["mota", "idf1", "recall", "precision", "num_switches"])
    for k in ("mota", "idf1", "recall", "precision", "num_switches"):
        assert ours[k] == pytest.approx(float(ref[k].iloc[0]))
    assert 0 < ours["mota"] < 1 and ours["num_switches"] > 0


def test_pooled_over_sequences_equals_concatenation():
    g, p = _tracks(GT), _tracks(PRED)
    a = mot_accumulator(g, p, n_frames=4)
    b = mot_accumulator(g, _tracks([r for r in PRED if r[1] == 10]), n_frames=4)
    pooled = mot_metrics([a, b], ["a", "b"])
    # the second sequence: 9 gt, 4 matched, 5 misses, no FP, no switch
    assert pooled["num_objects"] == 18
    assert pooled["mota"] == pytest.approx(1 - (1 + 2 + 1 + 5) / 18)


def test_table_sampling_nearest_to_frame_middle():
    hz, t0 = 30.0, 1000
    # frame 0 = [1000, 34333.3): middle 17666.7; rows at 2000 (far) and 17000 (near); frame 1 row at 40000
    table = {"t_us": np.array([2000, 17000, 40000, 17000]), "target": np.array([1, 1, 1, 2]),
             "cx": np.array([1.0, 2.0, 3.0, 9.0]), "cy": np.array([0.0, 0.0, 0.0, 0.0])}
    tr = tracks_from_table(table, t0=t0, frame_hz=hz, source="x")
    assert tr.frame.tolist() == [0, 0, 1] and tr.id.tolist() == [1, 2, 1]
    assert tr.cx.tolist() == [2.0, 9.0, 3.0]


def test_event_derived_tracks_are_frame_means_across_chunks():
    rng = np.random.default_rng(1)
    n = 5000
    t = np.sort(rng.integers(0, 400_000, n)).astype(np.int64)
    x = rng.integers(0, 640, n).astype(np.uint16)
    y = rng.integers(0, 480, n).astype(np.uint16)
    tg = rng.integers(0, 4, n).astype(np.int32)
    score = rng.random(n).astype(np.float32)
    acc = EventTrackAccumulator(t0=int(t[0]), frame_hz=30.0, source="s")
    for s in range(0, n, 333):
        acc.update(t[s:s + 333], x[s:s + 333], y[s:s + 333], tg[s:s + 333], score[s:s + 333], 0.5)
    tr = acc.tracks()
    k = ((t - t[0]) * 30) // 1_000_000
    sel = (tg > 0) & (score >= 0.5)
    exp = sorted({(int(a), int(b)) for a, b in zip(k[sel], tg[sel])})
    assert list(zip(tr.frame.tolist(), tr.id.tolist())) == exp
    for j, (kk, ii) in enumerate(exp):
        m = sel & (k == kk) & (tg == ii)
        assert tr.cx[j] == pytest.approx(x[m].mean()) and tr.cy[j] == pytest.approx(y[m].mean())
