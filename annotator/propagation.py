"""Propagation of tracker seeds through the event stream, in blocks, with a checkpoint at every block start.

One engine runs one direction (``+1`` forward, ``-1`` backward). It works in *processing time*
``tau = direction * t_us``: block ``k`` covers ``tau0 + k B <= tau < tau0 + (k + 1) B`` (``B`` = ``block_us``,
``tau0`` the first event's processing time), so backward propagation is forward propagation of negated time.
For every block the engine keeps the tracker checkpoint taken at its start, the labelled events of the block
(global event index and UAV), the blob trajectory samples and the events each blob took.

Results are valid for the blocks ``0 .. k_valid - 1``. A change of the seeds whose earliest affected processing
time lies in block ``k`` drops the results of blocks ``>= k`` and resumes from the checkpoint at the start of
block ``k`` -- the nearest checkpoint before the edit -- never from the start of the recording.

Events go through :class:`tracker.replay.SeededRun`, the machinery ``esuav label`` replays a project with, so
the labels equal ``tracker.label.replay_labels`` exactly: a seed at processing time ``tau_s`` is placed after
every event with ``tau < tau_s`` and before the others, and a fresh tracker starts at the first seed (events
before it are not fed: the tracker state, its background-density estimate included, does not depend on where
the block of that seed begins).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from dataset.events import Events
from tracker.replay import RunSeed, SeededRun
from tracker.state import NO_END


class Tracker(Protocol):
    """What the engine needs of a blob tracker (``tracker.blobs.BlobTracker`` fits)."""

    direction: int

    def seed(self, *, blob_id: int, target: int, t_us: int, x: float, y: float, end_us: int | None = None,
             l1: float | None = None, l2: float | None = None): ...
    def step(self, events: Events): ...
    def samples(self) -> dict: ...
    def checkpoint(self): ...
    def restore(self, cp) -> None: ...


@dataclass
class BlockResult:
    lab_idx: np.ndarray  # int64 global event indices labelled in this block (sorted)
    lab_tgt: np.ndarray  # int32 their UAV
    samples: dict        # trajectory samples of the block (columns of tracker.samples())
    blob_events: dict[int, int] = field(default_factory=dict)  # events each blob took (assign)
    n_events: int = 0


class PropagationEngine:
    """Runs the seeds of one direction through a recording in checkpointed blocks.

    Args:
        source: an :class:`annotator.source.EventSource`.
        make_tracker: ``make_tracker(direction) -> Tracker``, a fresh tracker.
        direction: ``+1`` forward, ``-1`` backward.
        block_us: block (and checkpoint) spacing, us.
        sub_chunk: events per ``step`` call inside a block.
    """

    def __init__(self, source, make_tracker: Callable[[int], Tracker], *, direction: int = 1,
                 block_us: int = 200_000, sub_chunk: int = 1 << 19) -> None:
        if direction not in (1, -1):
            raise ValueError("direction is +1 or -1")
        self.source = source
        self.make_tracker = make_tracker
        self.direction = direction
        self.block_us = int(block_us)
        self.sub_chunk = int(sub_chunk)
        self.tau0 = source.t_start_us if direction == 1 else -source.t_end_us
        self.n_blocks = (self._tau_last() - self.tau0) // self.block_us + 1
        self.seeds: dict[int, RunSeed] = {}
        self.k_valid = 0
        self.checkpoints: dict[int, object] = {}
        self.blocks: dict[int, BlockResult] = {}
        self.lock = threading.RLock()

    # -- time helpers ----------------------------------------------------------------------------
    def _tau_last(self) -> int:
        return self.source.t_end_us if self.direction == 1 else -self.source.t_start_us

    def block_of(self, tau: int) -> int:
        return int(min(max((int(tau) - self.tau0) // self.block_us, 0), self.n_blocks))

    def block_t_range(self, k: int) -> tuple[int, int]:
        """Real-time half-open range ``[t0, t1)`` (us) of block ``k``."""
        a = self.tau0 + k * self.block_us
        b = a + self.block_us
        return (a, b) if self.direction == 1 else (-b + 1, -a + 1)

    def tau_of(self, t_us: int) -> int:
        return self.direction * int(t_us)

    @property
    def valid_until_tau(self) -> int:
        """Processing time up to which (exclusive) results are valid."""
        return self.tau0 + self.k_valid * self.block_us

    @property
    def valid_t_range(self) -> tuple[int, int] | None:
        """Real-time range ``[t0, t1)`` (us) the engine has results for (None: nothing yet)."""
        if self.k_valid == 0:
            return None
        a, b = self.block_t_range(0)[0], self.block_t_range(self.k_valid - 1)[1]
        if self.direction == -1:
            a, b = self.block_t_range(self.k_valid - 1)[0], self.block_t_range(0)[1]
        return a, b

    # -- seeds -----------------------------------------------------------------------------------
    def set_seeds(self, seeds: list[RunSeed]) -> int:
        """Replaces the seeds; drops the results from the earliest affected block on. Returns that tau."""
        with self.lock:
            new = {s.id: s for s in seeds}
            tau_aff = NO_END
            for sid in set(new) | set(self.seeds):
                a, b = self.seeds.get(sid), new.get(sid)
                if a == b:
                    continue
                if a is not None and b is not None and (a.target, a.tau, a.x, a.y, a.l1, a.l2, a.vx, a.vy) == (
                        b.target, b.tau, b.x, b.y, b.l1, b.l2, b.vx, b.vy):
                    tau_aff = min(tau_aff, a.tau_end, b.tau_end)  # only the end moved
                else:
                    tau_aff = min(tau_aff, *(s.tau for s in (a, b) if s is not None))
            self.seeds = new
            if tau_aff < NO_END:
                self.invalidate_from(tau_aff)
            return tau_aff

    def invalidate_from(self, tau: int) -> None:
        with self.lock:
            k = self.block_of(tau)
            if k >= self.k_valid:
                return
            self.k_valid = k
            for j in [j for j in self.blocks if j >= k]:
                del self.blocks[j]
            for j in [j for j in self.checkpoints if j > k]:
                del self.checkpoints[j]

    # -- running ---------------------------------------------------------------------------------
    def run(self, tau_stop: int, *, progress: Callable[[float], None] | None = None,
            cancel: threading.Event | None = None) -> bool:
        """Computes the blocks up to the one holding ``tau_stop``. Returns False when cancelled.

        ``progress(fraction)`` is called between sub-chunks (0..1, by events processed).
        """
        with self.lock:
            seeds = sorted(self.seeds.values(), key=lambda s: (s.tau, s.id))
            k_stop = min(self.block_of(tau_stop), self.n_blocks - 1)
            k = self.k_valid
            if k > k_stop:
                if progress:
                    progress(1.0)
                return True
            first = self.block_of(seeds[0].tau) if seeds else self.n_blocks
            if k < first:  # nothing is seeded before block `first`: those blocks are empty
                for j in range(k, min(first, k_stop + 1)):
                    self.blocks[j] = _empty_block()
                self.k_valid = k = min(first, k_stop + 1)
                if k > k_stop:
                    if progress:
                        progress(1.0)
                    return True
            trk = self.make_tracker(self.direction)
            tau_k = self.tau0 + k * self.block_us
            if k in self.checkpoints:
                trk.restore(self.checkpoints[k])
                self._apply_ends(trk, seeds, tau_k)
                run = SeededRun(trk, seeds, tau_now=tau_k)
            elif k == first:
                run = SeededRun(trk, seeds)
            else:
                raise RuntimeError(f"no checkpoint at block {k}")
            t_lo, _ = self.block_t_range(k)
            _, t_hi = self.block_t_range(k_stop)
            if self.direction == -1:
                t_lo, t_hi = self.block_t_range(k_stop)[0], self.block_t_range(k)[1]
            i_lo, i_hi = self.source.index_range(t_lo, t_hi)
            total = max(1, i_hi - i_lo)
            done = 0
        for j in range(k, k_stop + 1):
            if cancel is not None and cancel.is_set():
                return False
            res = self._run_block(run, j, cancel, lambda n: progress and progress(min(1.0, (done + n) / total)))
            if res is None:
                return False
            with self.lock:
                if self.k_valid != j or self.seeds != {s.id: s for s in seeds}:
                    return False  # seeds changed meanwhile: the caller starts again
                self.blocks[j] = res
                self.checkpoints[j + 1] = trk.checkpoint()
                self.k_valid = j + 1
            done += res.n_events
            if progress:
                progress(min(1.0, done / total))
        return True

    def _apply_ends(self, trk, seeds: list[RunSeed], tau_now: int) -> None:
        """After a restore: the checkpoint may hold a blob with an end that has since been edited."""
        slot_of = getattr(trk, "slot_of", None)
        if slot_of is None:
            return
        for s in seeds:
            if s.tau < tau_now:
                i = slot_of(s.id)
                if i is None:
                    continue
                if s.tau_end >= NO_END:
                    trk.state.t_end[i] = NO_END
                else:
                    trk.end(s.id, self.direction * s.tau_end)

    def _run_block(self, run: SeededRun, k: int, cancel, progress) -> BlockResult | None:
        """Feeds the events of block ``k`` through ``run`` (the replay machinery of ``esuav label``)."""
        t0, t1 = self.block_t_range(k)
        i0, i1 = self.source.index_range(t0, t1)
        b_tau = self.tau0 + (k + 1) * self.block_us
        idx_parts, tgt_parts, counts = [], [], {}
        sub = self.sub_chunk
        # processing order: forward = file order; backward = reversed file order
        starts = list(range(i0, i1, sub)) if self.direction == 1 else list(range(i1, i0, -sub))
        n_done = 0
        for s in starts:
            if cancel is not None and cancel.is_set():
                return None
            if self.direction == 1:
                a, b = s, min(s + sub, i1)
                ev = self.source.read(a, b)
                gidx = np.arange(a, b, dtype=np.int64)
            else:
                a, b = max(s - sub, i0), s
                ev = self.source.read(a, b)
                ev = Events(ev.x[::-1].copy(), ev.y[::-1].copy(), ev.t[::-1].copy(), ev.p[::-1].copy())
                gidx = np.arange(b - 1, a - 1, -1, dtype=np.int64)
            self._collect(run.feed(ev), gidx, idx_parts, tgt_parts, counts)
            n_done += ev.size
            progress(n_done)
        run.place_until(b_tau)  # seeds in a block stretch with no later events
        idx = np.concatenate(idx_parts) if idx_parts else np.empty(0, np.int64)
        tgt = np.concatenate(tgt_parts) if tgt_parts else np.empty(0, np.int32)
        order = np.argsort(idx, kind="stable")
        samples = _take_samples(run.tracker)
        return BlockResult(idx[order], tgt[order].astype(np.int32), samples, counts, n_done)

    @staticmethod
    def _collect(res, gidx, idx_parts, tgt_parts, counts) -> None:
        lab = np.asarray(res.label).astype(bool)
        if lab.any():
            idx_parts.append(gidx[lab])
            tgt_parts.append(np.asarray(res.target)[lab].astype(np.int32))
        assign = np.asarray(res.assign)
        assign = assign[assign > 0]
        if assign.size:
            ids, n = np.unique(assign, return_counts=True)
            for i, c in zip(ids.tolist(), n.tolist()):
                counts[i] = counts.get(i, 0) + c

    # -- queries ---------------------------------------------------------------------------------
    def labels(self, i0: int, i1: int) -> tuple[np.ndarray, np.ndarray]:
        """Labelled events with index in ``[i0, i1)``: (global indices, UAV ids), from valid blocks."""
        with self.lock:
            blocks = [self.blocks[k] for k in sorted(self.blocks) if k < self.k_valid]
        idx_parts, tgt_parts = [], []
        for b in blocks:
            if b.lab_idx.size == 0 or b.lab_idx[-1] < i0 or b.lab_idx[0] >= i1:
                continue
            lo, hi = np.searchsorted(b.lab_idx, [i0, i1])
            idx_parts.append(b.lab_idx[lo:hi])
            tgt_parts.append(b.lab_tgt[lo:hi])
        if not idx_parts:
            return np.empty(0, np.int64), np.empty(0, np.int32)
        return np.concatenate(idx_parts), np.concatenate(tgt_parts)

    def blocks_overlapping(self, t0: int, t1: int) -> list[BlockResult]:
        with self.lock:
            ks = range(self.block_of(self.tau_of(t0 if self.direction == 1 else t1)),
                       self.block_of(self.tau_of(t1 if self.direction == 1 else t0)) + 1)
            return [self.blocks[k] for k in ks if k < self.k_valid and k in self.blocks]

    def all_blocks(self) -> list[BlockResult]:
        with self.lock:
            return [self.blocks[k] for k in sorted(self.blocks) if k < self.k_valid]


def _empty_block() -> BlockResult:
    return BlockResult(np.empty(0, np.int64), np.empty(0, np.int32), {}, {}, 0)


def _take_samples(trk) -> dict:
    """The trajectory samples taken since the last call (the tracker's buffer is emptied)."""
    try:
        s = trk.samples(clear=True)
    except TypeError:
        s = trk.samples()
    if not s or "t_us" not in s:
        return {}
    return {k: np.asarray(v) for k, v in s.items()}
