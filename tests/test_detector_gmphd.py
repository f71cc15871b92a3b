"""Weighted GM-PHD: one-step posterior against Stone Soup (unit weights), fractional weights, labels."""

from __future__ import annotations

import datetime

import numpy as np
import pytest

from tracker.detector.gmphd import BIRTH, GmPhd, cv_model

H_POS = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])


def _scene():
    m = np.array([[100.0, 50.0, 20.0, -5.0], [300.0, 220.0, -10.0, 0.0], [200.0, 150.0, 0.0, 0.0]])
    P = np.stack([np.diag([25.0, 25.0, 100.0, 100.0]), np.diag([16.0, 36.0, 50.0, 80.0]),
                  np.diag([2500.0, 2500.0, 400.0, 400.0])])
    w = np.array([0.9, 0.6, 0.3])
    Z = np.array([[121.0, 46.0], [288.0, 223.0], [205.0, 140.0], [10.0, 10.0]])
    return w, m, P, Z


def _ours(beta=None, kappa=1e-5, pd=0.9):
    w, m, P, Z = _scene()
    f = GmPhd(H=H_POS, R=np.eye(2) * 4.0, p_survival=1.0, p_detection=pd, clutter_density=kappa)
    f.add(w[:2], m[:2], P[:2], label=np.array([f.new_label(), f.new_label()]))
    f.add(w[2:], m[2:], P[2:], label=BIRTH)
    F, Q = cv_model(1.0, 3.0)
    f.predict(F, Q)
    owner = f.update(Z, beta)
    return f, owner


def _stonesoup(kappa=1e-5, pd=0.9):
    ss = pytest.importorskip("stonesoup")  # noqa: F841
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.hypothesiser.gaussianmixture import GaussianMixtureHypothesiser
    from stonesoup.measures import Mahalanobis
    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.kalman import KalmanPredictor
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import TaggedWeightedGaussianState
    from stonesoup.updater.kalman import KalmanUpdater
    from stonesoup.updater.pointprocess import PHDUpdater

    t0 = datetime.datetime(2025, 1, 1)
    t1 = t0 + datetime.timedelta(seconds=1)
    trans = CombinedLinearGaussianTransitionModel((ConstantVelocity(9.0), ConstantVelocity(9.0)))
    meas = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.eye(2) * 4.0)
    hyp = GaussianMixtureHypothesiser(
        DistanceHypothesiser(KalmanPredictor(trans), KalmanUpdater(meas), Mahalanobis(), missed_distance=1e9),
        order_by_detection=True)
    upd = PHDUpdater(KalmanUpdater(meas), clutter_spatial_density=kappa, prob_detection=pd, prob_survival=1.0)
    w, m, P, Z = _scene()
    perm = [0, 2, 1, 3]  # ours (x, y, vx, vy) -> Stone Soup (x, vx, y, vy)
    comps = [TaggedWeightedGaussianState(m[j][perm].reshape(4, 1), P[j][np.ix_(perm, perm)], weight=w[j],
                                         tag=("birth" if j == 2 else f"t{j}"), timestamp=t0) for j in range(3)]
    dets = {Detection(z.reshape(2, 1), timestamp=t1, measurement_model=meas) for z in Z}
    hyps = hyp.hypothesise(comps, dets, t1, order_by_detection=True)
    out = upd.update(hyps)
    inv = np.argsort(perm)
    return [(float(c.weight), np.asarray(c.state_vector, float).ravel()[inv]) for c in out.components]


def _sorted(pairs):
    return sorted(pairs, key=lambda p: (round(p[1][0], 6), round(p[1][1], 6), round(p[0], 12)))


def test_one_step_posterior_matches_stonesoup():
    f, _ = _ours()
    ours = _sorted(list(zip(f.w, f.m)))
    theirs = _sorted(_stonesoup())
    assert len(ours) == len(theirs)  # 2 missed + 4 x 3 detected (births' missed copies dropped in both)
    for (wa, ma), (wb, mb) in zip(ours, theirs):
        assert wa == pytest.approx(max(wb, 0.0), rel=1e-6, abs=1e-12)
        np.testing.assert_allclose(ma, mb, rtol=1e-9, atol=1e-6)
    # the expected target number matches too
    assert f.n_expected == pytest.approx(sum(w for w, _ in theirs), rel=1e-6)


def test_fractional_measurement_weight_scales_its_contribution():
    f1, _ = _ours()
    beta = np.array([0.5, 1.0, 1.0, 1.0])
    fb, _ = _ours(beta)
    M, J = 4, 3
    det1 = f1.w[2:].reshape(M, J)
    detb = fb.w[2:].reshape(M, J)
    np.testing.assert_allclose(detb[0], 0.5 * det1[0])
    np.testing.assert_allclose(detb[1:], det1[1:])
    np.testing.assert_allclose(fb.w[:2], f1.w[:2])  # missed-detection terms unchanged


