"""Training data and training of the verifier (``esuav train-verifier LABELLED.h5 ... --out WEIGHTS``).

Patch extraction uses the detector itself, so training patches are rendered exactly as at inference: the
detector runs on the labelled recording with the verifier switched off (``use_mt=False``, every MCE candidate
kept), and each time a blob has taken ``verify_min_events`` new events its 128x128 patch is rendered. A patch is
a UAV sample (y = 1) when the blob centre lies inside a ground-truth box of a target (grown by ``box_margin``
px); it is a non-UAV sample (y = 0) when it is at least ``neg_margin`` px away from every box; patches in
between are ambiguous and not used (``neg_ratio`` > 1 keeps up to that many non-UAV patches per UAV patch, so
the verifier sees more of the clutter it must reject). The direction label phi is the direction of the target's
ground-truth motion at that time (centre difference over +-``dir_window_us``).

Ground truth per target and millisecond comes from the file's ``/tracks/gt_drones`` table when it has one (the
synthetic scenes), otherwise from the labelled events themselves (:func:`gt_from_labels`: centroid and extent of
each target's events in ``bin_us`` bins). Classes are balanced by subsampling the larger one (``neg_ratio`` 1).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from dataset.errors import EsuavError
from dataset.eventfile import EventFile
from tracker.detector.config import DetectorConfig
from tracker.detector.verifier_forward import save_arrays
from tracker.detector.verifier_net import VerifierNet, export_arrays, save_weights, verifier_loss

GT_COLUMNS = ("t_us", "target", "cx", "cy", "x0", "y0", "x1", "y1")


def gt_from_labels(t: np.ndarray, x: np.ndarray, y: np.ndarray, target: np.ndarray, *,
                   bin_us: int = 5000) -> dict[str, np.ndarray]:
    """A per-target table (t_us = bin centre, centroid cx, cy, extent x0..y1, px) from labelled events."""
    keep = target > 0
    t, x, y, target = t[keep], x[keep].astype(np.float64), y[keep].astype(np.float64), target[keep]
    out = {k: [] for k in GT_COLUMNS}
    if t.size == 0:
        return {k: np.zeros(0) for k in GT_COLUMNS}
    b = (t // bin_us).astype(np.int64)
    key = b * 100_000 + target.astype(np.int64)
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    ends = np.r_[starts[1:], key_s.size]
    for s0, s1 in zip(starts, ends):
        idx = order[s0:s1]
        if idx.size < 3:
            continue
        out["t_us"].append(int(b[idx[0]]) * bin_us + bin_us // 2)
        out["target"].append(int(target[idx[0]]))
        out["cx"].append(x[idx].mean()); out["cy"].append(y[idx].mean())
        out["x0"].append(np.percentile(x[idx], 2)); out["x1"].append(np.percentile(x[idx], 98))
        out["y0"].append(np.percentile(y[idx], 2)); out["y1"].append(np.percentile(y[idx], 98))
    return {k: np.asarray(v) for k, v in out.items()}


class _GtLookup:
    """Boxes and motion direction of each target at a time, from a per-target table."""

    def __init__(self, gt: dict[str, np.ndarray], dir_window_us: int) -> None:
        self.by_target = {}
        for k in np.unique(gt["target"]).astype(int):
            m = gt["target"] == k
            o = np.argsort(gt["t_us"][m])
            self.by_target[k] = {c: np.asarray(gt[c])[m][o] for c in GT_COLUMNS}
        self.win = dir_window_us

    def at(self, t_us: int):
        """[(target, x0, y0, x1, y1, phi or nan)] of targets present within 5 ms of t_us."""
        out = []
        for k, g in self.by_target.items():
            ts = g["t_us"]
            j = int(np.searchsorted(ts, t_us))
            cand = [i for i in (j - 1, j) if 0 <= i < ts.size]
            if not cand:
                continue
            i = min(cand, key=lambda i: abs(int(ts[i]) - t_us))
            if abs(int(ts[i]) - t_us) > 5000:
                continue
            a = int(np.searchsorted(ts, t_us - self.win))
            b = min(int(np.searchsorted(ts, t_us + self.win)), ts.size - 1)
            phi = np.nan
            if b > a and ts[b] > ts[a]:
                dx, dy = g["cx"][b] - g["cx"][a], g["cy"][b] - g["cy"][a]
                if np.hypot(dx, dy) > 1.0:
                    phi = float(np.arctan2(dy, dx))
            out.append((k, g["x0"][i], g["y0"][i], g["x1"][i], g["y1"][i], phi))
        return out


#: The detector's configuration for collecting training patches: the defaults with the seed paper's C_k trigger
#: alone. Patches collected with the compactness trigger (tracker.detector.mce) trained a verifier that accepted
#: far more clutter on the validation scenes (docs/detector.md "The compactness trigger"), so the shipped weights
#: are trained on the C_k rule's candidates and the detector runs them with the compactness trigger.
COLLECT_CHANGES = {"compact_tau": 0.0, "compact_gate": 0.0}


def collect_patches(events_iter, width: int, height: int, gt: dict[str, np.ndarray], *,
                    config: DetectorConfig | None = None, box_margin: float = 4.0, neg_margin: float = 20.0,
                    dir_window_us: int = 20_000, max_per_class: int = 3000, seed: int = 0, neg_ratio: float = 1.0):
    """Runs the detector (verifier off; ``config`` or the defaults with :data:`COLLECT_CHANGES`) over
    ``events_iter`` and returns (patches float16[N,128,128], y, phi):
    every UAV patch kept up to the balance and ``neg_ratio`` times as many non-UAV ones (reservoirs of at most
    ``max_per_class`` UAV and ``neg_ratio * max_per_class`` non-UAV patches)."""
    from tracker.detector.pipeline import Detector

    cfg = (config or DetectorConfig(**COLLECT_CHANGES)).replace(use_mt=False, use_mcc=True)
    det = Detector(width=width, height=height, config=cfg)
    look = _GtLookup(gt, dir_window_us)
    rng = np.random.default_rng(seed)
    pos, neg = [], []
    n_pos = n_neg = 0
    neg_cap = int(round(max_per_class * max(neg_ratio, 1.0)))

    def hook(t_b, slots, cx, cy, patches):
        nonlocal n_pos, n_neg
        boxes = look.at(int(t_b))
        for k in range(slots.size):
            best_in, best_d, phi = False, np.inf, np.nan
            for (_, x0, y0, x1, y1, ph) in boxes:
                dx = max(x0 - cx[k], 0.0, cx[k] - x1)
                dy = max(y0 - cy[k], 0.0, cy[k] - y1)
                d = float(np.hypot(dx, dy))
                if d < best_d:
                    best_d, phi = d, ph
            if best_d <= box_margin and np.isfinite(phi):
                n_pos += 1
                _reservoir(pos, n_pos, (patches[k].astype(np.float16), 1.0, phi), max_per_class, rng)
            elif best_d >= neg_margin:
                n_neg += 1
                _reservoir(neg, n_neg, (patches[k].astype(np.float16), 0.0, 0.0), neg_cap, rng)

    det.patch_hook = hook
    for chunk in events_iter:
        det.process(chunk)
    m = min(len(pos), len(neg))
    if m == 0:
        raise EsuavError(f"no balanced training patches ({len(pos)} UAV, {len(neg)} non-UAV)")
    m_neg = min(len(neg), int(round(neg_ratio * m)))
    sel = [pos[i] for i in rng.permutation(len(pos))[:m]] + [neg[i] for i in rng.permutation(len(neg))[:m_neg]]
    return (np.stack([s[0] for s in sel]), np.array([s[1] for s in sel], np.float32),
            np.array([s[2] for s in sel], np.float32))


def _reservoir(buf, n_seen, item, cap, rng):
    if len(buf) < cap:
        buf.append(item)
    else:
        j = int(rng.integers(0, n_seen))
        if j < cap:
            buf[j] = item


def patches_from_file(path: str | os.PathLike, **kw):
    """:func:`collect_patches` on a labelled event file (``labels/target`` or a ``gt_drones`` table)."""
    ef = EventFile(path)
    try:
        tables = ef.tables
        if "gt_drones" in tables:
            gt = {k: np.asarray(tables["gt_drones"][k]) for k in GT_COLUMNS}
        elif "target" in ef.label_names:
            ev = ef.read()
            gt = gt_from_labels(ev.t, ev.x, ev.y, ef.read_labels("target"))
        else:
            raise EsuavError("labelled file needs labels/target or a /tracks/gt_drones table", path=path)
        return collect_patches(ef.chunks(), ef.info.width, ef.info.height, gt, **kw)
    finally:
        ef.close()


def augment(p: np.ndarray, phi: np.ndarray, rng: np.random.Generator, *, scale: tuple[float, float] = (1.0, 1.0),
            polarity: bool = False):
    """Random flips and 90-degree rotations, with the direction label transformed alike (image rows = +y).

    ``scale`` (lo, hi): each patch is also zoomed about its centre by a factor drawn log-uniformly from
    [lo, hi] (:func:`zoom_patches`; a drone of another size, and a trail of another length, i.e. another speed);
    the direction is unchanged. ``polarity``: each patch's sign is flipped with probability 1/2 (a drone darker
    instead of brighter than its background swaps ON and OFF events); the direction is unchanged."""
    k = int(rng.integers(0, 4))
    p = np.rot90(p, k, axes=(-2, -1))  # rot90 counter-clockwise in (row, col) = rotation by -90 deg in (x, y)
    phi = phi - k * np.pi / 2
    if rng.random() < 0.5:
        p = p[..., ::-1]
        phi = np.pi - phi
    p = np.ascontiguousarray(p)
    lo, hi = scale
    if p.ndim == 3 and hi > lo > 0:
        p = zoom_patches(p, np.exp(rng.uniform(np.log(lo), np.log(hi), p.shape[0])))
    if polarity and p.ndim == 3:
        p = p * np.where(rng.random(p.shape[0]) < 0.5, -1.0, 1.0).astype(p.dtype)[:, None, None]
    return p, phi


def zoom_patches(p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Patches float[B, N, N] zoomed about the centre (N / 2, N / 2) by s[b] (> 1 enlarges), renormalised to
    max |I| = 1 as rendered patches are.

    An event patch is sparse, so a zoom moves pixels rather than resampling an image: each non-zero pixel at
    offset d from the centre goes to round(s d), keeping the value of largest magnitude where several land
    (s < 1); for s > 1 each output pixel takes the input pixel at round(d / s) (nearest neighbour), so the
    drone's blobs grow instead of breaking up. Pixels moved outside the patch are dropped."""
    b, n, _ = p.shape
    c = n / 2.0
    out = np.zeros_like(p)
    grid = np.arange(n, dtype=np.float64) - c + 0.5
    for i in range(b):
        si = float(s[i])
        if si >= 1.0:
            src = np.clip(np.floor(grid / si + c).astype(np.int64), 0, n - 1)
            out[i] = p[i][np.ix_(src, src)]
        else:
            r, q = np.nonzero(p[i])
            if r.size == 0:
                continue
            v = p[i][r, q]
            r2 = np.floor((r - c + 0.5) * si + c).astype(np.int64)
            q2 = np.floor((q - c + 0.5) * si + c).astype(np.int64)
            order = np.argsort(np.abs(v), kind="stable")  # the largest magnitude is written last
            out[i][r2[order], q2[order]] = v[order]
        m = np.abs(out[i]).max()
        if m > 0:
            out[i] /= m
    return out


