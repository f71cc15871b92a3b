"""EVT 3.0: encoder -> decoder round trip with vectors, wraps and awkward block / chunk boundaries, checked
against an independent word-by-word Python decoder; the real Gen4.1 clip against the README's facts."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.events import Events
from dataset.raw.evt3_encode import encode_evt3, write_evt3
from dataset.readers import open_recording
from dataset.readers.prophesee_raw import RawRecording


def reference_decode(words: np.ndarray) -> Events:
    """Plain-Python EVT 3.0 decoder: wrap when TIME_HIGH drops by >= 2048, no clamping."""
    xs, ys, ts, ps = [], [], [], []
    y = xb = pol = high = low = wrap = 0
    have = False
    for w in words.tolist():
        typ = w >> 12
        if typ == 0x8:
            h = w & 0xFFF
            if have and high - h >= 2048:
                wrap += 1
            high, have = h, True
        elif typ == 0x6:
            low = w & 0xFFF
        elif typ == 0x0:
            y = w & 0x7FF
        elif typ == 0x3:
            xb, pol = w & 0x7FF, (w >> 11) & 1
        elif typ in (0x4, 0x5):
            bits = 12 if typ == 0x4 else 8
            for k in range(bits):
                if have and (w >> k) & 1:
                    xs.append(xb + k); ys.append(y); ps.append(pol)
                    ts.append((wrap << 24) | (high << 12) | low)
            xb += bits
        elif typ == 0x2 and have:
            xs.append(w & 0x7FF); ys.append(y); ps.append((w >> 11) & 1)
            ts.append((wrap << 24) | (high << 12) | low)
    return Events.from_arrays(xs, ys, ts, ps)


def reference_time_stats(words: np.ndarray) -> tuple[int, int]:
    """(TIME_LOW back-steps, largest back-step in us) of a word stream, word by word in plain Python."""
    high = low = wrap = 0
    have = False
    prev = 0
    n_back = max_back = 0
    for w in words.tolist():
        typ = w >> 12
        if typ == 0x8:
            h = w & 0xFFF
            if have and high - h >= 2048:
                wrap += 1
            high, have = h, True
        elif typ == 0x6:
            low = w & 0xFFF
            if have:
                cur = (wrap << 24) | (high << 12) | low
                if cur < prev:
                    n_back += 1
                    max_back = max(max_back, prev - cur)
                prev = cur
    return n_back, max_back


def sparse_words(seed: int, n: int = 60_000) -> np.ndarray:
    """The word mix of a drone against the sky (about 40 % ADDR_Y, 41 % ADDR_X, 19 % TIME_LOW, 0.2 % vector
    words): TIME_LOW mostly increasing in small steps (its 12 bits roll over, and 2 % of them step back by up to
    30 us), TIME_HIGH increasing with 24-bit wraps and occasional jitter back, a few unknown words."""
    rng = np.random.default_rng(seed)
    kinds = [0x0, 0x2, 0x6, 0x8, 0x3, 0x4, 0x5, 0xA]
    typ = rng.choice(kinds, n, p=[0.40, 0.41, 0.1855, 0.002, 0.0008, 0.0007, 0.0007, 0.0003])
    val = rng.integers(0, 1 << 12, n)
    tl = typ == 0x6
    steps = rng.integers(0, 4, tl.sum())
    back = rng.random(tl.sum()) < 0.02
    steps[back] = -rng.integers(1, 31, back.sum())
    val[tl] = np.cumsum(steps) % 4096
    th = typ == 0x8
    hs = rng.integers(0, 300, th.sum())
    hs[rng.random(th.sum()) < 0.05] = -3  # jitter back, not a wrap
    val[th] = np.cumsum(hs) % 4096
    words = ((typ << 12) | val).astype(np.uint16)
    words[(words >> 12) == 0x3] &= 0xFBFF  # VECT_BASE_X below 1024: x stays within 11 bits
    words[:20] &= 0x2FFF  # a head of ADDR_X / ADDR_Y words with no time base yet
    return words


def scene(n: int = 30_000, seed: int = 1) -> Events:
    """Sorted events with dense rows (vector runs), gaps, repeats and two 24-bit wraps (t up to ~40 s)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 40_000_000, n))
    t[5000:9000] = t[5000]  # one timestamp holding a 4000-event burst
    x = rng.integers(0, 1280, n)
    y = rng.integers(0, 720, n)
    p = rng.integers(0, 2, n)
    x[5000:9000] = (np.arange(4000) * 3) % 1280  # gaps of 2 px: vectors with sparse masks
    y[5000:9000] = 7 + np.arange(4000) // 427
    p[5000:9000] = 1
    x[20000:20040] = np.arange(40)  # full masks on one row / time
    y[20000:20040], p[20000:20040], t[20000:20040] = 3, 0, t[20000]
    o = np.lexsort((x, p, y, t))
    return Events.from_arrays(x[o], y[o], t[o], p[o])