def test_labels_follow_parents_births_get_fresh_labels_and_merge_keeps_heaviest():
    f, owner = _ours()
    # measurement 0 and 1 are explained by the two labelled tracks, measurement 2 by the birth
    assert owner[0] == 1 and owner[1] == 2
    assert owner[2] not in (1, 2, BIRTH, -1)
    f.prune_merge()
    labels, means, weights = f.extract()
    assert set(labels.tolist()) >= {1, 2}
    i1 = int(np.flatnonzero(labels == 1)[0])
    np.testing.assert_allclose(means[i1][:2], [121, 46], atol=3.0)
    assert len(set(labels.tolist())) == len(labels)


def test_prune_merge_matches_hand_computation():
    f = GmPhd(H=H_POS, R=np.eye(2), merge_threshold=4.0, prune_threshold=0.01)
    P = np.eye(4)
    f.add([0.6, 0.3, 0.005, 0.4], [[0, 0, 0, 0], [1, 0, 0, 0], [0.5, 0, 0, 0], [10, 0, 0, 0]], [P, P, P, P],
          label=np.array([7, 8, 9, 10]))
    f.prune_merge()
    order = np.argsort(-f.w)
    assert f.w[order].tolist() == pytest.approx([0.9, 0.4])
    assert f.label[order].tolist() == [7, 10]
    mt = (0.6 * 0 + 0.3 * 1) / 0.9
    np.testing.assert_allclose(f.m[order[0]], [mt, 0, 0, 0])
    spread = (0.6 * mt ** 2 + 0.3 * (1 - mt) ** 2) / 0.9
    assert f.P[order[0]][0, 0] == pytest.approx(1.0 + spread)


def test_identity_measurement_shortcut_equals_the_general_update():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 4, 4))
    P = A @ A.transpose(0, 2, 1) + 4.0 * np.eye(4)
    m = rng.uniform(0, 300, (6, 4))
    w = rng.uniform(0.1, 1.0, 6)
    Z = m[:3] + rng.normal(0, 3, (3, 4))
    R = np.diag([16.0, 16.0, 400.0, 400.0])
    fast = GmPhd(H=np.eye(4), R=R, p_detection=0.5)
    general = GmPhd(H=np.eye(4), R=R, p_detection=0.5)
    general._H_identity = False   # the general products by H
    assert fast._H_identity and not GmPhd(H=H_POS, R=R[:2, :2])._H_identity
    for f in (fast, general):
        f.add(w, m, P, label=np.arange(1, 7))
    own_f, own_g = fast.update(Z, np.array([1.0, 0.5, 0.8])), general.update(Z, np.array([1.0, 0.5, 0.8]))
    np.testing.assert_array_equal(own_f, own_g)
    np.testing.assert_array_equal(fast.label, general.label)
    np.testing.assert_allclose(fast.w, general.w, rtol=1e-12)
    np.testing.assert_allclose(fast.m, general.m, rtol=1e-12)
    np.testing.assert_allclose(fast.P, general.P, rtol=1e-12, atol=1e-12)


# -- the Numba kernels against the NumPy code they replace ------------------------------------------------------

def _mixture(rng, n, *, births=0):
    A = rng.normal(size=(n, 4, 4))
    P = A @ A.transpose(0, 2, 1) * np.array([4.0, 4.0, 900.0, 900.0]) + np.diag([4.0, 4.0, 100.0, 100.0])
    m = np.concatenate([rng.uniform(0, 300, (n, 2)), rng.uniform(-200, 200, (n, 2))], 1)
    w = rng.uniform(1e-6, 1.0, n)
    lab = rng.integers(1, 5, n)
    lab[:births] = BIRTH
    return w, m, P, lab


def _update_identity_reference(f: GmPhd, Z, beta):
    """The former NumPy update for H = I (before update_identity_kernel)."""
    M, J = Z.shape[0], f.w.shape[0]
    S = f.P + f.R
    S_inv = np.linalg.inv(S)
    K = f.P @ S_inv
    P_upd = (np.eye(4)[None] - K) @ f.P
    d = Z[:, None, :] - f.m[None, :, :]
    maha = np.einsum("mja,jab,mjb->mj", d, S_inv, d)
    q = np.exp(-0.5 * maha) / np.sqrt((2 * np.pi) ** 4 * np.linalg.det(S))[None, :]
    num = f.p_d * f.w[None, :] * q
    w_det = beta[:, None] * num / (f.kappa + num.sum(axis=1, keepdims=True))
    m_det = f.m[None] + np.einsum("jam,ijm->ija", K, d)
    is_birth = f.label == BIRTH
    lab_det = np.broadcast_to(f.label[None, :], (M, J)).copy()
    owner = np.full(M, -1, np.int64)
    for i in range(M):
        if is_birth.any() and w_det[i, is_birth].sum() > 0:
            lab_det[i, is_birth] = f.new_label()
        if w_det[i].max() > 0:
            owner[i] = lab_det[i, int(np.argmax(w_det[i]))]
    keep = ~is_birth
    return (np.concatenate([f.w[keep] * (1.0 - f.p_d), w_det.ravel()]),
            np.concatenate([f.m[keep], m_det.reshape(-1, 4)]),
            np.concatenate([f.P[keep], np.broadcast_to(P_upd[None], (M, J, 4, 4)).reshape(-1, 4, 4)]),
            np.concatenate([f.label[keep], lab_det.ravel()]), owner)