def train_verifier(patches: np.ndarray, y: np.ndarray, phi: np.ndarray, *, epochs: int = 8, lr: float = 5e-4,
                   batch: int = 64, lambda_dir: float = 1.0, seed: int = 0, width: int = 8,
                   scale_aug: tuple[float, float] = (1.0, 1.0), polarity_aug: bool = False,
                   teacher: list[VerifierNet] | None = None, log=print) -> VerifierNet:
    """Adam on the paper's loss (lr 5e-4 as in the paper); returns the trained network (eval mode).
    ``scale_aug`` and ``polarity_aug``: the zoom range and the sign flip of :func:`augment`. ``teacher``:
    networks whose mean logit, on each augmented batch, gives the BCE's targets, sigmoid(mean logit), instead of
    the labels (distillation of an ensemble into one network; Hinton et al., 2015)."""
    if teacher is not None:
        for t in teacher:
            t.eval()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = VerifierNet(width=width)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    n = patches.shape[0]
    for ep in range(epochs):
        net.train()
        order = rng.permutation(n)
        tot, acc = 0.0, 0
        for s in range(0, n, batch):
            idx = order[s:s + batch]
            pb, phb = augment(patches[idx].astype(np.float32), phi[idx].astype(np.float64), rng,
                              scale=scale_aug, polarity=polarity_aug)
            xb = torch.from_numpy(pb)[:, None]
            yb = torch.from_numpy(y[idx])
            out = net(xb)
            soft = None
            if teacher is not None:
                with torch.no_grad():
                    soft = torch.sigmoid(torch.stack([t(xb)[:, 0] for t in teacher]).mean(0))
            loss = verifier_loss(out, yb, torch.from_numpy(phb.astype(np.float32)), lambda_dir=lambda_dir,
                                 soft=soft)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * idx.size
            acc += int(((out[:, 0] > 0).float() == yb).sum())
        log(f"epoch {ep + 1}/{epochs}: loss {tot / n:.4f}, train accuracy {acc / n:.3f}")
    net.eval()
    return net