def assert_same(a: Events, b: Events) -> None:
    assert a.size == b.size
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def test_encoder_uses_every_word_type():
    words = np.frombuffer(encode_evt3(scene()), "<u2")
    types = set((words >> 12).tolist())
    assert {0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8} <= types
    # the independent decoder gives back exactly the events encoded, including the two wraps
    ev = scene()
    got = reference_decode(words)
    assert_same(got, ev)
    assert int(ev.t[-1]) >> 24 == 2


@pytest.mark.parametrize("block_bytes,chunk", [(1, 12), (3, 13), (4097, 1000), (1 << 16, 25_000), (1 << 24, 1 << 20)])
def test_round_trip_any_boundaries(tmp_path, block_bytes, chunk):
    ev = scene()
    path = tmp_path / "a.raw"
    # stream in uneven chunks, so the encoder's own state crosses chunk edges too
    edges = [0, 1, 2, 777, 5001, 5002, 9000, 17000, ev.size]
    write_evt3(path, (ev.slice(a, b) for a, b in zip(edges, edges[1:])), width=1280, height=720)
    rec = RawRecording(path, block_bytes=block_bytes)
    chunks = list(rec.chunks(chunk))
    assert all(c.size <= chunk for c in chunks)
    assert_same(Events.concat(chunks), ev)
    assert rec.stats["events_clamped"] == 0 and rec.stats["time_backsteps"] == 0


def test_chunk_boundary_inside_vector(tmp_path):
    # 12 events on one row / time encode as VECT_BASE_X + VECT_12; chunks of 12 - 1 slots force the split
    ev = Events.from_arrays(np.arange(100, 124), np.full(24, 5), np.full(24, 1000), np.ones(24))
    path = tmp_path / "v.raw"
    write_evt3(path, ev, width=640, height=480)
    rec = RawRecording(path, block_bytes=5)  # 2.5 words per block: VECT_BASE_X and its masks in different blocks
    words = np.frombuffer(path.read_bytes()[rec.header.size:], "<u2")
    assert [hex(int(v) >> 12) for v in words[-3:]] == ["0x3", "0x4", "0x4"]
    chunks = list(rec.chunks(13))  # the second VECT_12 of the vector starts a new chunk
    assert [c.size for c in chunks] == [12, 12]
    assert_same(Events.concat(chunks), ev)


def test_header_geometry_and_open_recording(tmp_path):
    path = tmp_path / "g.raw"
    write_evt3(path, scene(), width=1280, height=720)
    rec = open_recording(path)
    assert (rec.info.format, rec.info.width, rec.info.height) == ("evt3", 1280, 720)
    assert rec.info.extra["geometry_from"] == "format"


def test_clamp_policy_on_time_low_backstep(tmp_path):
    # words: TH 1, TL 10, ADDR_Y 2, ADDR_X 5, TL 7 (3 us back), ADDR_X 6, TL 12, ADDR_X 7
    w = np.array([0x8001, 0x600A, 0x0002, 0x2005, 0x6007, 0x2006, 0x600C, 0x2007], "<u2")
    path = tmp_path / "b.raw"
    path.write_bytes(b"% evt 3.0\n% geometry 640x480\n% end\n" + w.tobytes())
    base = 1 << 12
    raw = Events.concat(list(RawRecording(path, time_policy="raw").chunks()))
    np.testing.assert_array_equal(raw.t, [base + 10, base + 7, base + 12])
    rec = RawRecording(path)
    got = Events.concat(list(rec.chunks()))
    np.testing.assert_array_equal(got.t, [base + 10, base + 10, base + 12])
    assert rec.stats == {"time_backsteps": 1, "max_backstep_us": 3, "events_clamped": 1, "words_skipped": 0,
                         "events_before_first_time_high": 0}


def test_wrap_only_when_time_high_goes_back(tmp_path):
    # TIME_LOW decreasing (4095 -> 0) with TIME_HIGH going 5 -> 6 is no wrap; TIME_HIGH 0xFFE -> 3 is one
    w = np.array([0x8005, 0x6FFF, 0x2001, 0x8006, 0x6000, 0x2002, 0x8FFE, 0x2003, 0x8003, 0x2004], "<u2")
    path = tmp_path / "w.raw"
    path.write_bytes(b"% evt 3.0\n% format EVT3;height=480;width=640\n" + w.tobytes())
    got = Events.concat(list(RawRecording(path).chunks()))
    np.testing.assert_array_equal(got.t, [(5 << 12) | 4095, 6 << 12, 0xFFE << 12, (1 << 24) | (3 << 12)])


