"""The one-pass recording summary (dataset/summary.py) against numpy on the same events."""

from __future__ import annotations

import numpy as np

from dataset.events import Events
from dataset.raw.evt3_encode import write_evt3
from dataset.readers import open_recording
from dataset.summary import summarize


class _Chunks:
    """A recording stand-in that yields fixed chunks (some empty)."""

    def __init__(self, chunks):
        self._chunks = chunks

    def chunks(self, chunk_size):
        return iter(self._chunks)


def _numpy_summary(ev: Events) -> dict:
    n = ev.size
    gap = None
    if n > 1:
        d = np.diff(ev.t)
        i = int(np.argmax(d))
        gap = (int(d[i]), i + 1, int(ev.t[i]))
    return {"n_events": n, "t_start_us": int(ev.t.min()) if n else None, "t_end_us": int(ev.t.max()) if n else None,
            "n_on": int(np.count_nonzero(ev.p)), "largest_gap": gap}


def test_summary_equals_numpy_on_chunks_in_any_order():
    rng = np.random.default_rng(7)
    chunks = []
    for size in (0, 1, 5000, 0, 37, 120_000, 2):
        t = rng.integers(-5_000_000, 1 << 40, size)  # not sorted, negative times included
        chunks.append(Events.from_arrays(rng.integers(0, 640, size), rng.integers(0, 480, size), t,
                                         rng.integers(0, 2, size)))
    assert summarize(_Chunks(chunks)) == _numpy_summary(Events.concat(chunks))
    assert summarize(_Chunks([Events.empty()])) == {"n_events": 0, "t_start_us": None, "t_end_us": None, "n_on": 0,
                                                      "largest_gap": None}


def test_summary_of_an_encoded_file(tmp_path):
    rng = np.random.default_rng(8)
    n = 50_000
    ev = Events.from_arrays(rng.integers(0, 1280, n), rng.integers(0, 720, n),
                            np.sort(rng.integers(10, 30_000_000, n)), rng.integers(0, 2, n))
    path = tmp_path / "s.raw"
    write_evt3(path, ev, width=1280, height=720)
    got = summarize(open_recording(path), 7_000)
    assert got == _numpy_summary(ev)
    assert got["n_on"] > 20_000 and got["t_end_us"] > 1 << 24  # a wrap in the file
