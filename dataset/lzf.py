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

An encoder is free to choose which matches to emit. liblzf hashes every 3-byte string to find one (about
9 Mev/s on an event chunk's four columns); the kernels here look only where these columns repeat:

* :func:`encode_rows` (x, y, t, target, score): against the element before. A sorted ``int64`` timestamp
  repeats its high bytes one element back and often its whole value; a repeated row or identity repeats
  whole. Per element one XOR and a compare chain, per distinct value two short tokens, each written by one
  unaligned 8-byte store.
* :func:`encode_bits` (p, label): bytes that are all 0 or 1 as groups of 8, each a copy of the last group
  with the same bit pattern (one 2-byte token per 8 bytes: 0.29 of the raw size on random polarity, where
  liblzf reaches 0.50); other bytes against the last position whose next 10 bytes have the same low bits, a
  key rolled one shift per byte (no hash).

Both stop at the format's limits (32-byte literals, 264-byte references, 8192-byte reach). A match is either
checked byte by byte against the input or implied by what was compared (a whole element, an 8-byte group's
pattern of 0/1 bytes), so any input encodes correctly, whatever its structure; they just compress it less
when the structure is absent.

h5py's filter records the chunk size in its ``cd_values[2]`` when the dataset is created and decompresses a
stored chunk as plain LZF bytes, nothing around them (the tests decode our chunks through h5py and through
an LZF decoder written from the format). A chunk that does not shrink is stored raw with the filter's bit set
in the chunk's filter mask (as HDF5 itself does when an optional filter fails), which HDF5 readers honour. A
chunk is always the dataset's full chunk length; the last one is padded with its last row (the dataset's
extent ends before the padding). The extent is set before a chunk is written and never shrunk: shrinking
makes HDF5 read the edge chunk back, and a raw chunk written directly (filter mask 1) failed to read back
before the file was closed (HDF5 2.0.0 through h5py 3.16: "filter returned failure during read"; after
reopening it reads correctly).

