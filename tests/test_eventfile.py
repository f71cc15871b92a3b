"""The event file: round trip, time-window look-up against brute force, atomic writes, bad input."""

from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.eventfile import EventFile, EventFileWriter, write_event_file
from dataset.events import Events


def _events(n: int, seed: int = 0, t0: int = 12_345_678) -> Events:
    rng = np.random.default_rng(seed)
    # bursty timestamps with repeats and multi-ms gaps, so that empty milliseconds exist
    dt = rng.choice([0, 0, 1, 3, 17, 2500], size=n)
    t = t0 + np.cumsum(dt)
    return Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n), t, rng.integers(0, 2, n))


def test_round_trip_in_chunks_and_labels(tmp_path):
    ev = _events(50_000)
    label = (ev.x < 300).astype(np.uint8)
    target = np.where(label == 1, 3, 0).astype(np.int32)
    path = tmp_path / "a.h5"
    with EventFileWriter(path, width=1280, height=720, labels=("label", "target")) as w:
        for s in range(0, ev.size, 7777):  # chunk edges that do not fall on ms boundaries
            w.append(ev.slice(s, s + 7777), label=label[s:s + 7777], target=target[s:s + 7777])
        w.add_table("uav", {"t_us": np.arange(3), "id": np.array([1, 1, 2])})
    with EventFile(path) as f:
        got = f.read()
        for a, b in zip(got, ev):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
        np.testing.assert_array_equal(f.read_labels("label"), label)
        np.testing.assert_array_equal(f.read_labels("target"), target)
        assert (f.info.width, f.info.height, f.info.n_events) == (1280, 720, ev.size)
        assert f.info.t_start_us == ev.t[0] and f.info.t_end_us == ev.t[-1]
        np.testing.assert_array_equal(f.tables["uav"]["id"], [1, 1, 2])
    with h5py.File(path) as h:  # plain h5py, no plugin, reads everything
        assert h["events/t"].compression == "lzf"


@pytest.mark.parametrize("seed", [1, 2])
def test_window_equals_brute_force(tmp_path, seed):
    ev = _events(30_000, seed)
    path = tmp_path / "w.h5"
    write_event_file(path, ev, width=1280, height=720)
    rng = np.random.default_rng(seed)
    lo, hi = int(ev.t[0]), int(ev.t[-1])
    queries = [(lo - 5000, lo + 10), (hi - 3, hi + 1), (hi + 1, hi + 9000), (lo, lo)]
    queries += [tuple(sorted(rng.integers(lo - 2000, hi + 2000, 2))) for _ in range(200)]
    with EventFile(path) as f:
        for t0, t1 in queries:
            want = np.flatnonzero((ev.t >= t0) & (ev.t < t1))
            i0, i1 = f.index_range(int(t0), int(t1))
            if want.size:
                assert (i0, i1) == (want[0], want[-1] + 1), (t0, t1)
            else:
                assert i0 == i1
            np.testing.assert_array_equal(f.window(int(t0), int(t1)).t, ev.t[want])


def test_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "bad.h5"
    ev = _events(100)
    with pytest.raises(EsuavError, match="outside the 640x480 sensor"):
        with EventFileWriter(path, width=640, height=480) as w:
            w.append(ev)
    assert os.listdir(tmp_path) == []


def test_decreasing_time_rejected(tmp_path):
    ev = _events(100)
    rev = Events(ev.x, ev.y, ev.t[::-1].copy(), ev.p)
    with pytest.raises(EsuavError, match="timestamps decrease"):
        write_event_file(tmp_path / "r.h5", rev, width=1280, height=720)
    assert os.listdir(tmp_path) == []


def test_bad_files(tmp_path):
    with pytest.raises(EsuavError, match="no such file"):
        EventFile(tmp_path / "missing.h5")
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 10)
    with pytest.raises(EsuavError, match="not a readable HDF5"):
        EventFile(tmp_path / "junk.h5")
    with h5py.File(tmp_path / "other.h5", "w") as h:
        h["foo"] = np.arange(3)
    with pytest.raises(EsuavError, match="no events"):
        EventFile(tmp_path / "other.h5")
