"""LZF chunks for HDF5, encoded by column-aware Numba kernels and written past h5py's filter pipeline.

The event file's columns are stored with h5py's built-in ``lzf`` filter (HDF5 filter 32000), so any h5py
reads them with no plugin. HDF5 lets a writer hand it a chunk that is already filtered
(``H5Dwrite_chunk``, h5py's ``DatasetID.write_direct_chunk``); the filter is then only used to read. This
module produces those chunks itself, faster than liblzf on these columns, because the LZF format (liblzf's
``lzf_d.c``, the decoder h5py's ``lzf_filter.c`` calls) accepts any sequence of valid tokens:

* ``000LLLLL`` + ``L + 1`` bytes: a literal run of 1..32 bytes;
* ``LLLooooo oooooooo`` (``L`` in 1..6) or ``111ooooo LLLLLLLL oooooooo``: copy ``len`` bytes from
  ``distance`` bytes back, ``len = L + 2`` (3..8) or ``len = 9 + second byte`` (9..264),
  ``distance = o + 1`` (1..8192). The copy may overlap its own output (a run repeats with distance 1).

An encoder is free to choose which matches to emit. liblzf hashes every 3-byte string to find one; the
kernels here look first at a fixed distance, the column's element size: a sorted ``int64`` timestamp
repeats its high bytes 8 bytes back, a repeated ``uint16`` row 2 bytes back, so the test is one byte compare
per position, no hash. ``hash_bits > 0`` adds liblzf's hash look-up when the fixed distance fails (for
one-byte columns such as polarity, whose repeats are at varying distances).

h5py's filter stores the uncompressed chunk size (bytes) in its ``cd_values[2]`` and decompresses a chunk
as plain LZF bytes, nothing around them; a chunk that does not shrink is stored raw with the filter's bit
set in the chunk's filter mask (as HDF5 itself does when an optional filter fails), which every HDF5
reader honours. A chunk is always the dataset's full chunk length; the last one is padded (HDF5 keeps the
dataset's extent, so the padding is never read as events).
"""

from __future__ import annotations

import numba as nb
import numpy as np

MAX_LIT = 32  # bytes in one literal run
MAX_OFF = 8192  # farthest back-reference, bytes
MAX_REF = 264  # longest back-reference, bytes
SKIP_FILTER = 1  # chunk filter mask: the first filter (lzf) was not applied, the bytes are stored raw
HASH_BITS = 13  # hash table of 2^13 positions for the hashed kernel
_UINT = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}  # element views by size


SLACK = MAX_LIT + 8  # spare output bytes the kernels may write past the encoding (whole-run copies)


def max_encoded(nbytes: int) -> int:
    """Output buffer size for ``nbytes`` input bytes: all literals, one header per 32, and :data:`SLACK`."""
    return nbytes + (nbytes + MAX_LIT - 1) // MAX_LIT + 1 + SLACK


@nb.njit(cache=True, nogil=True, inline="always")
def _literals(src, start, stop, dst, op):
    """Writes ``src[start:stop]`` as literal runs at ``dst[op]``; returns the new output position.

    Copies whole 32-byte runs by a fixed-length loop (a variable-length byte loop costs ~7x more); the last
    run is copied whole too when ``src`` has 32 bytes left, so ``dst`` needs :data:`SLACK` spare bytes.
    """
    while stop - start >= MAX_LIT:
        dst[op] = MAX_LIT - 1
        for j in range(MAX_LIT):
            dst[op + 1 + j] = src[start + j]
        op += MAX_LIT + 1
        start += MAX_LIT
    k = stop - start
    if k > 0:
        dst[op] = k - 1
        if start + MAX_LIT <= src.size:
            for j in range(MAX_LIT):
                dst[op + 1 + j] = src[start + j]
        else:
            for j in range(k):
                dst[op + 1 + j] = src[start + j]
        op += k + 1
    return op


@nb.njit(cache=True, nogil=True, inline="always")
def _ref(dst, op, length, dist):
    """Writes one back-reference token (``length`` 3..264 bytes, ``dist`` 1..8192) at ``dst[op]``."""
    off = dist - 1
    code = length - 2
    if code < 7:
        dst[op] = (code << 5) | (off >> 8)
        dst[op + 1] = off & 0xFF
        return op + 2
    dst[op] = (7 << 5) | (off >> 8)
    dst[op + 1] = code - 7
    dst[op + 2] = off & 0xFF
    return op + 3


