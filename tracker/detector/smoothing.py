"""Fixed-lag smoothing of the detector's output: the events of a UAV from just before its track starts or resumes.

The detector labels an event causally: it is a UAV event only when a blob of a UAV track explains it at its time.
A drone's first events come before MCE finds it and the verifier and MCC confirm it (about 160 ms, median over the
validation drones, docs/detector.md "Where the missed drone bins lie"), and the events of a drone that its track
lost for a while are labelled 0 until the track is found again. A smoother that holds the output for ``L`` us
(``DetectorConfig.lag_us``) labels those events once their track is known: the labels are then those of a
detector with a lag of ``L`` us, not of a live one.

Segments. A row of the ``uav_tracks`` table (:class:`tracker.detector.reporting.TrackTable`) starts a segment of
its identity ``u`` when ``u`` has no row within 1.5 frames before it. At a segment's start ``t_s``, a blob of the
shared tracker core (:class:`tracker.blobs.BlobTracker`, ``direction=-1``, the detector's core parameters) is
seeded at the row's box centre with the UAV's velocity (the mean of its VALID blobs, px/s) and scales of half the
box's half-sizes (the box is a 2-sigma box), and propagated backward through the held events of
``[t_s - L, t_s)``, ending at ``u``'s previous row when there is one (a gap). It follows the drone as the
annotator's backward propagation does and stops when the drone's events stop (the core's ``inactive_us``). The
events in its support that are still labelled 0 take ``label`` 1, ``target`` u and the row's score.

Confirmation. A segment claims only when its identity is confirmed: its rows up to ``t_s + W`` span at least
``confirm_us`` (``DetectorConfig.track_min_span_us``, the table's own rule; ``W = confirm_us + 2 frame_us``).
Segments are settled in the order of their rows; one whose identity is not confirmed by ``t_s + W`` claims
nothing.

Rows. For an identity that the table keeps, a row is added at each frame time ``t_f = t_s - k frame_us``
(k >= 1) whose frame ``(t_f - frame_us, t_f]`` holds a claimed event and at which the backward blob was alive:
its 2-sigma box (the rule of :mod:`tracker.detector.reporting`).

Streaming: an event leaves the smoother once the detector has run its control step at ``t + L + W`` or later.
Every segment that can claim it starts by ``t + L`` and is settled by ``t + L + W``, so every event a segment can
claim is still held when it is settled, and the output does not depend on how the input is chunked.
"""

from __future__ import annotations

import bisect

import numpy as np

from dataset.events import Events
from tracker.blobs import BlobTracker
from tracker.detector.reporting import TABLE_COLUMNS, TrackTable, box_half_sizes
from tracker.params import BlobParams


_SLICE = 16_384   # events per step of a backward blob (it stops at the first slice after it is lost)
_SPARE = 1 << 16  # rows of a held buffer beyond those it must take


class HeldColumns:
    """The held events and their output as columns (x, y, t, p, label, target, score), rows ``[lo, hi)`` of one
    buffer per column: a chunk is copied in once, the final rows leave from the front, and the live rows move
    to the front only when the buffer's end is reached, into a buffer with room for as many rows again (grown
    when needed), so a row is moved about once on average however small the chunks are."""

    def __init__(self) -> None:
        self._cols: list[np.ndarray] | None = None
        self.lo = self.hi = 0

    def __len__(self) -> int:
        return self.hi - self.lo

    def append(self, cols: tuple[np.ndarray, ...]) -> None:
        n = int(cols[0].shape[0])
        if self._cols is None:
            self._cols = [np.empty(n + _SPARE, c.dtype) for c in cols]
        cap = self._cols[0].shape[0]
        if self.hi + n > cap:
            # after the move at least ``live`` rows stay free, so the rows moved are paid for by as many appended
            live = self.hi - self.lo
            size = cap if 2 * live + n <= cap else 2 * live + n + _SPARE
            for k, a in enumerate(self._cols):
                b = a if size == cap else np.empty(size, a.dtype)
                b[:live] = a[self.lo:self.hi]
                self._cols[k] = b
            self.lo, self.hi = 0, live
        for a, c in zip(self._cols, cols):
            a[self.hi:self.hi + n] = c
        self.hi += n

    def view(self) -> tuple[np.ndarray, ...]:
        """The held rows, as writeable views (valid until the next :meth:`append` or :meth:`pop`)."""
        if self._cols is None:
            return ()
        return tuple(a[self.lo:self.hi] for a in self._cols)

    def pop(self, n: int) -> tuple[np.ndarray, ...]:
        """Copies of the first ``n`` held rows, which leave the buffer."""
        out = tuple(a[self.lo:self.lo + n].copy() for a in self._cols)
        self.lo += n
        return out


