"""The UAV layer: VALID blobs -> UAV tracks with identities, by motion-consistency clustering (MCC,
:mod:`tracker.detector.mcc`) and the weighted, labelled GM-PHD (:mod:`tracker.detector.gmphd`) (seed paper
§Motion-Consistency Clustering and §UAV-level tracking).

At every control step t_b (us), dt = t_b - t_prev s (at least 1e-6):

1. GM-PHD predict over dt (constant velocity, white acceleration ``accel_std`` px/s^2);
2. the MCC inputs of each VALID blob i: p_i = x_i + (t_b - t_pred,i) v_i px (its centre predicted to t_b),
   v_i px/s, eta_i = y_hat_i C_i; the predicted UAV tracks m: the heaviest component of each live label, with
   staleness dt_m = t_b - t_last,m s;
3. MCC: groups of blobs with their track (or none), aggregated z_g = (p, v) and stability omega_g; groups with
   omega_g > tau_omega are measurements;
4. GM-PHD: a birth component (weight ``birth_weight``, covariance diag(``birth_pos_std``^2 x 2,
   ``birth_vel_std``^2 x 2)) at each stable group with no track; update with the stable groups, each of
   fractional weight omega_g; prune / merge; extract (w > ``extract_threshold``);
5. identities: a stable group takes its track's label when that label is extracted, else the label of the
   component it updated most (its owner) when that one is; its blobs take the label as the core's ``target``
   (from then on the events in their supports are labelled with it), the UAV's score is max_i min(1, y_hat_i)
   over its blobs (the UAV identity of a label: step 6); a group whose label is not extracted is counted as
   unconfirmed;
6. re-identification: a label that gets blobs for the first time takes the identity of an earlier UAV when
   (a) that identity's last blobs were seen at t_last before the new label's first group (at t_1, position
   b, so the two were never seen at the same time) and none of those blobs is alive now (the old UAV is
   lost, not merely missing from one step's groups), (b) t_b - t_last <= ``reid_us``, (c) b lies in the gate
   |b - (p + (t_1 - t_last) v)| <= r, r = ``reid_gate_px`` + (t_1 - t_last) (``reid_gate_px_s`` +
   ``reid_gate_speed_frac`` |v|), around the old track's last state (p, v) moved on at constant velocity, and
   (d) |v_new - v| <= ``reid_vel_px_s`` with v_new the new label's velocity now; of several candidates the
   least cost d / r + |v_new - v| / ``reid_vel_px_s`` wins (greedy, ties by label, each identity to one
   label). A still-live old label that is inherited is removed from the mixture. Otherwise the identity is
   the label itself (labels are never reused, so identities never collide);
7. termination: a label with no group for more than ``uav_termination_us`` is removed from the mixture; its
   identity's last state stays re-identifiable for ``reid_us`` after t_last.

``use_mcc=False`` (the paper's ablation, AEMOT's one blob, one object, :meth:`UavLayer.blob_objects`): no MCC,
no GM-PHD; every VALID blob is a UAV of its own whose identity is the blob's id (a blob that is lost and
re-spawned is a new UAV), score min(1, y_hat).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tracker.detector.config import DetectorConfig
from tracker.detector.gmphd import BIRTH, GmPhd
from tracker.detector.mcc import cluster
from tracker.detector.state import DetectorState
from tracker.state import CANDIDATE, VALID, BlobState


@njit(cache=True, nogil=True)
def valid_measurements(status, X, t_pred, y_hat, c_score, t_b):
    """The MCC inputs of the VALID blobs at t_b us, in slot order: (slots int64[N], p[N, 2] px (the centre
    predicted to t_b: p = x + (t_b - t_pred) 1e-6 v), v[N, 2] px/s, eta[N] = y_hat c_score), bit for bit the
    values of the NumPy expressions ``valid = np.flatnonzero(status == VALID)``, ``dtp = (t_b - t_pred[valid]) *
    1e-6``, ``p = X[valid, :2] + dtp[:, None] * X[valid, 2:4]``, ``eta = y_hat[valid] * c_score[valid]``."""
    n = 0
    for i in range(status.shape[0]):
        if status[i] == VALID:
            n += 1
    valid = np.empty(n, np.int64)
    p = np.empty((n, 2))
    v = np.empty((n, 2))
    eta = np.empty(n)
    k = 0
    for i in range(status.shape[0]):
        if status[i] == VALID:
            dtp = (t_b - t_pred[i]) * 1e-6
            p[k, 0] = X[i, 0] + dtp * X[i, 2]
            p[k, 1] = X[i, 1] + dtp * X[i, 3]
            v[k, 0] = X[i, 2]
            v[k, 1] = X[i, 3]
            eta[k] = y_hat[i] * c_score[i]
            valid[k] = i
            k += 1
    return valid, p, v, eta


class UavLayer:
    """The UAV tracks of one run and their identities (the module's steps).

    Attributes (read by the per-event kernel and the reporting):
        blobs: label -> int64 slots of the UAV's blobs at the last step.
        score: label -> the UAV's confidence in [0, 1].
        ids, scores: int32 / float32 arrays of the labels in ``blobs`` (ascending) and their scores.
        unstable_groups, unconfirmed_groups: counts summed over the steps (MCC groups with omega <= tau_omega;
            stable groups whose label the GM-PHD did not extract).
        reidentified: labels that took an earlier UAV's identity (step 6).
    """

    def __init__(self, cfg: DetectorConfig) -> None:
        self.cfg = cfg
        self.phd = GmPhd(
            H=np.eye(4), R=np.diag([cfg.meas_pos_std ** 2] * 2 + [cfg.meas_vel_std ** 2] * 2),
            p_survival=cfg.p_survival, p_detection=cfg.p_detection, clutter_density=cfg.clutter_density,
            prune_threshold=cfg.prune_threshold, merge_threshold=cfg.merge_threshold,
            max_components=cfg.max_components, extract_threshold=cfg.extract_threshold)
        self._birth_P = np.diag([cfg.birth_pos_std ** 2] * 2 + [cfg.birth_vel_std ** 2] * 2)
        self.last: dict[int, int] = {}     # label -> last time a blob group was associated, us
        self.score: dict[int, float] = {}
        self.blobs: dict[int, np.ndarray] = {}
        self.ids = np.zeros(0, np.int32)
        self.scores = np.zeros(0, np.float32)
        self.unstable_groups = 0
        self.unconfirmed_groups = 0
        self.reidentified = 0
        self.ident: dict[int, int] = {}    # label -> UAV identity
        self.first: dict[int, tuple[int, float, float]] = {}  # label -> (t_b us, x px, y px) of its first group
        # identity -> (t_last us, mean, label or -1, slots and blob ids of its blobs at t_last)
        self.final: dict[int, tuple] = {}
        self._t: int | None = None

    def start(self, t_us: int) -> None:
        """Sets the time of the GM-PHD's first prediction interval (the first event), us."""
        self._t = int(t_us)

    def step(self, s: BlobState, ds: DetectorState, t_b: int) -> None:
        """One UAV step at ``t_b`` us: steps 1-6 of the module with ``use_mcc``, else :meth:`blob_objects`."""
        if not self.cfg.use_mcc:
            self.blob_objects(s, ds)
            return
        cfg = self.cfg
        phd = self.phd
        dt_s = max(1e-6, (t_b - self._t) * 1e-6)
        self._t = t_b
        if phd.w.size == 0 and not np.any(s.status == VALID):
            # idle: no component and no measurement, so steps 1-6 change nothing (no group, no birth, no
            # extraction, every blob already without identity); only the time-outs of step 7 remain
            self.blobs = {}
            self._time_outs(t_b)
            return
        phd.predict_cv(dt_s, cfg.accel_std)
        valid, p, v, eta = valid_measurements(s.status, s.x, s.t_pred, ds.y_hat, ds.c_score, np.int64(t_b))
        labels, means = self.tracks()
        labels_l = labels.tolist()
        dt_trk = np.array([(t_b - self.last.get(l, t_b)) * 1e-6 for l in labels_l])
        g = cluster(p, v, eta, means[:, :2], means[:, 2:], dt_trk, cfg)
        stable = np.flatnonzero(g.stable)
        self.unstable_groups += int(g.z.shape[0] - stable.size)
        owner = np.full(g.z.shape[0], -1, np.int64)
        if stable.size:
            new = [k for k in stable if g.group_track[k] < 0]
            if new:
                phd.add(np.full(len(new), cfg.birth_weight), g.z[new],
                        np.broadcast_to(self._birth_P, (len(new), 4, 4)), label=BIRTH)
            owner[stable] = phd.update(g.z[stable], g.omega[stable])
        else:
            phd.update(np.zeros((0, 4)))
        phd.prune_merge()
        ext_labels, _, ext_w = phd.extract()
        live = {int(l): float(w) for l, w in zip(ext_labels, ext_w)}
        # identities of the groups
        s.target[valid] = 0
        ds.uav_of[valid] = 0
        members_of: dict[int, list[int]] = {}
        # (Python lists of the per-group arrays: no NumPy scalars in the loop)
        track_l, owner_l = g.group_track.tolist(), owner.tolist()
        for k in stable.tolist():
            gt = track_l[k]
            lab = labels_l[gt] if gt >= 0 else owner_l[k]
            if lab not in live:
                lab = owner_l[k]
            if lab >= 0 and lab not in self.first:
                self.first[lab] = (t_b, float(g.z[k, 0]), float(g.z[k, 1]))
            if lab not in live:
                self.unconfirmed_groups += 1
                continue
            members_of.setdefault(lab, []).extend(valid[g.blob_group == k].tolist())
            self.last[lab] = t_b
        members_of = {lab: idx for lab, idx in members_of.items() if lab in live}
        self._identify(s, members_of, t_b)
        self.blobs = {}
        for lab, idx in members_of.items():
            uid = self.ident[lab]
            s.target[idx] = uid
            ds.uav_of[idx] = uid
            # the UAV's confidence: the verifier's best y_hat among its blobs (1 with --no-mt); omega, the
            # stability weight, is a clustering quantity, not a probability
            self.score[uid] = float(min(1.0, ds.y_hat[idx].max()))
            self.blobs[uid] = np.asarray(idx, np.int64)
        self._time_outs(t_b)

    def _time_outs(self, t_b: int) -> None:
        """Step 7 at ``t_b`` us: labels without a blob group for ``uav_termination_us`` end, stale re-identification
        records and unconfirmed births are dropped; ``ids`` / ``scores`` are set from :attr:`blobs`."""
        cfg = self.cfg
        for lab in list(self.last):  # termination: no blob group for uav_termination_us
            if t_b - self.last[lab] > cfg.uav_termination_us:
                self._end(lab)
        for uid in [u for u, f in self.final.items() if f[2] < 0 and t_b - f[0] > cfg.reid_us]:
            self.final.pop(uid)
        for lab in [q for q, f in self.first.items() if q not in self.last and t_b - f[0] > cfg.uav_termination_us]:
            self.first.pop(lab)  # births never confirmed
        ids = sorted(self.blobs)
        self.ids = np.asarray(ids, np.int32)
        self.scores = np.asarray([self.score.get(l, 0.0) for l in ids], np.float32)

    def _end(self, lab: int) -> None:
        """Removes label ``lab`` from the mixture; its identity's last state stays re-identifiable."""
        self.phd.remove_label(lab)
        self.last.pop(lab)
        self.first.pop(lab, None)
        uid = self.ident.pop(lab, None)
        if uid is not None:
            self.score.pop(uid, None)
            f = self.final.get(uid)
            if f is not None and f[2] == lab:
                self.final[uid] = (f[0], f[1], -1, f[3], f[4])

    def _identify(self, s: BlobState, members_of: dict[int, list[int]], t_b: int) -> None:
        """Gives every label with blobs this step a UAV identity (the module's re-identification, step 6) and
        records each identity's state (t_last, mean, label) for later re-identification."""
        cfg = self.cfg
        labs = sorted(members_of)
        if not labs:
            return
        lab_arr, means = self.phd.heaviest_per_label(np.asarray(labs, np.int64))
        mean_of = dict(zip(lab_arr.tolist(), means.tolist()))
        new = [lab for lab in labs if lab not in self.ident]
        if new and cfg.reid_us > 0:
            pairs = []
            for lab in new:
                tb, bx, by = self.first.get(lab, (t_b, *mean_of[lab][:2]))
                vn = mean_of[lab][2:]
                for uid, (t_last, m, old_lab, slots, bids) in self.final.items():
                    gap = tb - t_last
                    if gap <= 0 or t_b - t_last > cfg.reid_us:
                        continue  # seen at the same time as the new label (two UAVs), or too long ago
                    if np.any(((s.status[slots] == VALID) | (s.status[slots] == CANDIDATE)) & (s.blob_id[slots] == bids)):
                        continue  # a blob of the old UAV still lives: it is not lost
                    gs = gap * 1e-6
                    speed = float(np.hypot(m[2], m[3]))
                    r = cfg.reid_gate_px + gs * (cfg.reid_gate_px_s + cfg.reid_gate_speed_frac * speed)
                    d = float(np.hypot(bx - (m[0] + gs * m[2]), by - (m[1] + gs * m[3])))
                    dv = float(np.hypot(vn[0] - m[2], vn[1] - m[3]))
                    if d <= r and dv <= cfg.reid_vel_px_s:
                        pairs.append((d / r + dv / cfg.reid_vel_px_s, lab, uid))
            pairs.sort()
            taken: set[int] = set()
            for _, lab, uid in pairs:
                if lab in self.ident or uid in taken:
                    continue
                taken.add(uid)
                old_lab = self.final[uid][2]
                if old_lab >= 0:
                    self._end(old_lab)  # the silent old label's UAV continues as ``lab``
                self.ident[lab] = uid
                self.reidentified += 1
        for lab in labs:
            uid = self.ident.setdefault(lab, lab)
            slots = np.asarray(members_of[lab], np.int64)
            self.final[uid] = (t_b, mean_of[lab], lab, slots, s.blob_id[slots].copy())

    def blob_objects(self, s: BlobState, ds: DetectorState) -> None:
        """``use_mcc=False``: every VALID blob is a UAV of its own (the module's rule)."""
        valid = np.flatnonzero(s.status == VALID)
        lab = s.blob_id[valid].astype(np.int64)
        s.target[valid] = lab
        ds.uav_of[valid] = lab
        self.blobs = {int(l): np.array([i], np.int64) for l, i in zip(lab, valid)}
        self.score = {int(l): float(min(1.0, ds.y_hat[i])) for l, i in zip(lab, valid)}
        ids = sorted(self.blobs)
        self.ids = np.asarray(ids, np.int32)
        self.scores = np.asarray([self.score[l] for l in ids], np.float32)

    def tracks(self) -> tuple[np.ndarray, np.ndarray]:
        """(labels ascending, means[K, 4]) of the live UAV tracks: the heaviest component of each label."""
        live = np.fromiter(self.last, np.int64, len(self.last))
        return self.phd.heaviest_per_label(live)