@nb.njit(cache=True, nogil=True)
def encode(src, n, dst, stride, htab, hash_bits, probe):
    """LZF-encodes ``src[:n]`` (uint8) into ``dst`` (uint8, at least :func:`max_encoded` ``(n)`` bytes).

    Matches are looked for ``stride`` bytes back (1..8192), then, when ``hash_bits > 0``, at the last
    position whose 3 bytes hashed alike (``htab``: int32, ``2**hash_bits`` entries, any contents: a stale
    entry is checked like any other). Greedy: a match is extended as far as it goes (up to 264 bytes).

    ``probe > 0``: give up (return -1) when the first ``probe`` input bytes have not shrunk by 1/32
    (a column that does not compress is then not scanned to its end). Returns the encoded length, or -1 when
    the encoding would not be shorter than ``n`` (store the chunk raw).
    """
    ip = 0
    op = 0
    lit = 0
    last = n - 2  # a match needs 3 bytes
    shift = 32 - hash_bits
    checked = probe <= 0
    while ip < last:
        if not checked and ip >= probe:
            if op + (ip - lit) + (ip - lit) // MAX_LIT >= ip - (ip >> 5):
                return -1
            checked = True
        ref = ip - stride
        ok = ref >= 0 and src[ip] == src[ref] and src[ip + 1] == src[ref + 1] and src[ip + 2] == src[ref + 2]
        if hash_bits > 0:
            v = (np.int64(src[ip]) << 16) | (np.int64(src[ip + 1]) << 8) | np.int64(src[ip + 2])
            h = ((v * 2654435761) & 0xFFFFFFFF) >> shift
            if not ok:
                ref = htab[h]
                ok = (0 <= ref < ip and ip - ref <= MAX_OFF and src[ip] == src[ref]
                      and src[ip + 1] == src[ref + 1] and src[ip + 2] == src[ref + 2])
            htab[h] = ip
        if not ok:
            ip += 1
            continue
        length = 3
        stop = min(MAX_REF, n - ip)
        while length < stop and src[ip + length] == src[ref + length]:
            length += 1
        op = _literals(src, lit, ip, dst, op)
        op = _ref(dst, op, length, ip - ref)
        ip += length
        lit = ip
    op = _literals(src, lit, n, dst, op)
    if op >= n:
        return -1
    return op


@nb.njit(cache=True, nogil=True, inline="always")
def _refs(dst, op, length, dist):
    """Back-references covering ``length`` (>= 3) bytes at ``dist``, split into tokens of 3..264 bytes."""
    while length > 0:
        k = min(length, MAX_REF)
        if 0 < length - k < 3:
            k = length - 3
        op = _ref(dst, op, k, dist)
        length -= k
    return op


@nb.njit(cache=True, nogil=True, inline="always")
def _ref_flat(dst, op, length, dist):
    """:func:`_ref` with the 2- or 3-byte choice made by arithmetic (no branch), ``length`` 3..264."""
    off = dist - 1
    code = length - 2
    long = code >= 7
    dst[op] = (min(code, 7) << 5) | (off >> 8)
    dst[op + 1] = (code - 7) if long else (off & 0xFF)
    dst[op + 2] = off & 0xFF
    return op + 2 + long


@nb.njit(cache=True, nogil=True)
def encode_rows(w, raw, n, dst, probe):
    """LZF-encodes the first ``n`` elements of ``w`` (uint8/16/32/64; ``raw`` is the same memory as bytes),
    matching each element only against the one before it, a whole element at a time.

    For element ``e`` with ``d = w[e] ^ w[e - 1]`` (little-endian bytes): ``d == 0`` continues (or starts)
    a back-reference at distance one element; otherwise a running reference ends before ``e``, the bytes of
    ``e`` up to its highest differing one (``hi = (d > 0xFF) + (d > 0xFFFF) + ...``, no loop) are
    literals and the equal bytes above it start the next reference. A reference shorter than 3 bytes stays
    literal. On a sorted timestamp this is one XOR, seven compares and two short tokens per distinct
    element; a repeated value of any width becomes one long reference. ``dst`` needs 8 bytes of slack past
    :func:`max_encoded` (a literal of up to 8 bytes is copied whole).

    ``probe``, the result and ``dst``'s size as in :func:`encode`.
    """
    size = raw.size // w.size if w.size else 1  # bytes per element
    nb_ = n * size
    op = 0
    lit = 0  # first byte not yet written
    mstart = -1  # first byte of the running reference, -1: none
    checked = probe <= 0
    zero = np.uint64(0)
    for e in range(1, n):
        d = np.uint64(w[e]) ^ np.uint64(w[e - 1])
        base = e * size
        if d == zero:
            if mstart < 0:
                mstart = base
            continue
        if not checked and base >= probe:
            if op + (base - lit) + (base - lit) // MAX_LIT >= base - (base >> 5):
                return -1
            checked = True
        hi = ((d > np.uint64(0xFF)) + (d > np.uint64(0xFFFF)) + (d > np.uint64(0xFFFFFF))
              + (d > np.uint64(0xFFFFFFFF)) + (d > np.uint64(0xFFFFFFFFFF)) + (d > np.uint64(0xFFFFFFFFFFFF))
              + (d > np.uint64(0xFFFFFFFFFFFFFF)))
        if (mstart >= 0) & (base - mstart >= 3):  # no short-circuit: one branch, predictable per column
            k = mstart - lit
            if 0 < k <= 8 and lit + 8 <= raw.size:  # a short literal: one header, 8 bytes copied whole
                dst[op] = k - 1
                for j in range(8):
                    dst[op + 1 + j] = raw[lit + j]
                op += k + 1
            else:
                op = _literals(raw, lit, mstart, dst, op)
            length = base - mstart
            while length > MAX_REF:
                k = MAX_REF if length - MAX_REF >= 3 else length - 3
                op = _ref_flat(dst, op, k, size)
                length -= k
            op = _ref_flat(dst, op, length, size)
            lit = base
        mstart = base + hi + 1 if hi + 1 < size else -1
    if mstart >= 0 and nb_ - mstart >= 3:
        op = _literals(raw, lit, mstart, dst, op)
        op = _refs(dst, op, nb_ - mstart, size)
        lit = nb_
    op = _literals(raw, lit, nb_, dst, op)
    if op >= nb_:
        return -1
    return op