class FixedLagSmoother:
    """Holds the detector's per-event output for ``lag_us`` us and labels the events that the segments starting
    within that time after them claim (the module's rule).

    Args (keyword-only):
        tracks: the detector's :class:`TrackTable` (read as it grows).
        lag_us: the lag L, us (> 0).
        params: the core's parameters of the backward blobs (the detector's, ``Detector.trk.params``).
        confirm_us: the span an identity's rows need before its segments claim, us (0: every identity).

    Counters: ``segments`` (settled and claimed), ``dropped`` (identities not confirmed in time), ``claimed``
    (events labelled).
    """

    def __init__(self, *, tracks: TrackTable, lag_us: int, params: BlobParams, confirm_us: int = 0) -> None:
        if not lag_us > 0:
            raise ValueError(f"lag_us must be > 0 us, got {lag_us}")
        if confirm_us < 0:
            raise ValueError(f"confirm_us must be >= 0 us, got {confirm_us}")
        self.tracks = tracks
        self.lag_us = int(lag_us)
        self.params = params
        self.confirm_us = int(confirm_us)
        self.wait_us = int(confirm_us + 2 * tracks.frame_us) if confirm_us > 0 else 0
        self._held = HeldColumns()                          # x, y, t, p, label, target, score
        self._n_seen = 0                                    # rows of the table read so far
        self._last: dict[int, tuple] = {}                   # identity -> its last row (t, cx, cy, hx, hy)
        self._times: dict[int, list[int]] = {}              # identity -> its row times
        self._pending: list[tuple] = []                     # segments not decided yet, in row order
        self._added: list[tuple] = []                       # rows to add: (target, t_f, cx, cy, hx, hy, score)
        self.segments = 0                                   # segments that claimed (confirmed identities)
        self.dropped = 0                                    # segments of identities not confirmed in time
        self.claimed = 0                                    # events they labelled

    @property
    def delay_us(self) -> int:
        """How long an event is held, us: the lag and the wait for its identity's confirmation."""
        return self.lag_us + self.wait_us

    def _read_rows(self) -> None:
        """Adds the segments that start in the rows written since the last call to the queue, in row order."""
        r = self.tracks.rows
        gap = 1.5 * self.tracks.frame_us
        for i in range(self._n_seen, len(r["t_us"])):
            u, t = int(r["target"][i]), int(r["t_us"][i])
            row = (t, float(r["cx"][i]), float(r["cy"][i]), 0.5 * (r["x1"][i] - r["x0"][i]),
                   0.5 * (r["y1"][i] - r["y0"][i]))
            prev = self._last.get(u)
            if prev is None or t - prev[0] > gap:
                self._pending.append((u, *row, float(r["vx"][i]), float(r["vy"][i]), float(r["score"][i]), prev))
            self._last[u] = row
            self._times.setdefault(u, []).append(t)
        self._n_seen = len(r["t_us"])

    def _confirmed(self, u: int, t_s: int) -> bool:
        """Whether ``u``'s rows up to ``t_s + wait_us`` span at least ``confirm_us`` (track confirmation)."""
        times = self._times[u]   # increasing
        last = times[bisect.bisect_right(times, t_s + self.wait_us) - 1]
        return last - times[0] >= self.confirm_us

    def _decide(self, t_known: int | None) -> None:
        """Claims with (or drops) the queued segments whose identity's confirmation is settled, in row order:
        settled once it is confirmed or once the rows up to ``t_s + wait_us`` are known (``t_known``, the last
        control step; None: the end of the stream)."""
        self._read_rows()
        while self._pending:
            seg = self._pending[0]
            u, t_s = seg[0], seg[1]
            if self._confirmed(u, t_s):
                self.segments += 1
                self._backtrack(seg)
            elif t_known is not None and t_known < t_s + self.wait_us:
                return
            else:
                self.dropped += 1
            self._pending.pop(0)

    def _backtrack(self, seg: tuple) -> None:
        """Runs a blob of the core backward from segment ``seg`` over the held events of its window and claims the
        free events in its support (the module's rule); records the rows of its frames."""
        u, t_s, cx, cy, hx, hy, vx, vy, sc, prev = seg
        x, y, t, p, label, target, score = self._held.view()
        lo = t_s - self.lag_us if prev is None else max(t_s - self.lag_us, prev[0] + 1)
        i0, i1 = int(t.searchsorted(lo, "left")), int(t.searchsorted(t_s, "left"))
        if i1 <= i0:
            return
        trk = BlobTracker(width=self.tracks.width, height=self.tracks.height, params=self.params, capacity=1,
                          direction=-1)
        trk.seed(blob_id=1, target=1, t_us=t_s, x=min(max(cx, 0.0), self.tracks.width - 1.0),
                 y=min(max(cy, 0.0), self.tracks.height - 1.0), l1=max(0.5 * hx, 1.0), l2=max(0.5 * hy, 1.0),
                 vx=vx, vy=vy, end_us=None if prev is None else prev[0])
        hits = []
        for j1 in range(i1, i0, -_SLICE):   # backward in slices, until the blob is lost
            rev = np.arange(j1 - 1, max(j1 - _SLICE, i0) - 1, -1)
            res = trk.step(Events(x[rev], y[rev], t[rev], p[rev]))
            hits.append(rev[(res.label == 1) & (label[rev] == 0)])
            if trk.slot_of(1) is None:
                break
        idx = np.concatenate(hits)
        if idx.size == 0:
            return
        self.claimed += int(idx.size)
        label[idx] = 1
        target[idx] = u
        score[idx] = sc
        # a frame at t_f = t_s - k frame_us (k >= 1: k = 0 is the segment's own row) holds (t_f - frame_us, t_f]
        fu = self.tracks.frame_us
        k = np.floor((t_s - t[idx].astype(np.float64)) / fu).astype(np.int64)
        ks = np.unique(k[k > 0])
        if ks.size == 0:
            return
        smp = trk.samples()   # one row per ms while the blob lives, in decreasing time
        if smp["t_us"].size == 0:
            return
        tf = np.rint(t_s - ks * fu).astype(np.int64)
        j = np.minimum(np.searchsorted(-smp["t_us"], -tf), smp["t_us"].size - 1)
        ok = np.abs(smp["t_us"][j] - tf) <= 1000
        j, tf = j[ok], tf[ok]
        bx, by = box_half_sizes(*(smp[c][j].astype(np.float64) for c in ("l1", "l2", "theta")))
        self._added.append((u, tf, smp["x"][j].astype(np.float64), smp["y"][j].astype(np.float64), bx, by, sc))

    # -- streaming ---------------------------------------------------------------------------------------
    def push(self, events: Events, label: np.ndarray, target: np.ndarray, score: np.ndarray, *,
             t_known: int | None) -> tuple[Events, np.ndarray, np.ndarray, np.ndarray] | None:
        """Takes a chunk and its causal output (``label``, ``target``, ``score`` are labelled in place while
        held); returns the events that are final (``t + delay_us <= t_known``, the time of the detector's last
        control step), or None when none is."""
        self._held.append((*Events.coerce(events), label, target, score))
        if t_known is None:
            return None
        self._decide(int(t_known))
        n_out = int(self._held.view()[2].searchsorted(int(t_known) - self.delay_us, "right"))
        if n_out == 0:
            return None
        return _output(self._held.pop(n_out))

    def flush(self) -> tuple[Events, np.ndarray, np.ndarray, np.ndarray] | None:
        """The events still held (at the end of the stream)."""
        self._decide(None)
        if len(self._held) == 0:
            return None
        return _output(self._held.pop(len(self._held)))

    def add_rows(self, table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``table`` (the detector's ``uav_tracks``, after track confirmation) with the rows of the frames that a
        segment of a kept identity claimed events in, sorted by (t_us, target)."""
        kept = set(np.unique(table["target"]).tolist())
        parts = [table]
        w, h = self.tracks.width, self.tracks.height
        for u, tf, cx, cy, bx, by, sc in self._added:
            if u not in kept or tf.size == 0:
                continue
            x0, x1 = np.maximum(cx - bx, 0.0), np.minimum(cx + bx, w - 1.0)
            y0, y1 = np.maximum(cy - by, 0.0), np.minimum(cy + by, h - 1.0)
            parts.append({"t_us": tf, "target": np.full(tf.size, u), "cx": 0.5 * (x0 + x1), "cy": 0.5 * (y0 + y1),
                          "x0": x0, "y0": y0, "x1": x1, "y1": y1, "score": np.full(tf.size, sc)})
        if len(parts) == 1:
            return table
        merged = {k: np.concatenate([np.asarray(q[k], table[k].dtype) for q in parts]) for k in TABLE_COLUMNS}
        order = np.lexsort((merged["target"], merged["t_us"]))
        return {k: v[order] for k, v in merged.items()}


def _output(held: tuple[np.ndarray, ...]) -> tuple[Events, np.ndarray, np.ndarray, np.ndarray]:
    """Held arrays (x, y, t, p, label, target, score) as ``(events, label, target, score)``."""
    return Events(*held[:4]), held[4], held[5], held[6]


class LaggedDetector:
    """A :class:`tracker.detector.pipeline.Detector` whose output passes through a :class:`FixedLagSmoother`
    (``lag_us`` > 0; track confirmation from the detector's ``track_min_span_us``); with ``lag_us`` 0 the
    detector's own, causal output, unchanged.

    :meth:`process` returns the events that are final, ``(events, label, target, score)``, or None (they come
    ``delay_us`` later than their input); :meth:`flush` the rest at the end of the stream; :meth:`finish` the
    ``uav_tracks`` table with the smoother's rows (events still held then are dropped: a caller that wants
    only the tracks, as the annotator's proposals, need not flush)."""

    def __init__(self, det, *, lag_us: int) -> None:
        self.det = det
        self.smoother = (FixedLagSmoother(tracks=det.tracks, lag_us=int(lag_us), params=det.trk.params,
                                          confirm_us=det.cfg.track_min_span_us) if lag_us > 0 else None)

    def process(self, events: Events):
        label, target, score = self.det.process(events)
        if self.smoother is None:
            return events, label, target, score
        return self.smoother.push(events, label, target, score, t_known=self.det.t_stepped)

    def flush(self):
        return None if self.smoother is None else self.smoother.flush()

    def finish(self) -> dict[str, np.ndarray]:
        tracks = self.det.finish()
        if self.smoother is None:
            return tracks
        self.smoother.flush()
        return self.smoother.add_rows(tracks)