def test_real_driving_clip(real_data):
    path = real_data / "driving_evt3_1280x720.raw"
    rec = open_recording(path)
    assert (rec.info.width, rec.info.height, rec.info.extra["geometry_from"]) == (1280, 720,
                                                                              "plugin_name hal_plugin_gen41_evk3")
    ev = Events.concat(list(rec.chunks(50_000)))
    assert ev.size == 219_596
    assert (int(ev.t.min()), int(ev.t.max())) == (11_718_656, 11_727_457)
    assert int(ev.x.max()) < 1280 and int(ev.y.max()) < 720
    assert bool(np.all(np.diff(ev.t) >= 0))
    # the independent decoder agrees event for event (the clip needs no clamping)
    words = np.frombuffer(path.read_bytes()[rec.header.size:], "<u2")
    assert_same(reference_decode(words), ev)
    assert rec.stats["time_backsteps"] == 9 and rec.stats["events_clamped"] == 0


def any_words(seed: int, n: int = 20_000) -> np.ndarray:
    """Arbitrary word sequences (not only what our encoder writes): events before the first TIME_HIGH, ADDR_X
    and ADDR_Y in any order, vectors without a base, TIME_HIGH jumping back, unknown word types."""
    rng = np.random.default_rng(seed)
    typ = rng.choice([0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8, 0xA, 0xE, 0xF], n,
                     p=[0.2, 0.45, 0.05, 0.05, 0.05, 0.08, 0.04, 0.02, 0.03, 0.03])
    words = ((typ << 12) | rng.integers(0, 1 << 12, n)).astype(np.uint16)
    words[:50] &= 0x2FFF  # a head of ADDR_X / ADDR_Y words with no time base yet
    words[(words >> 12) == 0x3] &= 0xFBFF  # VECT_BASE_X below 1024: x stays within 11 bits
    return words


def decode_in_pieces(words: np.ndarray, rng, *, clamp: bool, cap: int = 4096):
    """Kernel calls on pieces of random size (block boundaries) into arrays of ``cap`` slots; (events, state)."""
    from dataset.raw import evt3

    x, y, t, p = (np.empty(cap, d) for d in (np.uint16, np.uint16, np.int64, np.uint8))
    st = evt3.new_state(clamp=clamp)
    parts, i = [], 0
    while i < words.size:
        j = min(words.size, i + int(rng.integers(1, 3000)))
        k = 0
        while k < j - i:
            k, m = evt3.decode_evt3(words[i:j], k, x, y, t, p, 0, st)
            parts.append(Events(x[:m].copy(), y[:m].copy(), t[:m].copy(), p[:m].copy()))
        i = j
    return Events.concat(parts), st


@pytest.mark.parametrize("mix,seed", [("any", 0), ("any", 1), ("any", 2), ("sparse", 3), ("sparse", 4),
                                      ("sparse", 5)])
def test_kernel_equals_the_reference_on_random_word_streams(mix, seed):
    """Decoded in pieces of random size, the kernel gives exactly the plain-Python decoder's events; with
    clamping, their times raised to the running maximum, and the reference's back-step and clamp counts."""
    from dataset.raw import evt3

    words = any_words(seed) if mix == "any" else sparse_words(seed)
    ref = reference_decode(words)
    ref = Events(ref.x.astype(np.uint16), ref.y.astype(np.uint16), ref.t.astype(np.int64), ref.p.astype(np.uint8))
    rng = np.random.default_rng(seed)
    got, st = decode_in_pieces(words, rng, clamp=False)
    assert_same(got, ref)
    clamped = np.maximum.accumulate(ref.t)
    got, st = decode_in_pieces(words, rng, clamp=True)
    assert_same(got, Events(ref.x, ref.y, clamped, ref.p))
    n_back, max_back = reference_time_stats(words)
    assert (st[evt3.S_N_BACKSTEP], st[evt3.S_MAX_BACK]) == (n_back, max_back)
    assert st[evt3.S_N_CLAMPED] == int(np.count_nonzero(clamped != ref.t))
    assert got.size > 5000 and n_back > 10 and st[evt3.S_N_CLAMPED] > 10
    if mix == "sparse":
        types = words >> 12
        assert 0.39 < np.mean(types == 0x0) < 0.41 and 0.40 < np.mean(types == 0x2) < 0.42
        assert 0.18 < np.mean(types == 0x6) < 0.20 and st[evt3.S_WRAP] >= 1