class ChunkColumn:
    """Writes one 1-D chunked dataset with the lzf filter chunk by chunk, encoding each chunk itself.

    ``append`` copies rows into a one-chunk buffer; every full chunk is encoded (:func:`encode` with the
    column's stride) and handed to HDF5 already filtered; ``finish`` pads and writes the last partial
    chunk and sets the dataset's extent to the rows appended. Memory: the buffer and one encoded chunk.
    """

    def __init__(self, dset, *, hashed: bool = False) -> None:
        if dset.dtype.itemsize not in _UINT:
            raise ValueError(f"ChunkColumn needs elements of 1, 2, 4 or 8 bytes, not {dset.dtype}")
        if dset.compression != "lzf" or dset.chunks is None or len(dset.chunks) != 1 or dset.id.get_create_plist().get_nfilters() != 1:
            raise ValueError("ChunkColumn needs a 1-D chunked dataset whose only filter is lzf")
        self.dset = dset
        self.rows = int(dset.chunks[0])
        self.dtype = dset.dtype
        self.buf = np.zeros(self.rows, dtype=self.dtype)
        self.raw = self.buf.view(np.uint8)
        self.words = self.buf.view(_UINT[self.dtype.itemsize])
        self.out = np.empty(max_encoded(self.raw.size), dtype=np.uint8)
        self.stride = min(self.dtype.itemsize, MAX_OFF)
        self.hash_bits = HASH_BITS if hashed else 0
        self.htab = np.zeros(1 << HASH_BITS if hashed else 1, dtype=np.int32)
        self.probe = 0 if hashed else self.raw.size // 8
        self.fill = 0  # rows in the buffer
        self.done = 0  # rows written
        self.chunks = 0  # chunks written
        self.stored = 0  # bytes written, encoded or raw
        self.raw_chunks = 0  # chunks stored raw (did not shrink)
        self.finished = False

    @property
    def n(self) -> int:
        """Rows appended."""
        return self.done + self.fill

    def append(self, arr: np.ndarray) -> None:
        if self.finished:
            raise RuntimeError("ChunkColumn.append after finish")
        i, m = 0, arr.shape[0]
        while i < m:
            k = min(self.rows - self.fill, m - i)
            self.buf[self.fill:self.fill + k] = arr[i:i + k]
            self.fill += k
            i += k
            if self.fill == self.rows:
                self._write()

    def _write(self) -> None:
        if self.hash_bits:
            size = encode(self.raw, self.raw.size, self.out, self.stride, self.htab, self.hash_bits, self.probe)
        else:
            size = encode_rows(self.words, self.raw, self.rows, self.out, self.probe)
        start = self.done
        # grown before the write and never shrunk after: HDF5 reads the edge chunk back to shrink a dataset,
        # and a chunk written directly does not read back reliably before the file is closed
        if self.dset.shape[0] < start + self.fill:
            self.dset.resize((start + self.fill,))
        if size < 0:
            self.dset.id.write_direct_chunk((start,), self.raw, SKIP_FILTER)
            self.stored += self.raw.size
            self.raw_chunks += 1
        else:
            self.dset.id.write_direct_chunk((start,), self.out[:size], 0)
            self.stored += size
        self.chunks += 1
        self.done += self.fill
        self.fill = 0

    def finish(self) -> None:
        """Writes the partial last chunk, padded with its last row; the extent ends at the last row appended."""
        if self.fill and not self.finished:
            self.buf[self.fill:] = self.buf[self.fill - 1]
            self._write()
        self.finished = True
