"""Block-streaming driver shared by the RAW/DAT decoders: file bytes -> words -> Numba kernel -> event chunks.

The file is read in blocks of ``block_bytes`` into one reused buffer; the bytes of a word cut by a block
boundary are carried to the front of the next block, and the kernel's state array carries the decoder state,
so neither a block nor a chunk boundary changes the decoded events. Memory is one block plus one chunk.
"""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

from dataset.errors import EsuavError
from dataset.events import Events, P_DTYPE, T_DTYPE, X_DTYPE, Y_DTYPE

DEFAULT_BLOCK_BYTES = 1 << 24  # 16 MiB


def _alloc(cap: int):
    return (np.empty(cap, X_DTYPE), np.empty(cap, Y_DTYPE), np.empty(cap, T_DTYPE), np.empty(cap, P_DTYPE))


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
) -> Iterator[Events]:
    """Yields chunks of at most ``chunk_size`` events decoded by ``kernel(words, i, x, y, t, p, n, state)``.

    Raises:
        EsuavError: the file ends with a partial word (named with its byte count).
    """
    word_dtype = np.dtype(word_dtype)
    wsize = word_dtype.itemsize
    cap = max(int(chunk_size), max_per_word)
    block_bytes = max(int(block_bytes), wsize)
    buf = bytearray(block_bytes + wsize)
    view = memoryview(buf)
    out = _alloc(cap)
    n = 0
    carry = 0
    with open(path, "rb") as f:
        f.seek(offset)
        while True:
            got = f.readinto(view[carry:carry + block_bytes])
            if not got:
                break
            total = carry + got
            nw = total // wsize
            words = np.frombuffer(buf, dtype=word_dtype, count=nw)
            i = 0
            while i < nw:
                i, n = kernel(words, i, out[0], out[1], out[2], out[3], n, state)
                if n + max_per_word > cap:
                    ev = Events(out[0][:n], out[1][:n], out[2][:n], out[3][:n])
                    if on_chunk is not None:
                        on_chunk(ev)
                    yield ev
                    out = _alloc(cap)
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
