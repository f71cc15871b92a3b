"""Detection metrics (IoU, Acc, Pd, Fa) against hand-computed cases and an independent numpy/cv2 reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dataset.errors import EsuavError
from eval.detection import DetectionCounts, count_arrays

W, H = 16, 12


def reference(x, y, t, gl, gt, pos, *, width, height, bin_us, min_fraction=1e-4, official=False):
    """Straightforward per-bin loop with cv2.connectedComponents (the definition, no streaming)."""
    x, y, t = x.astype(np.int64), y.astype(np.int64), t.astype(np.int64)
    if official:
        b = t // bin_us
        n_loop = (t.max() - t.min()) // bin_us + 1
        valid = (t > 0) & (t % bin_us != 0) & (b < n_loop)
    else:
        b = (t - t[0]) // bin_us
        valid = np.ones(t.shape, bool)
    obj = det = comps = comps_o = 0
    for k in np.unique(b[valid]):
        m = valid & (b == k)
        for tid in np.unique(gt[m]):
            if tid == 0:
                continue
            sel = m & (gt == tid)
            obj += 1
            det += int(pos[sel].sum() / sel.sum() >= min_fraction)
        fp = np.flatnonzero(m & (gl == 0) & pos)
        mask = np.zeros((height, width), np.uint8)
        mask[y[fp], x[fp]] = 1
        comps += cv2.connectedComponents(mask, connectivity=8)[0] - 1
        hits = np.zeros((height, width), np.int64)
        for i in fp:
            hits[y[i], x[i]] += 1
            mask_o = (hits % 256).astype(np.uint8)  # the official uint8 mask wraps at 256
            comps_o += cv2.connectedComponents(mask_o, connectivity=8)[0] - 1
    g, p = gl != 0, pos
    tp, fp_n, fn = int((g & p).sum()), int((~g & p).sum()), int((g & ~p).sum())
    n_bins = (t[-1] - t[0]) // bin_us + 1
    frames = (t.max() - t.min()) // bin_us
    return dict(pd=det / obj if obj else np.nan, acc=tp / (tp + fn) if tp + fn else np.nan,
                iou=tp / (tp + fp_n + fn), fa_evuav=comps / (n_bins * width * height),
                fa_evuav_official=comps_o / (frames * width * height) if frames else np.nan,
                fa_event_rate=fp_n / int((~g).sum()), obj=obj, det=det, comps=comps, comps_o=comps_o)


def test_hand_computed_tiny_case():
    # two 10 us bins; target 1 in both, target 2 only in bin 0
    #  i   t  x  y  label target pred
    rows = [
        (0, 0, 0, 1, 1, 1),  # bin 0, target 1 hit
        (1, 1, 0, 1, 1, 0),  # bin 0, target 1 miss
        (2, 5, 5, 1, 2, 0),  # bin 0, target 2 miss  -> (2, bin0) not detected
        (3, 8, 8, 0, 0, 1),  # bin 0, FP at (8, 8)
        (4, 9, 9, 0, 0, 1),  # bin 0, FP at (9, 9): 8-connected to (8, 8) -> 1 component
        (5, 12, 2, 0, 0, 1),  # bin 0, FP at (12, 2): a second component
        (12, 3, 3, 1, 1, 0),  # bin 1, target 1 miss -> (1, bin1) not detected
        (13, 0, 11, 0, 0, 1),  # bin 1, FP -> 1 component
        (14, 4, 4, 0, 0, 0),  # bin 1, TN
        (19, 15, 0, 0, 0, 0),  # bin 1, TN
    ]
    t, x, y, gl, gt, pr = (np.array(c) for c in zip(*rows))
    c = count_arrays(x.astype(np.uint16), y.astype(np.uint16), t.astype(np.int64), gl, gt, pr.astype(np.uint8),
                     width=W, height=H, bin_us=10)
    m = c.metrics()
    # TP 1, FN 3, FP 4, TN 2
    assert (c.tp, c.fn, c.fp, c.tn) == (1, 3, 4, 2)
    assert m["iou"] == pytest.approx(1 / 8)
    assert m["acc"] == pytest.approx(1 / 4)
    assert (c.objects, c.detected) == (3, 1)
    assert m["pd"] == pytest.approx(1 / 3)
    # bins: (19 - 0) // 10 + 1 = 2; components 2 + 1 = 3
    assert c.components == 3 and c.bins == 2
    assert m["fa"] == m["fa_evuav"] == pytest.approx(3 / (2 * W * H))
    # official: after each FP event of bin 0 the running counts are 1, 1, 2 (sum 4); bin 1: 1. frames = 19 // 10 = 1
    # and its strict edges drop t = 0 (first event: target 1's hit), so (1, bin0) is missed there too.
    assert c.components_official == 5 and c.frames_official == 1
    assert m["fa_evuav_official"] == pytest.approx(5 / (1 * W * H))
    assert m["fa_event_rate"] == pytest.approx(4 / 6)


def test_official_bins_quirks():
    t = np.array([0, 10, 15, 20, 25, 34], np.int64)  # bin_us 10: t = 0, 10, 20 are on edges
    x = np.arange(6, dtype=np.uint16)
    y = np.zeros(6, np.uint16)
    gl = np.array([1, 1, 1, 1, 0, 0], np.uint8)
    gt = np.array([1, 1, 1, 1, 0, 0], np.int32)
    pr = np.array([1, 1, 0, 1, 1, 1], np.uint8)
    off = count_arrays(x, y, t, gl, gt, pr, width=W, height=H, bin_us=10, bins="evuav-official")
    # loop bins 0..(34-0)//10 = 0..3: (0,10) empty, (10,20): t=15 miss, (20,30): t=25 FP, (30,40): t=34 FP
    assert (off.objects, off.detected) == (1, 0)
    assert off.components == 2 and off.frames_official == 3
    ours = count_arrays(x, y, t, gl, gt, pr, width=W, height=H, bin_us=10)
    # half-open from t=0: [0,10): hit, [10,20): hit+miss, [20,30): hit, FP(4,0); [30,40): FP(5,0)
    assert (ours.objects, ours.detected) == (3, 3)
    assert ours.components == 2 and ours.bins == 4
    assert (ours.tp, ours.fp) == (off.tp, off.fp) == (3, 2)  # IoU/Acc use every event either way


def _random_case(rng, n, *, width=W, height=H, t_span=200, n_targets=3, p_fp=0.3):
    t = np.sort(rng.integers(1, t_span, n)).astype(np.int64)
    x = rng.integers(0, width, n).astype(np.uint16)
    y = rng.integers(0, height, n).astype(np.uint16)
    gt = np.where(rng.random(n) < 0.3, rng.integers(1, n_targets + 1, n), 0).astype(np.int32)
    gl = (gt > 0).astype(np.uint8)
    gl[(gt == 0) & (rng.random(n) < 0.05)] = 1  # UAV events without an identity
    score = np.where(gl == 1, rng.random(n), rng.random(n) * (0.9 + p_fp * 0.1 / 0.3)).astype(np.float32)
    return x, y, t, gl, gt, score


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("official", [False, True])
def test_random_against_reference(seed, official):
    rng = np.random.default_rng(seed)
    x, y, t, gl, gt, score = _random_case(rng, 400)
    ref = reference(x, y, t, gl, gt, score >= 0.9, width=W, height=H, bin_us=20, official=official)
    c = count_arrays(x, y, t, gl, gt, score, width=W, height=H, bin_us=20,
                     bins="evuav-official" if official else "esuav", chunk_size=37)
    assert (c.objects, c.detected) == (ref["obj"], ref["det"])
    assert c.components == ref["comps"]
    assert c.components_official == ref["comps_o"]
    m = c.metrics()
    for k in ("pd", "acc", "iou", "fa_event_rate"):
        assert m[k] == pytest.approx(ref[k])
    if not official:
        assert m["fa_evuav"] == pytest.approx(ref["fa_evuav"])
        assert m["fa_evuav_official"] == pytest.approx(ref["fa_evuav_official"])


def test_uint8_wrap_of_the_official_mask():
    # 300 FP events on pixel (0, 0), then one at (2, 0) and one at (1, 0), all in one bin
    n = 302
    x = np.zeros(n, np.uint16)
    x[-1] = 1
    x[-2] = 2
    y = np.zeros(n, np.uint16)
    t = np.arange(1, n + 1, dtype=np.int64)
    gl = np.zeros(n, np.uint8)
    gt = np.zeros(n, np.int32)
    pr = np.ones(n, np.uint8)
    c = count_arrays(x, y, t, gl, gt, pr, width=4, height=1, bin_us=10_000)
    ref = reference(x, y, t, gl, gt, pr.astype(bool), width=4, height=1, bin_us=10_000)
    # pixel 0: one component after each of its 300 events except the 256th (its uint8 count is 0 then): 299;
    # then (2, 0) is a second component (2), and (1, 0) joins them (1)
    assert c.components_official == ref["comps_o"] == 299 + 2 + 1
    assert c.components == 1  # (0,0), (1,0), (2,0) are one 8-connected component


def test_chunking_and_many_targets_per_bin():
    rng = np.random.default_rng(5)
    n = 3000
    x, y, t, gl, gt, score = _random_case(rng, n, width=40, height=30, t_span=100, n_targets=60)
    ref = reference(x, y, t, gl, gt, score >= 0.9, width=40, height=30, bin_us=25)
    for chunk in (1, 7, 1000, 5000):
        c = count_arrays(x, y, t, gl, gt, score, width=40, height=30, bin_us=25, chunk_size=chunk)
        assert (c.objects, c.detected, c.components) == (ref["obj"], ref["det"], ref["comps"])


def test_perfect_empty_and_all_positive():
    rng = np.random.default_rng(3)
    x, y, t, gl, gt, _ = _random_case(rng, 500)
    perfect = count_arrays(x, y, t, gl, gt, gl.astype(np.float32), width=W, height=H, bin_us=20).metrics()
    assert perfect["pd"] == perfect["acc"] == perfect["iou"] == 1.0
    assert perfect["fa"] == perfect["fa_evuav_official"] == perfect["fa_event_rate"] == 0.0
    empty = count_arrays(x, y, t, gl, gt, np.zeros_like(gl), width=W, height=H, bin_us=20).metrics()
    assert empty["pd"] == empty["acc"] == empty["iou"] == empty["fa"] == 0.0
    allpos = count_arrays(x, y, t, gl, gt, np.ones_like(gl), width=W, height=H, bin_us=20)
    m = allpos.metrics()
    assert m["pd"] == m["acc"] == 1.0
    assert m["iou"] == pytest.approx(gl.sum() / gl.size)
    assert m["fa_event_rate"] == 1.0
    ref = reference(x, y, t, gl, gt, np.ones(gl.size, bool), width=W, height=H, bin_us=20)
    assert m["fa"] == pytest.approx(ref["fa_evuav"]) and m["fa"] > 0


def test_threshold_in_the_scores_precision():
    # float32(0.9) < 0.9 in float64, but EV-UAV's torch code compares in float32: positive
    s = np.array([np.float32(0.9), np.nextafter(np.float32(0.9), np.float32(0))], np.float32)
    z = np.zeros(2, np.uint16)
    c = count_arrays(z, z, np.array([1, 2]), np.ones(2), np.ones(2), s, width=W, height=H)
    assert (c.tp, c.fn) == (1, 1)


def test_pooling_adds_counts():
    rng = np.random.default_rng(4)
    a = _random_case(rng, 300)
    b = _random_case(rng, 200)
    ca = count_arrays(*a, width=W, height=H, bin_us=20)
    cb = count_arrays(*b, width=W, height=H, bin_us=20)
    pooled = (ca + cb).metrics()
    assert pooled["pd"] == pytest.approx((ca.detected + cb.detected) / (ca.objects + cb.objects))
    assert pooled["fa"] == pytest.approx((ca.components + cb.components) / ((ca.bins + cb.bins) * W * H))
    assert isinstance(ca + cb, DetectionCounts) and (ca + cb).sequences == 2


def test_bad_input():
    t = np.array([5, 3], np.int64)
    z = np.zeros(2, np.uint16)
    with pytest.raises(EsuavError, match="decrease"):
        count_arrays(z, z, t, np.zeros(2), np.zeros(2), np.zeros(2, np.uint8), width=W, height=H)
    with pytest.raises(EsuavError, match="disagree"):
        count_arrays(z, z, np.array([1, 2]), np.zeros(2), np.ones(2), np.zeros(2, np.uint8), width=W, height=H)
    with pytest.raises(EsuavError, match="empty"):
        count_arrays(z[:0], z[:0], t[:0], [], [], np.zeros(0, np.uint8), width=W, height=H)
    with pytest.raises(EsuavError, match="outside"):
        count_arrays(np.array([W], np.uint16), z[:1], t[:1], [0], [0], np.zeros(1, np.uint8), width=W, height=H)
