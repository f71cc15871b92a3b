"""LZF chunks encoded by dataset.lzf: read back bit-exactly through plain h5py (its own lzf filter), checked
against an independent LZF decoder written from the format, for event streams and adversarial columns."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from benchmarks.decode import dense_chunks, tiled
from dataset.errors import EsuavError
from dataset.eventfile import H5_CHUNK, EventFile, EventFileWriter
from dataset.events import Events
from dataset.lzf import BIT_KEY, SKIP_FILTER, ChunkColumn, encode_bits, encode_rows, max_encoded, store_view


def lzf_decode(data: bytes) -> bytes:
    """LZF decoder written from the format (liblzf lzf_d.c semantics), independent of the encoder."""
    out = bytearray()
    i = 0
    while i < len(data):
        c = data[i]
        i += 1
        if c < 32:
            assert i + c + 1 <= len(data), "literal run past the end"
            out += data[i:i + c + 1]
            i += c + 1
            continue
        length = c >> 5
        if length == 7:
            length += data[i]
            i += 1
        dist = ((c & 0x1F) << 8) + data[i] + 1
        i += 1
        assert dist <= len(out), "reference before the start"
        for _ in range(length + 2):
            out.append(out[-dist])
    return bytes(out)


def write_column(path, arr, pieces, *, bits=False, chunk=H5_CHUNK):
    with h5py.File(path, "w") as f:
        d = f.create_dataset("c", (0,), dtype=arr.dtype, chunks=(chunk,), maxshape=(None,), compression="lzf")
        col = ChunkColumn(d, bits=bits)
        for s in range(0, arr.size, pieces):
            col.append(arr[s:s + pieces])
        col.finish()
        assert col.n == arr.size
    return col


def check_column(path, arr, chunk=H5_CHUNK):
    """Reads the column with h5py and, chunk by chunk, with the reference decoder; both must equal ``arr``."""
    with h5py.File(path, "r") as f:
        d = f["c"]
        assert d.compression == "lzf" and d.id.get_create_plist().get_nfilters() == 1
        assert d.id.get_create_plist().get_filter(0)[0] == 32000
        assert d.shape == arr.shape and d.dtype == arr.dtype
        back = d[:]
        np.testing.assert_array_equal(back, arr)
        assert back.tobytes() == arr.tobytes()  # bit-exact, floats included
        masks = []
        for k in range(-(-arr.size // chunk)):
            mask, raw = d.id.read_direct_chunk((k * chunk,))
            data = bytes(raw) if mask & SKIP_FILTER else lzf_decode(bytes(raw))
            assert len(data) == chunk * arr.dtype.itemsize
            rows = arr[k * chunk:(k + 1) * chunk]
            assert data[:rows.nbytes] == rows.tobytes()
            masks.append(mask)
    return masks


def _sorted_t(n, seed, jumps=False):
    rng = np.random.default_rng(seed)
    dt = rng.choice([0, 0, 1, 1, 2, 5], size=n)
    if jumps:  # huge steps: every byte of the timestamp changes now and then
        dt[rng.integers(0, n, 20)] = rng.integers(1 << 20, 1 << 50, 20)
    return (-(1 << 40) + np.cumsum(dt)).astype(np.int64)


COLUMNS = {
    "constant u8": lambda n, r: np.full(n, 1, np.uint8),
    "random bits u8": lambda n, r: r.integers(0, 2, n).astype(np.uint8),
    "random bytes u8": lambda n, r: r.integers(0, 256, n).astype(np.uint8),
    "random u16": lambda n, r: r.integers(0, 65536, n).astype(np.uint16),
    "repeated rows u16": lambda n, r: np.repeat(r.integers(0, 720, n), r.integers(1, 12, n))[:n].astype(np.uint16),
    "sorted t": lambda n, r: _sorted_t(n, int(r.integers(1 << 30))),
    "t with large jumps": lambda n, r: _sorted_t(n, int(r.integers(1 << 30)), jumps=True),
    "random i64": lambda n, r: r.integers(-(1 << 62), 1 << 62, n),
    "constant i64": lambda n, r: np.full(n, -7, np.int64),
    "targets i32": lambda n, r: np.repeat(r.integers(0, 4, n), 500)[:n].astype(np.int32),
    "scores f32": lambda n, r: r.random(n).astype(np.float32),
}


@pytest.mark.parametrize("name", sorted(COLUMNS))
@pytest.mark.parametrize("bits", [False, True])
def test_adversarial_columns_read_back_exactly(tmp_path, name, bits):
    rng = np.random.default_rng(5)
    chunk = 4096
    for n in (1, 2, chunk - 1, chunk, chunk + 1, 3 * chunk + 17):
        arr = COLUMNS[name](n, rng)
        for pieces in (1000, 2 * chunk + 5):  # through the buffer; whole chunks encoded in place
            path = tmp_path / f"{n}_{pieces}.h5"
            col = write_column(path, arr, pieces=pieces, bits=bits, chunk=chunk)
            masks = check_column(path, arr, chunk)
            assert col.chunks == len(masks)


def test_incompressible_chunks_are_stored_raw_and_constant_ones_shrink(tmp_path):
    rng = np.random.default_rng(1)
    arr = rng.integers(0, 65536, 4 * H5_CHUNK).astype(np.uint16)
    col = write_column(tmp_path / "r.h5", arr, pieces=100_000)
    assert check_column(tmp_path / "r.h5", arr) == [SKIP_FILTER] * 4
    assert col.stored == arr.nbytes
    arr = np.full(4 * H5_CHUNK + 3, 123456789, np.int64)
    col = write_column(tmp_path / "c.h5", arr, pieces=100_000)
    assert check_column(tmp_path / "c.h5", arr) == [0] * 5
    assert col.stored < arr.nbytes / 50  # runs of 264 bytes in 3-byte tokens: 1.1 %


def test_bit_kernel_matches_reference_decoder():
    rng = np.random.default_rng(3)
    for i, src in enumerate((rng.integers(0, 2, 20_000).astype(np.uint8), np.zeros(10_000, np.uint8),
                             rng.integers(0, 3, 5000).astype(np.uint8), np.arange(0, 200, dtype=np.uint8),
                             rng.integers(0, 256, 3000).astype(np.uint8), np.ones(11, np.uint8))):
        dst = np.empty(max_encoded(src.size), np.uint8)
        # a table holding stale positions (another chunk's): candidates are checked, never trusted
        m = encode_bits(src, src.size, dst, rng.integers(-5, 30_000, 1 << BIT_KEY).astype(np.int32), 0,
                        np.empty(src.size // 8, np.int16))
        if i < 3:  # random bits, zeros, three values: must shrink (random bits to about 0.3)
            assert 0 < m < (0.35 if i == 0 else 0.9) * src.size
        if m > 0:
            assert lzf_decode(dst[:m].tobytes()) == src.tobytes()
        else:
            assert i >= 3


def test_bit_kernel_on_zero_one_columns_of_every_shape():
    """The 8-byte group path (bytes all 0 or 1): runs, bursts, lengths off the group size, distances at the
    reach limit, and one stray byte that sends the chunk to the checked path."""
    rng = np.random.default_rng(5)
    labels = np.zeros(65_536, np.uint8)
    for s in rng.integers(0, labels.size - 300, 40):
        labels[s:s + rng.integers(1, 300)] = 1
    period = np.tile(rng.integers(0, 2, 8192).astype(np.uint8), 3)  # each group repeats 8192 bytes back
    stray = rng.integers(0, 2, 9000).astype(np.uint8)
    stray[4444] = 2
    cases = [(labels, 0.05), (np.ones(65_536, np.uint8), 0.02), (np.zeros(8 * 1000 + 3, np.uint8), 0.02),
             (rng.integers(0, 2, 65_536).astype(np.uint8), 0.31), (period, 0.45),
             (rng.integers(0, 2, 8 * 37 + 7).astype(np.uint8), 1.1), (stray, 0.40)]
    for src, most in cases:
        dst = np.empty(max_encoded(src.size), np.uint8)
        htab = rng.integers(-5, 30_000, 1 << BIT_KEY).astype(np.int32)
        m = encode_bits(src, src.size, dst, htab, 0, np.empty(src.size // 8 + 1, np.int16))
        if m < 0:
            assert most > 1  # only the short random column may fail to shrink
            continue
        assert m < most * src.size
        assert lzf_decode(dst[:m].tobytes()) == src.tobytes()


def test_row_kernel_on_noise_and_on_a_constant():
    rng = np.random.default_rng(2)
    w = rng.integers(0, 65536, H5_CHUNK).astype(np.uint16)
    pos = np.empty(w.size + 1, np.int32)
    dst = np.empty(max_encoded(w.nbytes), np.uint8)
    assert encode_rows(w, w.view(np.uint8), w.size, store_view(dst), pos) == -1
    w[:] = 7
    m = encode_rows(w, w.view(np.uint8), w.size, store_view(dst), pos)
    assert 0 < m < 3000 and lzf_decode(dst[:m].tobytes()) == w.tobytes()


def test_column_needs_an_lzf_only_dataset(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as f:
        for opts in (dict(compression="gzip"), dict(compression="lzf", shuffle=True)):
            d = f.create_dataset(str(len(f)), (0,), dtype=np.int64, chunks=(16,), maxshape=(None,), **opts)
            with pytest.raises(ValueError):
                ChunkColumn(d)


def _stream(kind: str, real_data=None) -> Events:
    if kind == "dense":
        return next(dense_chunks(300_000, seed=9))
    if kind == "real":
        import os

        os.environ.setdefault("ESUAV_REAL_DATA", str(real_data))
        return tiled(400_000)
    rng = np.random.default_rng(4)  # sky: scattered events, a few us apart, random polarity
    n = 300_000
    t = 5_000_000 + np.cumsum(rng.choice([0, 0, 1, 1, 2], n))
    return Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n), t, rng.integers(0, 2, n))


@pytest.mark.parametrize("kind", ["sky", "dense", "real"])
def test_event_streams_through_the_writer(tmp_path, request, kind):
    ev = _stream(kind, request.getfixturevalue("real_data") if kind == "real" else None)
    label = (ev.x % 7 == 0).astype(np.uint8)
    target = (label * 2).astype(np.int32)
    score = (ev.y / 720).astype(np.float32)
    files = {}
    for comp in ("lzf", None):
        files[comp] = tmp_path / f"{comp}.h5"
        with EventFileWriter(files[comp], width=1280, height=720, compression=comp,
                             labels=("label", "target", "score")) as w:
            for s in range(0, ev.size, 100_003):
                e = s + 100_003
                w.append(ev.slice(s, e), label=label[s:e], target=target[s:e], score=score[s:e])
    with h5py.File(files["lzf"], "r") as h:  # plain h5py, its own filter
        for k in "xytp":
            assert h["events"][k].compression == "lzf"
            assert h["events"][k][:].tobytes() == getattr(ev, k).tobytes()
        for k, a in (("label", label), ("target", target), ("score", score)):
            assert h["labels"][k][:].tobytes() == a.tobytes()
    with EventFile(files["lzf"]) as f, EventFile(files[None]) as g:
        for a, b in zip(f.read(), ev):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(f.ms_counts()[0], g.ms_counts()[0])
        np.testing.assert_array_equal(f.ms_counts()[1], g.ms_counts()[1])
        t0 = int(ev.t[ev.size // 3])
        assert f.index_range(t0, t0 + 1500) == g.index_range(t0, t0 + 1500)
        assert f.largest_gap() == g.largest_gap()


def test_failure_after_chunks_were_written_leaves_nothing(tmp_path):
    ev = _stream("sky")
    path = tmp_path / "out.h5"
    with pytest.raises(EsuavError):
        with EventFileWriter(path, width=1280, height=720) as w:
            w.append(ev)  # several chunks already handed to HDF5
            bad = ev.slice(0, 10)
            w.append(Events(bad.x, bad.y, bad.t, bad.p))  # time goes back: refused
    assert list(tmp_path.iterdir()) == []


def test_writer_largest_gap_and_refusals_match_brute_force(tmp_path):
    rng = np.random.default_rng(8)
    n = 250_000
    dt = rng.choice([0, 1, 2, 40], n)
    dt[[1000, 70_000, 199_999]] = 9000  # three equal largest gaps: the first one is reported
    ev = Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n), 10 + np.cumsum(dt),
                            rng.integers(0, 2, n))
    with EventFileWriter(tmp_path / "a.h5", width=1280, height=720) as w:
        for s in range(0, n, 65_537):
            w.append(ev.slice(s, s + 65_537))
    d = np.diff(ev.t)
    i = int(np.argmax(d))
    assert w.largest_gap == (int(d[i]), i + 1, int(ev.t[i]))
    t = ev.t.copy()
    t[123_456] = t[123_455] - 1  # one step back inside a chunk
    with pytest.raises(EsuavError, match="timestamps decrease"):
        with EventFileWriter(tmp_path / "b.h5", width=1280, height=720) as w:
            w.append(Events.from_arrays(ev.x, ev.y, t, ev.p))
    with pytest.raises(EsuavError, match="max x 1280"):
        with EventFileWriter(tmp_path / "c.h5", width=1280, height=720) as w:
            x = ev.x.copy()
            x[-1] = 1280
            w.append(Events.from_arrays(x, ev.y, ev.t, ev.p))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5"]
