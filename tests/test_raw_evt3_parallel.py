"""Multi-threaded EVT 3.0 decoding (speculative pieces) gives exactly the sequential decoder's events, order and
statistics: on arbitrary word streams cut anywhere, on encoded scenes with wraps and clamping, on the real clip."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from dataset.events import Events
from dataset.raw import evt3
from dataset.raw import evt3_parallel
from dataset.errors import EsuavError
from dataset.raw.evt3_encode import encode_evt3, evt3_header, write_evt3
from dataset.raw.stream import ChunkBuffers
from dataset.readers.prophesee_raw import RawRecording, default_threads

from test_raw_evt3 import assert_same, scene, sparse_words


def random_words(seed: int, n: int = 60_000) -> np.ndarray:
    """Any word order: events before a time base, vectors without a base, TIME_HIGH going back (wraps and
    jitter), TIME_LOW going back, unknown words."""
    rng = np.random.default_rng(seed)
    typ = rng.choice([0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8, 0xA, 0xE, 0xF], n,
                     p=[0.2, 0.45, 0.05, 0.05, 0.05, 0.08, 0.04, 0.02, 0.03, 0.03])
    words = ((typ << 12) | rng.integers(0, 1 << 12, n)).astype(np.uint16)
    words[:50] &= 0x2FFF
    return words


def decode_blocks(words: np.ndarray, *, pieces: int, block: int, cap: int, clamp: bool):
    """Feeds ``words`` in blocks of ``block`` words through the block decoder; returns (events, state, chunks,
    pieces decoded twice)."""
    st = evt3.new_state(clamp=clamp)
    alloc = ChunkBuffers()
    out, n, parts = alloc(cap), 0, []
    with ThreadPoolExecutor(max(1, pieces - 1)) as pool:
        dec = evt3_parallel.Evt3BlockDecoder(pool=pool, pieces=pieces, cap=cap, alloc=alloc)
        for s in range(0, words.size, block):
            ready, out, n, _ = dec.decode(words[s:s + block], out, n, st)
            parts += [Events(a[0][:m].copy(), a[1][:m].copy(), a[2][:m].copy(), a[3][:m].copy()) for a, m in ready]
            for a, _ in ready:
                alloc.hand_over(a)  # copied: reusable (exercises the recycling)
            del ready
    parts.append(Events(out[0][:n], out[1][:n], out[2][:n], out[3][:n]))
    assert all(p.size <= cap for p in parts)
    return Events.concat(parts), st, len(parts), dec.redone


@pytest.fixture
def small_pieces(monkeypatch):
    monkeypatch.setattr(evt3_parallel, "MIN_WORDS_PER_PIECE", 16)


@pytest.mark.parametrize("mix,seed", [("any", 0), ("any", 1), ("any", 2), ("any", 3), ("sparse", 4), ("sparse", 5)])
@pytest.mark.parametrize("clamp", [True, False])
def test_pieces_equal_sequential_on_random_words(small_pieces, mix, seed, clamp):
    """Any word order, and the sparse sky mix (mostly increasing time, so most sub-blocks take the kernel's
    fast pass and the cuts land between ADDR_Y / ADDR_X pairs)."""
    words = random_words(seed) if mix == "any" else sparse_words(seed, 150_000)
    ref, st_ref, _, _ = decode_blocks(words, pieces=1, block=words.size, cap=4096, clamp=clamp)
    rng = np.random.default_rng(seed)
    redone = 0
    for pieces in (2, 3, 4, 7):
        block = int(rng.integers(200, 20_000))
        got, st, n_chunks, r = decode_blocks(words, pieces=pieces, block=block, cap=int(rng.integers(12, 5000)),
                                             clamp=clamp)
        assert_same(got, ref)
        np.testing.assert_array_equal(st, st_ref)  # every counter, the wrap count, the carried state
        assert n_chunks > 1
        redone += r
    # both paths ran: pieces kept (with wrong wrap guesses corrected) and pieces decoded again
    assert redone > 0 if clamp else redone == 0
    assert st_ref[evt3.S_WRAP] > 3 and st_ref[evt3.S_N_BACKSTEP] > 100 and ref.size > 20_000
    if clamp:
        assert st_ref[evt3.S_N_CLAMPED] > 100


def test_piece_without_a_time_base_before_it_is_merged(small_pieces):
    """A cut with no TIME_HIGH before it in the block cannot start a piece: it is decoded with the one before."""
    words = random_words(5, 5_000)
    words[:3000] &= 0x2FFF  # only ADDR_X / ADDR_Y for 3000 words: the first cuts have no time base
    spec = evt3.new_state()
    assert not evt3.speculative_state(words, 1500, evt3.new_state(), spec)
    assert evt3.speculative_state(words, 4000, evt3.new_state(), spec)
    ref, st_ref, _, _ = decode_blocks(words, pieces=1, block=words.size, cap=1000, clamp=True)
    got, st, _, _ = decode_blocks(words, pieces=4, block=words.size, cap=1000, clamp=True)
    assert_same(got, ref)
    np.testing.assert_array_equal(st, st_ref)
    assert st_ref[evt3.S_N_NO_TIME] > 1000


def test_reader_threads_on_an_encoded_scene_and_the_real_clip(tmp_path, small_pieces, real_data):
    path = tmp_path / "scene.raw"
    write_evt3(path, scene(60_000, seed=4), width=1280, height=720)
    for p in (path, real_data / "driving_evt3_1280x720.raw"):
        base = RawRecording(p, threads=1, block_bytes=8192)
        ref = Events.concat(list(base.chunks(3000)))
        for threads in (2, 3):
            rec = RawRecording(p, threads=threads, block_bytes=8192)
            assert_same(Events.concat(list(rec.chunks(3000))), ref)
            assert rec.stats == base.stats
    assert ref.size == 219_596 and base.stats["time_backsteps"] == 9


def test_thread_count_option(monkeypatch, tmp_path):
    monkeypatch.setenv("ESUAV_DECODE_THREADS", "3")
    assert default_threads() == 3
    for bad in ("many", "0", "-2"):
        monkeypatch.setenv("ESUAV_DECODE_THREADS", bad)
        with pytest.raises(EsuavError, match="ESUAV_DECODE_THREADS"):
            default_threads()
    monkeypatch.delenv("ESUAV_DECODE_THREADS")
    assert 1 <= default_threads() <= 2
    path = tmp_path / "s.raw"
    path.write_bytes(evt3_header(1280, 720) + encode_evt3(scene()))
    with pytest.raises(EsuavError, match="threads must be at least 1"):
        RawRecording(path, threads=0)


def test_pieces_without_events(small_pieces):
    """Pieces holding only time and other words (no event) carry the time maximum through unchanged."""
    words = random_words(6, 20_000)
    rng = np.random.default_rng(6)
    quiet = rng.choice([0x6, 0x8, 0xE], 11_000)
    words[9_000:] = ((quiet << 12) | rng.integers(0, 1 << 12, quiet.size)).astype(np.uint16)
    for clamp in (True, False):
        ref, st_ref, _, _ = decode_blocks(words, pieces=1, block=words.size, cap=1000, clamp=clamp)
        got, st, _, _ = decode_blocks(words, pieces=4, block=words.size, cap=1000, clamp=clamp)
        assert_same(got, ref)
        np.testing.assert_array_equal(st, st_ref)


def test_chunk_buffers_reuse_only_what_nobody_holds(tmp_path, real_data):
    pool = ChunkBuffers()
    a = pool(10)
    assert pool(10) is not a  # lent, not handed over yet
    pool.hand_over(a)
    view = a[2][:5]
    assert pool(10) is not a  # a chunk view is still held
    del view
    assert pool(10) is a
    # through the reader: chunks kept by the consumer are never overwritten, dropped ones are recycled
    path = real_data / "driving_evt3_1280x720.raw"
    ref = Events.concat(list(RawRecording(path, threads=1).chunks(50_000)))
    kept = [c for c in RawRecording(path, threads=2, block_bytes=65_536).chunks(7_000)]
    assert_same(Events.concat(kept), ref)
    bases = set()
    for c in RawRecording(path, threads=1, block_bytes=65_536).chunks(7_000):
        bases.add(id(c.t.base))
        del c
    assert len(bases) < 5  # 32 chunks, a few arrays


def test_consumer_stopping_early_leaves_no_read_running(small_pieces, real_data):
    """Breaking out of the chunk loop closes the file only after the read-ahead of the next block finished."""
    path = real_data / "driving_evt3_1280x720.raw"
    ref = Events.concat(list(RawRecording(path, threads=1).chunks(50_000)))
    for stop in (1, 3, 10):
        gen = RawRecording(path, threads=2, block_bytes=4096).chunks(2_000)
        got = [c for _, c in zip(range(stop), gen)]
        gen.close()
        assert_same(Events.concat(got), ref.slice(0, sum(c.size for c in got)))
