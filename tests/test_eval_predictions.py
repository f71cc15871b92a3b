"""Prediction loading: box projection on hand-made cases, array alignment, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.eventfile import write_event_file
from dataset.events import Events
from eval.predictions import load_prediction

# events: (t, x, y, expected label, expected id) with t0 = 1000 us and 30 Hz frames of 33333.3 us
EVENTS = [
    (1000, 2, 3, 1, 7),  # frame 0, inside [2, 6) x [3, 5)
    (1000, 5, 4, 1, 7),  # centre (5.5, 4.5) inside
    (1000, 6, 4, 0, 0),  # centre 6.5 is past x1 = 6
    (1000, 1, 3, 0, 0),
    (34333, 10, 0, 0, 0),  # d = 33333 us: still frame 0, whose box is elsewhere
    (34334, 10, 0, 1, 8),  # d = 33334 us: frame 1, inside [10, 15) x [0, 5)
    (34334, 14, 4, 1, 8),
    (34334, 15, 4, 0, 0),
    (101000, 12, 2, 0, 0),  # frame 3: no boxes
]


def _gt_events():
    t, x, y, _, _ = (np.array(c) for c in zip(*EVENTS))
    return Events.from_arrays(x, y, t, np.ones(len(t)))


def _project(path):
    ev = _gt_events()
    p = load_prediction(path)
    p.set_origin(int(ev.t[0]))
    b = p.block(0, ev.size, ev)
    return p, b


def test_mot_boxes_projected_onto_events(tmp_path):
    f = tmp_path / "det.txt"
    f.write_text("1, 7, 2, 3, 4, 2, 0.9, -1, -1, -1\n2,8,10,0,5,5,1,-1,-1,-1\n")
    p, b = _project(f)
    assert b.values.tolist() == [e[3] for e in EVENTS]
    assert b.target.tolist() == [e[4] for e in EVENTS]
    assert p.tracks["cx"].tolist() == [4.0, 12.5] and p.tracks["cy"].tolist() == [4.0, 2.5]


def test_fred_coordinates_projected_onto_events(tmp_path):
    f = tmp_path / "coordinates.txt"
    f.write_text("0.033333: 2.0, 3.0, 6.0, 5.0\n0.066667: 15.0, 5.0, 10.0, 0.0\n")
    _, b = _project(f)
    assert b.values.tolist() == [e[3] for e in EVENTS]
    assert b.target.tolist() == [e[3] for e in EVENTS]  # no ids in coordinates.txt: id 1
    g = tmp_path / "interpolated_coordinates.txt"
    g.write_text("0.033333: 2.0, 3.0, 6.0, 5.0, 7\n0.066667: 10, 0, 15, 5, 8\n")
    _, b2 = _project(g)
    assert b2.target.tolist() == [e[4] for e in EVENTS]


def test_bad_box_files(tmp_path):
    f = tmp_path / "bad.txt"
    f.write_text("1, 2, 3\n")
    with pytest.raises(EsuavError, match="needs frame"):
        load_prediction(f)
    g = tmp_path / "bad2.txt"
    g.write_text("0.03: 1, 2\n")
    with pytest.raises(EsuavError, match="x1, y1"):
        load_prediction(g)


def test_arrays_and_event_files(tmp_path):
    ev = _gt_events()
    n = ev.size
    s = np.linspace(0, 1, n).astype(np.float32)
    np.save(tmp_path / "s.npy", s)
    p = load_prediction(tmp_path / "s.npy")
    assert p.kind == "scores" and p.threshold == 0.9 and p.n_events == n
    np.testing.assert_array_equal(p.block(2, 5, ev.slice(2, 5)).values, s[2:5])
    np.savez(tmp_path / "l.npz", labels=(s > 0.5), target=np.arange(n))
    p = load_prediction(tmp_path / "l.npz")
    assert p.kind == "labels" and p.threshold == 1.0 and p.has_target
    with pytest.raises(EsuavError, match="row-aligned"):
        load_prediction(tmp_path / "s.npy").check_length(n + 1, "gt.h5")
    np.savez(tmp_path / "none.npz", foo=s)
    with pytest.raises(EsuavError, match="no score or label"):
        load_prediction(tmp_path / "none.npz")
    # event file prediction whose events differ from the ground truth's
    other = Events(ev.x.copy(), ev.y.copy(), ev.t.copy(), ev.p)
    other.x[4] += 1
    write_event_file(tmp_path / "p.h5", other, width=20, height=10, score=s)
    p = load_prediction(tmp_path / "p.h5")
    with pytest.raises(EsuavError, match="event 4 differs"):
        p.block(0, n, ev)
    assert load_prediction(tmp_path / "p.h5", check="count").block(0, n, ev).values.shape == (n,)
    write_event_file(tmp_path / "nolabels.h5", ev, width=20, height=10)
    with pytest.raises(EsuavError, match="no labels/label"):
        load_prediction(tmp_path / "nolabels.h5")
    with pytest.raises(EsuavError, match="no such"):
        load_prediction(tmp_path / "missing.h5")
