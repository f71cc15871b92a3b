"""Block-streaming driver shared by the RAW/DAT decoders: file bytes -> words -> Numba kernel -> event chunks.

The file is read in blocks of ``block_bytes`` into one reused buffer; the bytes of a word cut by a block
boundary are carried to the front of the next block, and the kernel's state array carries the decoder state,
so neither a block nor a chunk boundary changes the decoded events. Memory is one block plus one chunk.
"""

from __future__ import annotations

from typing import Callable, Iterator

import contextlib
import sys
import threading
from functools import partial

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events, P_DTYPE, T_DTYPE, X_DTYPE, Y_DTYPE

DEFAULT_BLOCK_BYTES = 1 << 22  # 4 MiB: a block and its chunks stay in cache (16 MiB was 12 % slower)


def _alloc(cap: int):
    return (np.empty(cap, X_DTYPE), np.empty(cap, Y_DTYPE), np.empty(cap, T_DTYPE), np.empty(cap, P_DTYPE))


class ChunkBuffers:
    """Output arrays for decoded chunks, reused once the consumer has dropped every chunk made from them.

    Fresh memory costs a page fault and zeroing per 4 KiB on first touch (a quarter of the EVT 3.0 decode time
    on this VM), so the ``keep`` most recent array sets are kept and lent again when nothing outside refers to
    them: a chunk handed out is a set of numpy views whose ``base`` is the array, so while the consumer holds
    any view (or anything made from one) the array's reference count is above the pool's own. A consumer that
    keeps its chunks simply gets new arrays each time.
    """

    def __init__(self, *, keep: int = 12) -> None:
        self.keep = int(keep)
        self.sets: list[list] = []  # [arrays, handed_over]
        self.lock = threading.Lock()  # the EVT 3.0 pieces allocate from several threads
        # the count a pooled array has when nothing else holds it, measured here through the same code path
        # (interpreters differ in whether loop variables and call arguments count)
        probe = [_alloc(1), True]
        self._free_refs = _max_refs(probe[0])
        view = probe[0][0][:1]
        if _max_refs(probe[0]) != self._free_refs + 1:  # a view must be visible, or recycling is unsafe
            self.keep = 0
        del view

    def __call__(self, cap: int):
        with self.lock:
            return self._get(cap)

    def _get(self, cap: int):
        for entry in self.sets:
            if entry[1] and entry[0][0].shape[0] == cap and _max_refs(entry[0]) == self._free_refs:
                entry[1] = False
                return entry[0]
        arrays = _alloc(cap)
        if len(self.sets) < self.keep:
            self.sets.append([arrays, False])
        return arrays

    def hand_over(self, arrays) -> None:
        """``arrays`` now back chunks the consumer may hold: reusable once it drops them."""
        with self.lock:
            self._hand_over(arrays)

    def _hand_over(self, arrays) -> None:
        for entry in self.sets:
            if entry[0] is arrays:
                entry[1] = True
                return


def _max_refs(arrays) -> int:
    """The largest reference count among ``arrays`` (each array's views hold one reference to it)."""
    m = 0
    for a in arrays:
        r = sys.getrefcount(a)
        if r > m:
            m = r
    return m


def stream_words(
    path: str,
    offset: int,
    word_dtype: np.dtype,
    kernel: Callable,
    state: np.ndarray,
    chunk_size: int,
    max_per_word: int,
    *,
    block_bytes: int = DEFAULT_BLOCK_BYTES,
    word_name: str = "word",
    on_chunk: Callable[[Events], None] | None = None,
    block_decoder: Callable | None = None,
) -> Iterator[Events]:
    """Yields chunks of at most ``chunk_size`` events decoded by ``kernel(words, i, x, y, t, p, n, state)``.

    ``block_decoder(cap=, alloc=)``, when given, makes an object whose ``decode(words, out, n, state, prefetch=)``
    decodes a whole block instead (the multi-threaded EVT 3.0 decoder) and returns ``(chunks, out, n, future)``:
    the finished chunks as ``(arrays, count)``, the arrays still being filled, and the result of ``prefetch()``
    (the next block's read, which it runs on a worker once that worker's piece is done) as a future. Two block
    buffers alternate then, so the next block is read while this one is decoded.

    Raises:
        EsuavError: the file ends with a partial word (named with its byte count).
    """
    word_dtype = np.dtype(word_dtype)
    wsize = word_dtype.itemsize
    cap = max(int(chunk_size), max_per_word)
    block_bytes = max(int(block_bytes), wsize)
    alloc = ChunkBuffers()
    blocks = block_decoder(cap=cap, alloc=alloc) if block_decoder is not None else None
    bufs = [bytearray(block_bytes + wsize) for _ in range(2 if blocks is not None else 1)]
    out = alloc(cap)
    n = 0
    carry = 0
    cur = 0
    fut = None
    with open(path, "rb") as f, contextlib.ExitStack() as pending:
        # a consumer that stops early must not close the file under a read-ahead still running
        pending.callback(lambda: fut is not None and fut.exception())
        f.seek(offset)
        got = f.readinto(memoryview(bufs[0])[:block_bytes])
        while got:
            buf = bufs[cur]
            total = carry + got
            nw = total // wsize
            carry = total - nw * wsize
            words = np.frombuffer(buf, dtype=word_dtype, count=nw)
            if blocks is not None:
                nxt = bufs[1 - cur]
                if carry:
                    nxt[:carry] = buf[nw * wsize:total]
                ready, out, n, fut = blocks.decode(
                    words, out, n, state, prefetch=partial(f.readinto, memoryview(nxt)[carry:carry + block_bytes]))
                for arrays, m in ready:
                    alloc.hand_over(arrays)
                ready.reverse()
                while ready:
                    arrays, m = ready.pop()
                    ev = Events(arrays[0][:m], arrays[1][:m], arrays[2][:m], arrays[3][:m])
                    del arrays
                    if on_chunk is not None:
                        on_chunk(ev)
                    yield ev
                    del ev
                del words
                got = fut.result()
                fut = None
                cur = 1 - cur
                continue
            i = 0
            while i < nw:
                i, n = kernel(words, i, out[0], out[1], out[2], out[3], n, state)
                if n + max_per_word > cap:
                    ev = Events(out[0][:n], out[1][:n], out[2][:n], out[3][:n])
                    if on_chunk is not None:
                        on_chunk(ev)
                    alloc.hand_over(out)
                    yield ev
                    del ev
                    out = alloc(cap)
                    n = 0
            del words
            if carry:
                buf[:carry] = buf[nw * wsize:total]
            got = f.readinto(memoryview(buf)[carry:carry + block_bytes])
    if n:
        ev = Events(out[0][:n], out[1][:n], out[2][:n], out[3][:n])
        if on_chunk is not None:
            on_chunk(ev)
        yield ev
    if carry:
        raise EsuavError(f"file ends with {carry} stray byte(s): a partial {wsize * 8}-bit {word_name} "
                         f"(truncated file?)", path=path)