def train_from_files(paths: list[str], out: str | os.PathLike, *, epochs: int = 8, max_per_class: int = 3000,
                     seed: int = 0, neg_ratio: float = 1.0, members: int = 1, teacher: str | None = None,
                     patch_sets: int = 1, collect_changes: dict | None = None, log=print, **kw) -> dict:
    """Collects patches from every file, trains, and writes the weights twice: ``OUT.pt`` (the torch network,
    for more training and the FLOP count) and ``OUT.npz`` (its folded arrays, which the detector loads without
    torch); ``out`` may name either. ``members`` > 1 trains an ensemble: member k collects and trains exactly as
    a single run with seed ``seed + k`` does, and both files hold every member (the verifier's output is their
    mean logits). ``patch_sets`` > 1: each network trains on the union of that many patch sets, set j collected
    as with seed ``seed + k + j``. ``teacher``: a ``.pt`` verifier (one or several networks) whose mean
    probabilities are the training targets (:func:`train_verifier`). ``collect_changes``: ``DetectorConfig``
    fields for the patch collection, over :data:`COLLECT_CHANGES`. Returns the metadata stored with them (plus
    the two paths)."""
    out = Path(out)
    if out.suffix not in (".pt", ".npz"):
        raise EsuavError("verifier weights must be written as OUT.pt or OUT.npz", path=out)
    teachers = None
    if teacher is not None:
        from tracker.detector.verifier_net import load_weight_members

        teachers, _ = load_weight_members(teacher)
    collect = {**COLLECT_CHANGES, **(collect_changes or {})}
    try:
        collect_cfg = DetectorConfig(**collect)
    except TypeError as e:
        raise EsuavError(f"patch collection: {e}") from None

    def patch_set(r: int) -> list[tuple]:
        """The patches a single run with seed ``r`` collects, per file."""
        out = []
        for i, path in enumerate(paths):
            p, y, ph = patches_from_file(path, config=collect_cfg, max_per_class=max_per_class, seed=r + i,
                                         neg_ratio=neg_ratio)
            log(f"{path}: {int(y.sum())} UAV + {int((1 - y).sum())} non-UAV patches")
            out.append((p, y, ph))
        return out

    sets: dict[int, list[tuple]] = {}   # collected once: member k uses the sets of seeds s .. s + patch_sets - 1
    nets, n_patches = [], []
    for k in range(int(members)):
        s = seed + k
        parts = []
        for r in range(s, s + int(patch_sets)):
            if r not in sets:
                sets[r] = patch_set(r)
            parts += sets[r]
        sets.pop(s)                      # no later member starts below s + 1
        P, Y, PH = (np.concatenate([q[c] for q in parts]) for c in range(3))
        del parts
        if members > 1:
            log(f"member {k + 1}/{members} (seed {s})")
        nets.append(train_verifier(P, Y, PH, epochs=epochs, seed=s, teacher=teachers, log=log, **kw))
        n_patches.append(int(P.shape[0]))
    meta = {"files": [Path(p).name for p in paths], "n_patches": n_patches[0], "epochs": int(epochs),
            "seed": int(seed), "neg_ratio": float(neg_ratio),
            "scale_aug": [float(v) for v in kw.get("scale_aug", (1.0, 1.0))],
            "polarity_aug": bool(kw.get("polarity_aug", False)), "width": int(kw.get("width", 8))}
    if collect_changes:
        meta.update(collect_changes=dict(collect))
    if teacher is not None:
        meta.update(teacher=Path(teacher).name, teacher_members=len(teachers))
    if patch_sets > 1:
        meta.update(patch_sets=int(patch_sets))
    if members > 1:
        meta.update(members=int(members), member_seeds=[seed + k for k in range(int(members))],
                    member_patches=n_patches)
    pt, npz = out.with_suffix(".pt"), out.with_suffix(".npz")
    save_weights(nets, pt, **meta)
    save_arrays([export_arrays(n.eval()) for n in nets], npz, **meta)
    return {**meta, "pt": str(pt), "npz": str(npz)}
