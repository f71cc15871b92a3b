"""The review queue of an annotation: :mod:`tracker.review` on the model's propagation, plus what the person
decided about each problem (reviewed / dismissed, stored in the project's ``extra.review``).

Plain Python, no viser. ``esuav review PROJECT.json`` and the annotator's queue both call :func:`queue`, so they
list the same problems. A decision is matched to a recomputed problem by reason and UAV within
``MATCH_US`` (a propagation after an edit may move a problem by a few milliseconds).
"""

from __future__ import annotations

import numpy as np

from tracker.review import BIN_US, Problem, ReviewInput, ReviewParams, review

MATCH_US = 100_000
DECISIONS = ("reviewed", "dismissed")


def bin_edges(src, t0: int, bin_us: int, n_bins: int) -> np.ndarray:
    """Index of the first event of each bin ``[t0 + k bin_us, ...)`` (``n_bins + 1`` entries, the last
    ``n_events``): from the file's millisecond index in memory when it has one (bins of whole milliseconds), else
    one time look-up per bin."""
    occ = src.file.ms_counts() if hasattr(src.file, "ms_counts") and t0 % 1000 == 0 and bin_us % 1000 == 0 \
        else None
    if occ is None:
        return np.array([src.index_range(t0 + k * bin_us, t0 + k * bin_us)[0] for k in range(n_bins)]
                        + [src.n_events], np.int64)
    start_us, per_ms = occ
    first = np.concatenate([[0], np.cumsum(per_ms, dtype=np.int64)])  # first event of each occupied ms, then n
    at = np.searchsorted(start_us, t0 + bin_us * np.arange(n_bins, dtype=np.int64), side="left")
    return np.append(first[at], np.int64(src.n_events)).astype(np.int64)


