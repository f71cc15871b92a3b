"""Association: the spatial grid finds exactly what a brute-force scan finds; AEMOT's decision rules; two
crossing blobs keep their identities."""

from __future__ import annotations

import numpy as np

from tracker.associate import associate, gather
from tracker.blobs import AMBIGUOUS, UNASSOCIATED, BlobTracker
from tracker.params import BlobParams
from tracker.predict import predicted_residual
from tracker.state import CANDIDATE, VALID
from tracker.testing import GaussBlob, blob_scene


def _brute(s, prm, params, ex, ey, sg, t):
    out = {}
    for i in range(s.status.shape[0]):
        if s.status[i] not in (VALID, CANDIDATE):
            continue
        if not (s.t_start[i] <= t < s.t_end[i]) or t - s.t_update[i] > params.inactive_us:
            continue
        if np.hypot(ex - s.x[i, 0], ey - s.x[i, 1]) >= params.coarse_gate_px:
            continue
        out[i] = predicted_residual.py_func(s, i, ex, ey, sg, t)[2]
    return out


def test_grid_gather_equals_brute_force():
    rng = np.random.default_rng(5)
    params = BlobParams(coarse_gate_px=40.0)
    trk = BlobTracker(width=640, height=480, params=params, capacity=8)
    for b in range(150):  # dense enough that cells hold several blobs; grows capacity
        trk.seed(blob_id=b, target=1, t_us=int(rng.integers(0, 1000)), x=float(rng.uniform(0, 639)),
                 y=float(rng.uniform(0, 479)), l1=float(rng.uniform(1, 8)), l2=float(rng.uniform(1, 8)),
                 theta=float(rng.uniform(-3, 3)), status=VALID if b % 3 else CANDIDATE)
    s, prm = trk.state, trk.prm
    s.x[:, 2:4] = rng.normal(0, 100, (s.x.shape[0], 2))
    slots = np.zeros(s.x.shape[0], np.int32)
    dist = np.zeros(s.x.shape[0])
    n_total = 0
    for _ in range(3000):
        ex, ey = float(rng.integers(0, 640)), float(rng.integers(0, 480))
        t = int(rng.integers(0, 3000))
        n = gather(s, ex, ey, 1.0, t, prm, slots, dist)
        got = {int(slots[j]): dist[j] for j in range(n)}
        want = _brute(s, prm, params, ex, ey, 1.0, t)
        assert set(got) == set(want)
        for i in want:
            if s.status[i] == VALID:
                assert np.isclose(got[i], want[i])
        n_total += n
    assert n_total > 3000  # the test exercised multi-blob neighbourhoods


def test_decision_rules():
    trk = BlobTracker(width=200, height=200, capacity=4)
    trk.seed(blob_id=1, target=1, t_us=0, x=50.0, y=50.0, l1=3.0, l2=3.0)
    trk.seed(blob_id=2, target=1, t_us=0, x=56.0, y=50.0, l1=3.0, l2=3.0)
    trk.seed(blob_id=3, target=0, t_us=0, x=150.0, y=150.0, l1=3.0, l2=3.0, status=CANDIDATE)
    s, prm = trk.state, trk.prm
    slots = np.zeros(4, np.int32)
    dist = np.zeros(4)

    def decide(x, y):
        n = gather(s, x, y, 1.0, 10, prm, slots, dist)
        r, k = associate(s, prm, slots, dist, n)
        return r, k

    assert decide(53.0, 50.0) == (AMBIGUOUS, 2)  # inside both gates (m = 1 each)
    r, _ = decide(44.0, 50.0)
    assert r == trk.slot_of(1)  # m = 36/9 for blob 1, 144/9 > 13.82 for blob 2
    assert decide(100.0, 100.0) == (UNASSOCIATED, 0)
    r, _ = decide(155.0, 150.0)  # candidate with < 50 updates gates by Euclidean distance < 10 px
    assert r == trk.slot_of(3)
    assert decide(161.0, 150.0)[0] == UNASSOCIATED
    # a valid blob shadows a candidate: valid tier decides first
    trk.seed(blob_id=4, target=1, t_us=0, x=150.0, y=152.0, l1=3.0, l2=3.0)
    assert decide(150.0, 151.0)[0] == trk.slot_of(4)


def test_two_crossing_blobs_keep_identities():
    a = GaussBlob(x0=100, y0=200, vx=400.0, vy=0.0, s1=3.0, s2=3.0, rate=8000, target=1)
    b = GaussBlob(x0=500, y0=220, vx=-400.0, vy=-40.0, s1=3.0, s2=3.0, rate=8000, target=2)
    ev, src = blob_scene([a, b], duration_us=1_000_000, noise_rate=5e4, seed=4)
    trk = BlobTracker(width=1280, height=720)
    trk.seed(blob_id=10, target=1, t_us=0, x=100.0, y=200.0)
    trk.seed(blob_id=20, target=2, t_us=0, x=500.0, y=220.0)
    res = trk.step(ev)
    smp = trk.samples()
    for bid, g in ((10, a), (20, b)):
        m = (smp["blob_id"] == bid) & (smp["t_us"] > 100_000)
        assert m.sum() > 850  # survived the crossing (samples up to the end)
        cx, cy = g.centre(smp["t_us"][m])
        err = np.hypot(smp["x"][m] - cx, smp["y"][m] - cy)
        assert err.max() < 4.0 and err.mean() < 0.6, (bid, err.max(), err.mean())
    # events of each source mostly go to its own blob, never to the other one
    for bid, other, k in ((10, 20, 0), (20, 10, 1)):
        mine = src == k
        assert np.mean(res.assign[mine] == bid) > 0.9
        assert np.mean(res.assign[mine] == other) < 0.01
    # the crossing shows up as ambiguous events around t = 0.5 s
    amb_t = ev.t[res.assign == AMBIGUOUS]
    assert amb_t.size > 0 and abs(np.median(amb_t) - 500_000) < 50_000
