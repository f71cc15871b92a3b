"""EVT 3.0 decoding of one block on several threads (speculative pieces, exact).

EVT 3.0 is a stateful stream (y, vector base and time base carry from word to word), so a block cannot simply
be cut in pieces. Each piece after the first starts from the state :func:`evt3.speculative_state` reads off the
words just before it (last ADDR_Y, VECT_BASE_X, TIME_LOW, TIME_HIGH: a few hundred words back), with a guessed
wrap count (no wrap in the piece before) and clamping only against its own events. All pieces decode
at once (the kernel releases the GIL); then, in order, each piece's times move by whole wraps if the guess was
wrong and its counters are added. That is exact when the piece's first event is not below the largest time
before it (then no earlier event clamps any of its events); when it is, the piece is decoded again from the
true state (counted in ``redone``). The events, their order and every statistic equal the sequential
decoder's; only the chunk sizes differ (each piece ends in a partial chunk). A piece whose start cannot be read
off (no TIME_HIGH / TIME_LOW before it in the block) is merged with the one before.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future

import numpy as np

from dataset.raw import evt3 as _evt3

MIN_WORDS_PER_PIECE = 1 << 16


def _decode_piece(words, out, n, state, cap, alloc):
    """Decodes all of ``words`` from ``state``; returns (full chunks as (arrays, n), last arrays, their n)."""
    full = []
    i = 0
    nw = words.shape[0]
    while i < nw:
        i, n = _evt3.decode_evt3(words, i, out[0], out[1], out[2], out[3], n, state)
        if n + _evt3.MAX_EVENTS_PER_WORD > cap:
            full.append((out, n))
            out = alloc(cap)
            n = 0
    return full, out, n


class Evt3BlockDecoder:
    """``decode(words, out, n, state)`` for :func:`dataset.raw.stream.stream_words`, on ``pieces`` threads.

    ``alloc(cap)`` gives output arrays (a :class:`~dataset.raw.stream.ChunkBuffers`: arrays of a piece that is
    decoded again are handed back to it)."""

    def __init__(self, *, pool: Executor, pieces: int, cap: int, alloc) -> None:
        self.pool, self.pieces, self.cap, self.alloc = pool, int(pieces), int(cap), alloc
        self.redone = 0  # pieces decoded a second time (their first event fell below the time before them)

    def decode(self, words: np.ndarray, out, n: int, state: np.ndarray, *, prefetch=None):
        """Decodes the block; ``prefetch`` (optional) runs on a worker after its piece: its result comes back as
        a future (the caller's read-ahead of the next block). Returns ``(chunks, out, n, future)``."""
        nw = words.shape[0]
        cap, alloc = self.cap, self.alloc
        pieces = min(self.pieces, nw // MIN_WORDS_PER_PIECE)
        starts, specs = [0], [None]
        for k in range(1, pieces):
            b = nw * k // pieces
            spec = np.empty_like(state)
            if _evt3.speculative_state(words, b, state, spec):
                starts.append(b)
                specs.append(spec)
        if len(starts) == 1:
            full, out, n = _decode_piece(words, out, n, state, cap, alloc)
            return full, out, n, _run_now(prefetch)
        ends = starts[1:] + [nw]
        wrap0 = [int(s[_evt3.S_WRAP]) for s in specs[1:]]
        futures = [self.pool.submit(_decode_piece, words[starts[k]:ends[k]], alloc(cap), 0, specs[k], cap, alloc)
                   for k in range(1, len(starts))]
        ahead = self.pool.submit(prefetch) if prefetch is not None else _run_now(None)
        ready, out, n = _decode_piece(words[:ends[0]], out, n, state, cap, alloc)
        clamp = state[_evt3.S_CLAMP] != 0
        for k in range(1, len(starts)):
            p_full, p_out, p_n = futures[k - 1].result()
            chunks = p_full + [(p_out, p_n)]
            first = next((a[2][0] for a, m in chunks if m), None)
            shift_wrap = int(state[_evt3.S_WRAP]) - wrap0[k - 1]
            shift = shift_wrap << 24
            if clamp and first is not None and int(first) + shift < int(state[_evt3.S_TMAX]):
                # an earlier event clamps some of this piece's: decode it again from the true state
                self.redone += 1
                for a, _ in chunks:
                    alloc.hand_over(a)
                full, out, n = _decode_piece(words[starts[k]:ends[k]], out, n, state, cap, alloc)
                ready += full
                continue
            if shift:
                for a, m in chunks:
                    a[2][:m] += shift
            _evt3.merge_piece_state(state, specs[k], shift_wrap=shift_wrap, emitted=first is not None)
            if n:
                ready.append((out, n))
            else:
                alloc.hand_over(out)
            ready += p_full
            out, n = p_out, p_n
        return ready, out, n, ahead


def _run_now(fn) -> Future:
    """A finished future holding ``fn()`` (None without ``fn``)."""
    fut: Future = Future()
    fut.set_result(fn() if fn is not None else None)
    return fut
