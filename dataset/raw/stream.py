"""Block-streaming driver shared by the RAW/DAT decoders: file bytes -> words -> Numba kernel -> event chunks.

The file is read in blocks of ``block_bytes`` into one reused buffer; the bytes of a word cut by a block
boundary are carried to the front of the next block, and the kernel's state array carries the decoder state,
so neither a block nor a chunk boundary changes the decoded events. Memory is one block plus one chunk.
"""

from __future__ import annotations

from typing import Callable, Iterator

import sys
import threading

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

    def __call__(self, cap: int):
        with self.lock:
            return self._get(cap)

    def _get(self, cap: int):
        for entry in self.sets:
            if entry[1] and entry[0][0].shape[0] == cap and all(sys.getrefcount(a) <= _FREE_REFS
                                                                   for a in entry[0]):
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


# references to a pooled array while it is free: the pool's tuple, the loop variable, getrefcount's argument
_FREE_REFS = 3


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

    ``block_decoder(cap=, alloc=)``, when given, makes an object whose ``decode(words, out, n, state)`` decodes a
    whole block instead (the multi-threaded EVT 3.0 decoder) and returns ``(chunks, out, n)``: the finished
    chunks as ``(arrays, count)`` and the arrays still being filled.

    Raises:
        EsuavError: the file ends with a partial word (named with its byte count).
    """
    word_dtype = np.dtype(word_dtype)
    wsize = word_dtype.itemsize
    cap = max(int(chunk_size), max_per_word)
    block_bytes = max(int(block_bytes), wsize)
    buf = bytearray(block_bytes + wsize)
    view = memoryview(buf)
    alloc = ChunkBuffers()
    out = alloc(cap)
    n = 0
    carry = 0
    blocks = block_decoder(cap=cap, alloc=alloc) if block_decoder is not None else None
    with open(path, "rb") as f:
        f.seek(offset)
        while True:
            got = f.readinto(view[carry:carry + block_bytes])
            if not got:
                break
            total = carry + got
            nw = total // wsize
            words = np.frombuffer(buf, dtype=word_dtype, count=nw)
            i = nw if blocks is not None else 0
            if blocks is not None:
                ready, out, n = blocks.decode(words, out, n, state)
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
            carry = total - nw * wsize
            if carry:
                buf[:carry] = buf[nw * wsize:total]
    if n:
        ev = Events(out[0][:n], out[1][:n], out[2][:n], out[3][:n])
        if on_chunk is not None:
            on_chunk(ev)
        yield ev
    if carry:
        raise EsuavError(f"file ends with {carry} stray byte(s): a partial {wsize * 8}-bit {word_name} "
                         f"(truncated file?)", path=path)