@pytest.mark.parametrize("seed", range(6))
def test_update_kernel_equals_the_numpy_update_with_births(seed):
    rng = np.random.default_rng(seed)
    w, m, P, lab = _mixture(rng, 7, births=2)
    Z = np.concatenate([m[[0, 3, 5]] + rng.normal(0, 3, (3, 4)), [[5000.0, 5000.0, 0.0, 0.0]]])  # last: far
    beta = np.array([1.0, 0.4, 0.8, 1.0])
    R = np.diag([16.0, 16.0, 250.0 ** 2, 250.0 ** 2])
    fast, ref = (GmPhd(H=np.eye(4), R=R, p_detection=0.3, clutter_density=1e-9) for _ in range(2))
    for f in (fast, ref):
        f.add(w, m, P, label=lab)
        f._next_label = 10
    owner = fast.update(Z, beta)
    rw, rm, rP, rl, rowner = _update_identity_reference(ref, Z, beta)
    np.testing.assert_array_equal(owner, rowner)
    assert owner[-1] == -1 and fast._next_label == ref._next_label > 10
    np.testing.assert_array_equal(fast.label, rl)
    np.testing.assert_allclose(fast.w, rw, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(fast.m, rm, rtol=1e-12)
    np.testing.assert_allclose(fast.P, rP, rtol=1e-11, atol=1e-9)


def test_predict_cv_equals_predict_with_the_cv_matrices():
    rng = np.random.default_rng(1)
    w, m, P, lab = _mixture(rng, 9)
    a, b = (GmPhd(H=np.eye(4), R=np.eye(4), p_survival=0.97) for _ in range(2))
    for f in (a, b):
        f.add(w, m, P, label=lab)
    a.predict_cv(0.005, 300.0)
    b.predict(*cv_model(0.005, 300.0))
    np.testing.assert_allclose(a.w, b.w, rtol=1e-15)
    np.testing.assert_allclose(a.m, b.m, rtol=1e-14)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-13, atol=1e-12)
    empty = GmPhd(H=np.eye(4), R=np.eye(4))
    empty.predict_cv(0.005, 300.0)
    assert empty.w.size == 0


@pytest.mark.parametrize("j_max", [100, 5])
def test_prune_merge_kernel_equals_the_reference(j_max):
    from detector_reference import prune_merge_reference

    rng = np.random.default_rng(2)
    w, m, P, lab = _mixture(rng, 40)
    m[20:] = m[:20] + rng.normal(0, 0.5, (20, 4))  # pairs that merge
    w[::7] = 1e-7                                   # below the prune threshold
    a, b = (GmPhd(H=np.eye(4), R=np.eye(4), max_components=j_max) for _ in range(2))
    for f in (a, b):
        f.add(w, m, P, label=lab)
    a.prune_merge()
    prune_merge_reference(b)
    assert a.w.size == b.w.size <= j_max and a.w.size < 40
    np.testing.assert_array_equal(a.label, b.label)
    np.testing.assert_allclose(a.w, b.w, rtol=1e-14)
    np.testing.assert_allclose(a.m, b.m, rtol=1e-13)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-12, atol=1e-10)


def test_extract_and_heaviest_per_label_equal_the_python_versions():
    f = GmPhd(H=np.eye(4), R=np.eye(4), extract_threshold=0.5)
    w = np.array([0.9, 0.7, 0.9, 0.3, 0.95, 0.6, 0.8])
    lab = np.array([3, 3, 5, BIRTH, 5, 3, BIRTH])
    m = np.arange(28.0).reshape(7, 4)
    f.add(w, m, np.broadcast_to(np.eye(4), (7, 4, 4)), label=lab)
    f._next_label = 20
    # the former Python extraction
    sel = np.flatnonzero((w > 0.5) & (lab != BIRTH))
    sel = sel[np.argsort(-w[sel], kind="stable")]
    ref_lab, seen, nxt = lab.copy(), set(), 20
    for j in sel:
        if int(ref_lab[j]) in seen:
            ref_lab[j], nxt = nxt, nxt + 1
        seen.add(int(ref_lab[j]))
    labels, means, weights = f.extract()
    # heaviest first: 0.95 (5), 0.9 (3), 0.9 (5 again: fresh), 0.7 (3 again), 0.6 (3 again); births excluded
    assert labels.tolist() == ref_lab[sel].tolist() == [5, 3, 20, 21, 22]
    np.testing.assert_array_equal(means, m[sel])
    np.testing.assert_array_equal(weights, w[sel])
    assert f._next_label == nxt and np.array_equal(f.label, ref_lab)
    # UavLayer.tracks: the heaviest component of each live label, labels ascending
    f.label[:] = [3, 3, 5, BIRTH, 5, 3, 9]
    labels, means = f.heaviest_per_label(np.array([9, 3, 7], np.int64))
    assert labels.tolist() == [3, 9]
    np.testing.assert_array_equal(means, m[[0, 6]])
    labels, means = f.heaviest_per_label(np.zeros(0, np.int64))
    assert labels.size == 0 and means.shape == (0, 4)