def review_input(ann, *, bin_us: int = BIN_US) -> ReviewInput:
    """What :func:`tracker.review.review` reads, from an :class:`annotator.model.Annotation`'s propagation."""
    src = ann.source
    with ann.lock:
        trackers = list(ann.spec.trackers)
        fwd, bwd = ann.forward.all_blocks(), ann.backward.all_blocks()
        done = [r for r in (ann.forward.valid_t_range, ann.backward.valid_t_range) if r is not None]
    parts = [b.samples for b in fwd + bwd if b.samples and b.samples["t_us"].size]
    cols = ("blob_id", "t_us", "x", "y", "vx", "vy", "l1", "l2")
    if parts:
        tracks = {c: np.concatenate([p[c] for p in parts]) for c in cols}
        # a blob may show in both directions at one millisecond: keep the forward sample
        key = tracks["blob_id"] * (1 << 40) + (tracks["t_us"] - src.t_start_us + (1 << 39))
        _, first = np.unique(key, return_index=True)  # the first occurrence: forward rows come first
        keep = np.sort(first)
        tracks = {c: v[keep] for c, v in tracks.items()}
    else:
        tracks = {c: np.empty(0, np.float32 if c not in ("blob_id", "t_us") else np.int64) for c in cols}
    t0 = src.t_start_us - (src.t_start_us % 1000)
    n_bins = max(1, -(-(src.t_end_us + 1 - t0) // bin_us))
    idx_f = [b.lab_idx for b in fwd if b.lab_idx.size]
    tgt_f = [b.lab_tgt for b in fwd if b.lab_idx.size]
    idx_b = [b.lab_idx for b in bwd if b.lab_idx.size]
    tgt_b = [b.lab_tgt for b in bwd if b.lab_idx.size]
    fi = np.concatenate(idx_f) if idx_f else np.empty(0, np.int64)
    ft = np.concatenate(tgt_f) if tgt_f else np.empty(0, np.int32)
    bi = np.concatenate(idx_b) if idx_b else np.empty(0, np.int64)
    bt = np.concatenate(tgt_b) if tgt_b else np.empty(0, np.int32)
    if bi.size:  # forward wins
        only = ~np.isin(bi, fi)
        fi, ft = np.concatenate([fi, bi[only]]), np.concatenate([ft, bt[only]])
    counts = {}
    if fi.size:
        edges = bin_edges(src, t0, bin_us, n_bins)
        k = np.searchsorted(edges, fi, side="right") - 1
        for uav in np.unique(ft).tolist():
            counts[int(uav)] = np.bincount(k[ft == uav], minlength=n_bins)[:n_bins].astype(np.int64)

    def window(a: int, b: int):
        ev, tgt, _ = ann.window(int(a), int(b) - int(a))
        return ev.x, ev.y, tgt

    from tracker.params import BlobParams

    try:
        prm = BlobParams(**ann.params)
        gate, border = float(prm.support_gate), float(prm.border_px)
    except Exception:
        gate, border = 9.21, 0.0
    return ReviewInput(src.width, src.height, src.t_start_us, src.t_end_us, done, trackers, tracks, int(t0),
                       int(bin_us), counts, window, gate, border)


def problems(ann, prm: ReviewParams | None = None) -> list[Problem]:
    """Every problem of the annotation's propagation so far, ranked (decisions not applied)."""
    return review(review_input(ann), prm)


def decision_of(p: Problem, decisions: dict) -> str | None:
    """``"reviewed"`` / ``"dismissed"`` when the person decided about this problem, else None."""
    for kind in DECISIONS:
        for d in decisions.get(kind, []):
            if d.get("reason") == p.reason and int(d.get("target", -1)) == p.target \
                    and abs(int(d.get("t_us", 0)) - p.t_us) <= MATCH_US:
                return kind
    return None


def open_problems(found: list[Problem], decisions: dict) -> list[Problem]:
    """The problems nobody has reviewed or dismissed yet, in rank order."""
    return [p for p in found if decision_of(p, decisions) is None]


def decide(decisions: dict, p: Problem, kind: str) -> dict:
    """A new decisions dict with ``p`` marked ``kind`` (``reviewed`` / ``dismissed``)."""
    if kind not in DECISIONS:
        raise ValueError(f"a decision is one of {DECISIONS}")
    out = {k: [d for d in decisions.get(k, []) if not (d.get("reason") == p.reason and int(d.get("target", -1))
                                                         == p.target and abs(int(d.get("t_us", 0)) - p.t_us)
                                                         <= MATCH_US)]
           for k in DECISIONS}
    out[kind].append(p.to_json())
    return out


def status(found: list[Problem], decisions: dict) -> dict:
    """Per-recording review status: counts of open / reviewed / dismissed problems and ``done``."""
    n = {"open": 0, "reviewed": 0, "dismissed": 0}
    for p in found:
        n[decision_of(p, decisions) or "open"] += 1
    n["total"] = len(found)
    n["done"] = n["open"] == 0
    return n


class ReviewQueue:
    """The review queue the annotator shows: problems of the latest propagation, decisions, a cursor.

    ``refresh()`` recomputes the problems when the propagation or the trackers changed since the last call
    (the app calls it after each propagation job, off the GUI thread). Decisions live in
    ``ann.extra_other["review"]`` (saved with the project).
    """

    def __init__(self, ann, prm: ReviewParams | None = None) -> None:
        self.ann = ann
        self.prm = prm
        self.found: list[Problem] = []
        self._key = None
        self.current: Problem | None = None

    def _state_key(self):
        a = self.ann
        return (a.spec, a.forward.k_valid, a.backward.k_valid)

    def refresh(self, *, force: bool = False) -> bool:
        """Recomputes the problems if anything changed; returns whether it did."""
        key = self._state_key()
        if not force and key == self._key:
            return False
        found = problems(self.ann, self.prm)
        self.found, self._key = found, key
        return True

    @property
    def decisions(self) -> dict:
        return self.ann.extra_other.get("review") or {}

    def open(self) -> list[Problem]:
        """Open problems, most suspect first."""
        return open_problems(self.found, self.decisions)

    def status(self) -> dict:
        return status(self.found, self.decisions)

    def step(self, k: int) -> Problem | None:
        """The next (``k = +1``) or previous (``-1``) open problem in rank order from the current one."""
        items = self.open()
        if not items:
            self.current = None
            return None
        if self.current is None or self.current not in items:
            i = 0 if k > 0 else len(items) - 1
        else:
            i = (items.index(self.current) + k) % len(items)
        self.current = items[i]
        return self.current

    def decide(self, kind: str, p: Problem | None = None) -> Problem | None:
        """Marks ``p`` (default: the current problem) reviewed / dismissed and saves the project."""
        p = p or self.current
        if p is None:
            from dataset.errors import EsuavError

            raise EsuavError("no review item is selected (next problem: hotkey ']')")
        with self.ann.lock:
            self.ann.extra_other["review"] = decide(self.decisions, p, kind)
            self.ann.save()
        return p
