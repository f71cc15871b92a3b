"""EventFileWriter(writer_thread=True): the same file as the plain writer; a failing write aborts cleanly."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.eventfile import EventFileWriter
from dataset.events import Events


def _events(n: int, seed: int = 0) -> Events:
    rng = np.random.default_rng(seed)
    t = 5_000_000 + np.cumsum(rng.choice([0, 1, 3, 40, 2500], size=n))
    return Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n), t, rng.integers(0, 2, n))


def _write(path, ev, label, *, threaded):
    with EventFileWriter(path, width=1280, height=720, labels=("label",), writer_thread=threaded) as w:
        for s in range(0, ev.size, 9_001):
            chunk = Events(*(a[s:s + 9_001].copy() for a in ev))  # fresh arrays, dropped by the caller
            w.append(chunk, label=label[s:s + 9_001])
            del chunk


def test_threaded_writer_gives_the_same_file(tmp_path):
    ev = _events(100_000)
    label = (ev.x % 7 == 0).astype(np.uint8)
    _write(tmp_path / "plain.h5", ev, label, threaded=False)
    _write(tmp_path / "thread.h5", ev, label, threaded=True)
    with h5py.File(tmp_path / "plain.h5") as a, h5py.File(tmp_path / "thread.h5") as b:
        for key in ("events/x", "events/y", "events/t", "events/p", "labels/label", "ms_to_idx"):
            np.testing.assert_array_equal(a[key][()], b[key][()])
        assert dict(a.attrs) == dict(b.attrs)
        assert b["events/t"].shape == (ev.size,)


def test_threaded_write_error_leaves_nothing(tmp_path, monkeypatch):
    calls = []
    real_put = EventFileWriter._put

    def failing_put(self, name, arr, start):
        calls.append(name)
        if len(calls) == 9:  # the third chunk's x
            raise EsuavError("disk full (simulated)")
        real_put(self, name, arr, start)

    monkeypatch.setattr(EventFileWriter, "_put", failing_put)
    ev = _events(60_000, seed=1)
    path = tmp_path / "out.h5"
    with pytest.raises(EsuavError, match="disk full"):
        _write(path, ev, np.zeros(ev.size, np.uint8), threaded=True)
    assert len(calls) >= 9
    assert list(tmp_path.iterdir()) == []  # neither the target nor a temporary