Speed and sizes: ``python benchmarks/convert.py`` (docs/formats.md, "``esuav convert``").
"""

from __future__ import annotations

import numba as nb
import numpy as np

MAX_LIT = 32  # bytes in one literal run
MAX_OFF = 8192  # farthest back-reference, bytes
MAX_REF = 264  # longest back-reference, bytes
SKIP_FILTER = 1  # chunk filter mask: the first filter (lzf) was not applied, the bytes are stored raw
PROBE_EVERY = 8  # a column chunk that did not shrink: the next 7 are stored raw untried, the 8th tried again
_UINT = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}  # element views by size


SLACK = MAX_LIT + 8  # spare output bytes the kernels may write past the encoding (whole-run copies)


def max_encoded(nbytes: int) -> int:
    """Output buffer size for ``nbytes`` input bytes: all literals, one header per 32, and :data:`SLACK`;
    a whole number of 8-byte words (:func:`store_view`)."""
    return -(-(nbytes + (nbytes + MAX_LIT - 1) // MAX_LIT + 1 + SLACK) // 8) * 8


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


_ONES = np.uint64(0xFFFFFFFFFFFFFFFF)


def store_view(buf: np.ndarray) -> np.ndarray:
    """The uint64 words that start at every byte of ``buf`` (uint8, at least 16 bytes): ``view[o & 7, o >> 3]``
    is the word at byte ``o`` (< ``buf.size - 8``), an unaligned 8-byte store into ``buf`` at ``o``. Numba reads
    the strides (1, 8) as an unaligned array and stores with byte alignment, which x86 and ARM64 do in one
    instruction."""
    return np.ndarray(shape=(8, buf.size // 8 - 1), dtype=np.uint64, buffer=buf, strides=(1, 8))


@nb.njit(cache=True, nogil=True, inline="always")
def _store(out, op, v, k):
    """Writes the ``k`` low bytes of ``v`` (uint64) at byte ``op`` of ``out`` (a :func:`store_view`) by one
    8-byte store, and returns ``op + k``; the bytes past ``k`` are left to the next store to overwrite."""
    out[op & 7, op >> 3] = v
    return op + k


@nb.njit(cache=True, nogil=True, inline="always")
def _store_literals(raw, start, stop, out, op):
    """Writes ``raw[start:stop]`` as literal runs of at most 32 bytes (header, then the bytes, 8 a store)."""
    while start < stop:
        c = min(stop - start, MAX_LIT)
        op = _store(out, op, np.uint64(c - 1), 1)
        q = start
        while q < start + c:
            L = min(start + c - q, 8)
            v = np.uint64(0)
            for i in range(L):
                v |= np.uint64(raw[q + i]) << np.uint64(8 * i)
            op = _store(out, op, v, L)
            q += L
        start += c
    return op


@nb.njit(cache=True, nogil=True, inline="always")
def _ref_word(length, dist):
    """One back-reference token (``length`` 3..264 bytes, ``dist`` 1..8192) as ``(value, 2 or 3 bytes)``."""
    off = dist - 1
    code = length - 2
    long = code >= 7
    b0 = (min(code, 7) << 5) | (off >> 8)
    b1 = (code - 7) if long else (off & 0xFF)
    b2 = off & 0xFF
    return np.uint64(b0 | (b1 << 8) | (b2 << 16)), 2 + long


@nb.njit(cache=True, nogil=True, _nrt=False)
def encode_rows(w, raw, n, out, pos):
    """LZF-encodes the first ``n`` elements of ``w`` (uint8/16/32/64; ``raw`` is the same memory as bytes),
    matching each element only against the one before it, a whole element at a time.

    A first pass lists the elements that differ from the one before, branch-free (the position is always
    written, the count grows by ``w[e] != w[e - 1]``). The second pass walks that list only: with
    ``d = w[e] ^ w[e - 1]`` (little-endian bytes) and its highest differing byte
    ``hi = (d > 0xFF) + (d > 0xFFFF) + ...`` (compares, no loop), the bytes of a differing element up to ``hi``
    are literals; its bytes above ``hi`` and all the equal
    elements up to the next differing one are one back-reference at distance one element (split in tokens
    of at most 264 bytes; one shorter than 3 bytes stays literal). A literal that is one element's low bytes
    is taken from the element's value, its header included, and written with the reference that follows it
    by 8-byte stores (:func:`_store`), so that consecutive tokens depend on each other only through the output
    position. A sorted timestamp costs one XOR and seven compares per element and two short tokens per
    distinct value; a repeated value of any width is one long reference. ``pos`` (int32, ``n + 1``) is
    scratch.

    ``out`` is :func:`store_view` of a uint8 buffer of :func:`max_encoded` bytes, which receives the tokens.
    Returns the encoded length, or -1 when the encoding would not be shorter than the input (store it raw).
    """
    size = raw.size // w.size if w.size else 1  # bytes per element
    nb_ = n * size
    m = 0
    for e in range(1, n):  # branch-free compaction of the elements that differ from the one before
        pos[m] = e
        m += w[e] != w[e - 1]
    pos[m] = n  # sentinel: the end
    op = 0
    lit = 0  # first byte not yet written
    lit_e = 0  # its element
    mstart = size  # the bytes from here to the next differing element equal those one element back
    short = min(size, 7)
    for j in range(m + 1):
        base = pos[j] * size
        if base - mstart >= 3:
            k = mstart - lit
            if 0 < k <= short:  # one element's low bytes (``lit`` is always an element's start)
                v = np.uint64(w[lit_e]) & (_ONES >> np.uint64(64 - 8 * k))
                op = _store(out, op, (v << np.uint64(8)) | np.uint64(k - 1), k + 1)
            else:
                op = _store_literals(raw, lit, mstart, out, op)
            length = base - mstart
            while length > MAX_REF:
                k = MAX_REF if length - MAX_REF >= 3 else length - 3
                v, c = _ref_word(k, size)
                op = _store(out, op, v, c)
                length -= k
            v, c = _ref_word(length, size)
            op = _store(out, op, v, c)
            lit = base
            lit_e = pos[j]
        if j < m:
            e = pos[j]
            d = np.uint64(w[e]) ^ np.uint64(w[e - 1])
            hi = 0
            if d > np.uint64(0xFF):  # a sorted timestamp: rarely; scattered coordinates: nearly always
                hi = (1 + (d > np.uint64(0xFFFF)) + (d > np.uint64(0xFFFFFF))
                      + (d > np.uint64(0xFFFFFFFF)) + (d > np.uint64(0xFFFFFFFFFF))
                      + (d > np.uint64(0xFFFFFFFFFFFF)) + (d > np.uint64(0xFFFFFFFFFFFFFF)))
            mstart = base + hi + 1
    op = _store_literals(raw, lit, nb_, out, op)
    if op >= nb_:
        return -1
    return op


BIT_KEY = 10  # bytes in the window of encode_bits (one bit each): a table of 2^10 positions


@nb.njit(cache=True, nogil=True, _nrt=False)
def encode_bits(src, n, dst, htab, probe, pattern):
    """LZF-encodes ``src[:n]`` (uint8) for columns of tiny values (polarity, 0/1 labels).

    When every byte is 0 or 1, the input is read as groups of 8 bytes, each named by its bit pattern
    ``pattern[g] = sum_j src[8 g + j] << (7 - j)`` (0..255, computed in a first branch-free pass; ``pattern``
    is int16 scratch of ``n // 8`` entries), and ``htab`` (int32, at least 256 entries, cleared here) holds the
    last group of each pattern. A group whose pattern was seen within the 8192-byte reach is a copy of that
    group: 8 bytes for one 2-byte token (0.25 of the raw size on random bits; liblzf's 3-byte hashing reaches
    0.50); consecutive groups copied from the same distance make one longer reference (runs of 264 bytes in
    3-byte tokens: a constant column shrinks to 1.1 %); other groups and the last ``n % 8`` bytes are
    literals. Per group one table look-up and no data-dependent branch in the common cases, which is what
    makes it fast: a byte-wise match loop mispredicts its exit once per token.

    Other byte values take :func:`_encode_bits_checked` (``htab`` of ``2**BIT_KEY`` entries, any contents).
    ``probe > 0``: give up (-1) when the first ``probe`` bytes have not shrunk by 1/32; the result and
    ``dst``'s size as in :func:`encode_rows`.
    """
    anyb = np.uint8(0)
    for i in range(n):
        anyb |= src[i]
    if anyb > 1:
        return _encode_bits_checked(src, n, dst, htab, probe)
    ng = n // 8
    for g in range(ng):
        q = 8 * g
        pattern[g] = ((src[q] << 7) | (src[q + 1] << 6) | (src[q + 2] << 5) | (src[q + 3] << 4)
                      | (src[q + 4] << 3) | (src[q + 5] << 2) | (src[q + 6] << 1) | src[q + 7])
    for k in range(256):
        htab[k] = -MAX_OFF  # no group yet: out of reach of every group
    op = 0
    lit = 0  # first byte not yet written
    run_dist = 0  # the pending reference: distance (bytes) and length; 0: none
    run_len = 0
    checked = probe <= 0
    for g in range(ng):
        q = 8 * g
        if not checked and q >= probe:
            if op + (q - lit) + (q - lit) // MAX_LIT >= q - (q >> 5):
                return -1
            checked = True
        k = pattern[g]
        dist = 8 * (g - htab[k])
        htab[k] = g
        if dist <= MAX_OFF:
            if dist == run_dist and run_len + 8 <= MAX_REF:
                run_len += 8  # continues the pending reference
            else:
                if run_len:
                    op = _ref(dst, op, run_len, run_dist)
                else:
                    op = _literals(src, lit, q, dst, op)
                run_dist = dist
                run_len = 8
            lit = q + 8
        elif run_len:  # a literal group ends the pending reference
            op = _ref(dst, op, run_len, run_dist)
            run_len = 0
            run_dist = 0
    if run_len:
        op = _ref(dst, op, run_len, run_dist)
    op = _literals(src, lit, n, dst, op)
    if op >= n:
        return -1
    return op


@nb.njit(cache=True, nogil=True, _nrt=False)
def _encode_bits_checked(src, n, dst, htab, probe):
    """:func:`encode_bits` for any byte values: the key rolled one shift per byte, every candidate checked
    byte by byte against the input (``htab`` may hold any contents, another chunk's positions included)."""
    op = 0
    lit = 0
    mask = (1 << BIT_KEY) - 1
    key = 0
    for j in range(min(BIT_KEY, n)):
        key = ((key << 1) | (src[j] & 1)) & mask
    ip = 0
    checked = probe <= 0
    while ip + BIT_KEY < n:
        if not checked and ip >= probe:
            if op + (ip - lit) + (ip - lit) // MAX_LIT >= ip - (ip >> 5):
                return -1
            checked = True
        ref = htab[key]
        htab[key] = ip
        if (0 <= ref < ip and ip - ref <= MAX_OFF and src[ref] == src[ip] and src[ref + 1] == src[ip + 1]
                and src[ref + 2] == src[ip + 2]):
            length = 3
            stop = min(MAX_REF, n - ip)
            while length < stop and src[ip + length] == src[ref + length]:
                length += 1
            op = _literals(src, lit, ip, dst, op)
            op = _ref(dst, op, length, ip - ref)
            end = ip + length
            while ip < end and ip + BIT_KEY < n:  # roll the key over the match, remembering its positions
                key = ((key << 1) | (src[ip + BIT_KEY] & 1)) & mask
                ip += 1
                if ip < end:
                    htab[key] = ip
            ip = end
            lit = ip
        else:
            key = ((key << 1) | (src[ip + BIT_KEY] & 1)) & mask
            ip += 1
    op = _literals(src, lit, n, dst, op)
    if op >= n:
        return -1
    return op


class ChunkColumn:
    """Writes one 1-D chunked dataset with the lzf filter chunk by chunk, encoding each chunk itself.

    ``append`` copies rows into a one-chunk buffer; every full chunk is encoded and handed to HDF5 already
    filtered (``write_direct_chunk``): by :func:`encode_bits` for ``bits=True`` (one-byte columns of tiny
    values), else by :func:`encode_rows`, tried first on the chunk's first eighth unless the column's last
    chunk shrank: a chunk that does not shrink (scattered x, y) is stored raw with the filter skipped, and so
    are the next ``PROBE_EVERY - 1`` chunks of the column, untried.
    ``finish`` pads and writes the last partial chunk. Memory: the buffer, one encoded chunk, the scratch.
    """

    def __init__(self, dset, *, bits: bool = False) -> None:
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
        self.store = store_view(self.out)
        self.pos = np.empty(self.rows + 1, dtype=np.int32)
        self.stride = min(self.dtype.itemsize, MAX_OFF)
        self.hash_bits = BIT_KEY if bits else 0
        self.htab = np.zeros(1 << BIT_KEY if bits else 1, dtype=np.int32)
        self.pattern = np.empty(self.raw.size // 8 + 1 if bits else 1, dtype=np.int16)
        self.fill = 0  # rows in the buffer
        self.skip = 0  # chunks still to store raw without trying (see PROBE_EVERY)
        self.shrank = False  # the column's last chunk encoded shorter than raw (the next skips the head try)
        self.extent = int(dset.shape[0])  # the dataset's length (h5py's shape property costs ~30 us a call)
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
        """Appends rows (1-D, the column's dtype); whole chunks of a contiguous ``arr`` are encoded in place."""
        if self.finished:
            raise RuntimeError("ChunkColumn.append after finish")
        arr = np.ascontiguousarray(arr, dtype=self.dtype)
        i, m = 0, arr.shape[0]
        while i < m:
            if self.fill == 0 and m - i >= self.rows:
                self._write(arr[i:i + self.rows], self.rows)
                i += self.rows
                continue
            k = min(self.rows - self.fill, m - i)
            self.buf[self.fill:self.fill + k] = arr[i:i + k]
            self.fill += k
            i += k
            if self.fill == self.rows:
                self._write(self.buf, self.rows)
                self.fill = 0

    def _write(self, rows: np.ndarray, valid: int) -> None:
        """Encodes one chunk ``rows`` (``self.rows`` long, ``valid`` of them appended) and hands it to HDF5."""
        raw = rows.view(np.uint8)
        size = -1
        if self.hash_bits:
            size = encode_bits(raw, raw.size, self.out, self.htab, 0, self.pattern)
        elif self.skip:  # did not shrink lately: stored raw without trying, tried again every PROBE_EVERY
            self.skip -= 1
        else:
            words = rows.view(_UINT[self.dtype.itemsize])
            head = max(self.rows // 8, min(self.rows, 64))  # a column that does not shrink: seen in 1/8
            if not self.shrank:  # the column's last chunk did not shrink (or none yet): its head first
                probe = encode_rows(words, raw, head, self.store, self.pos)
                self.shrank = 0 <= probe < head * self.dtype.itemsize * 31 // 32
            if self.shrank:
                size = encode_rows(words, raw, self.rows, self.store, self.pos)
                self.shrank = size >= 0
            if not self.shrank:
                self.skip = PROBE_EVERY - 1
        start = self.done
        # grown before the write and never shrunk after: HDF5 reads the edge chunk back to shrink a dataset
        # (see the module docstring)
        if self.extent < start + valid:
            self.extent = start + valid
            self.dset.id.set_extent((self.extent,))
        if size < 0:
            self.dset.id.write_direct_chunk((start,), raw, SKIP_FILTER)
            self.stored += raw.size
            self.raw_chunks += 1
        else:
            self.dset.id.write_direct_chunk((start,), self.out[:size], 0)
            self.stored += size
        self.chunks += 1
        self.done += valid

    def finish(self) -> None:
        """Writes the partial last chunk, padded with its last row; the extent ends at the last row appended."""
        if self.fill and not self.finished:
            self.buf[self.fill:] = self.buf[self.fill - 1]
            self._write(self.buf, self.fill)
            self.fill = 0
        self.finished = True
