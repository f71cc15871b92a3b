"""tracker.detector.smoothing.FixedLagSmoother: the events of a drone before its UAV track starts, and in a gap of
its track, are labelled by a backward blob of the core; nothing outside the lag window, and the same output for
any chunking of the stream."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.events import Events
from tracker.detector.pipeline import detector_blob_params
from tracker.detector.reporting import TABLE_COLUMNS, TrackTable
from tracker.detector.smoothing import FixedLagSmoother, HeldColumns

W, H = 320, 240
FRAME = 33_333.33
V = np.array([120.0, -60.0])     # px/s, the drone's velocity
P0 = np.array([60.0, 180.0])     # px, its position at t = 0


def _scene(seed=3, duration_us=1_000_000):
    """A drone (Gaussian, sigma 1.5 px, ~15 ev/ms) on a straight line and uniform noise (~6 ev/ms); returns events
    and the drone mask."""
    rng = np.random.default_rng(seed)
    n_d, n_n = 15 * duration_us // 1000, 6 * duration_us // 1000
    td = np.sort(rng.integers(0, duration_us, n_d))
    pos = P0 + np.outer(td * 1e-6, V) + rng.normal(0.0, 1.5, (n_d, 2))
    tn = rng.integers(0, duration_us, n_n)
    xy = np.concatenate([pos, rng.uniform([0, 0], [W - 1, H - 1], (n_n, 2))])
    t = np.concatenate([td, tn])
    drone = np.concatenate([np.ones(n_d, bool), np.zeros(n_n, bool)])
    o = np.argsort(t, kind="stable")
    x = np.clip(np.rint(xy[o, 0]), 0, W - 1).astype(np.uint16)
    y = np.clip(np.rint(xy[o, 1]), 0, H - 1).astype(np.uint16)
    return Events(x, y, t[o].astype(np.int64), rng.integers(0, 2, t.size).astype(np.uint8)), drone[o]


def _row(tt: TrackTable, t_f: int, target: int, *, half=4.0) -> None:
    c = P0 + t_f * 1e-6 * V
    vals = {"t_us": t_f, "target": target, "cx": c[0], "cy": c[1], "x0": c[0] - half, "y0": c[1] - half,
            "x1": c[0] + half, "y1": c[1] + half, "score": 0.9, "vx": V[0], "vy": V[1]}
    for k in TABLE_COLUMNS + ("vx", "vy"):
        tt.rows[k].append(vals[k])


def _run(ev, causal, row_times, chunk, lag_us=300_000, target=5, confirm_us=0):
    """Streams ``ev`` with the causal labels ``causal`` through a smoother whose table gains the row at ``t_f``
    when the stream passes the control step at or after it (as the detector writes them); returns the labels
    and the smoother."""
    tt = TrackTable(frame_us=FRAME, width=W, height=H)
    sm = FixedLagSmoother(tracks=tt, lag_us=lag_us, params=detector_blob_params(), confirm_us=confirm_us)
    outs, pending = [], sorted(row_times)
    for i0 in range(0, ev.t.size, chunk):
        ch = ev.slice(i0, i0 + chunk)
        t_known = int(ch.t[-1]) // 5000 * 5000
        while pending and pending[0] <= t_known:
            _row(tt, pending.pop(0), target)
        lab = causal[i0:i0 + chunk].astype(np.uint8)
        got = sm.push(ch, lab, np.where(lab > 0, target, 0).astype(np.int32), lab.astype(np.float32),
                      t_known=t_known)
        if got is not None:
            outs.append(got)
    got = sm.flush()
    if got is not None:
        outs.append(got)
    t = np.concatenate([o[0].t for o in outs])
    assert np.array_equal(t, ev.t)   # every event comes out once, in order
    return (np.concatenate([o[1] for o in outs]), np.concatenate([o[2] for o in outs]), sm, tt)


def _near(ev, t_s, half=4.0):
    c = P0 + np.outer(ev.t * 1e-6, V)
    return (np.abs(ev.x - c[:, 0]) <= half) & (np.abs(ev.y - c[:, 1]) <= half)


@pytest.mark.parametrize("chunk", [1 << 20, 7_919])
def test_a_new_track_labels_its_drone_back_to_the_lag_and_no_further(chunk):
    ev, drone = _scene()
    t_s = int(round(16 * FRAME))        # the track's first row, ~533 ms; rows every frame from there
    rows = [int(round(k * FRAME)) for k in range(16, 30)]
    causal = drone & (ev.t >= t_s) & _near(ev, t_s)
    label, target, sm, _ = _run(ev, causal, rows, chunk)
    new = (label == 1) & ~causal
    window = (ev.t >= t_s - 300_000) & (ev.t < t_s)
    assert not np.any(new & ~window)                               # nothing outside [t_s - L, t_s)
    assert np.all(label[causal] == 1) and np.all(target[label == 1] == 5)
    assert new[drone & window].mean() > 0.9                        # the drone's events before its track
    assert (~drone[new]).mean() < 0.05                             # almost no noise claimed
    assert sm.segments == 1 and sm.claimed == int(new.sum())


@pytest.mark.parametrize("confirm_us", [0, 100_000])
def test_the_output_does_not_depend_on_the_chunking(confirm_us):
    ev, drone = _scene(seed=5)
    rows = [int(round(k * FRAME)) for k in list(range(5, 9)) + list(range(14, 24))]   # a track with a gap
    causal = drone & _near(ev, 0) & np.isin((ev.t // FRAME).astype(int), [4, 5, 6, 7, 13, 14, 15, 20, 21])
    ref = _run(ev, causal, rows, 1 << 20, confirm_us=confirm_us)
    assert np.any(ref[0] != causal)
    for chunk in (61, 997, 20_011, 65_536):
        got = _run(ev, causal, rows, chunk, confirm_us=confirm_us)
        np.testing.assert_array_equal(got[0], ref[0], err_msg=f"chunk {chunk}")
        np.testing.assert_array_equal(got[1], ref[1], err_msg=f"chunk {chunk}")


def test_held_columns_keep_the_rows_of_a_concatenation_and_a_bounded_buffer():
    """Random appends, in-place writes through the view and pops, against a list of rows kept by concatenation;
    the buffer stays within a constant factor of the rows held (not of all the rows that passed)."""
    rng = np.random.default_rng(11)
    held, ref = HeldColumns(), [np.zeros(0, np.int64), np.zeros(0, np.float32)]
    most, k = 0, 0
    for step in range(400):
        n = int(rng.integers(0, 3_000))
        cols = (np.arange(k, k + n, dtype=np.int64), rng.random(n).astype(np.float32))
        k += n
        held.append(cols)
        ref = [np.concatenate((a, b)) for a, b in zip(ref, cols)]
        most = max(most, len(held))
        v = held.view()
        hit = rng.random(len(held)) < 0.1
        v[1][hit] = -1.0                # writes reach the held rows, as the smoother's claims do
        ref[1][hit] = -1.0
        np.testing.assert_array_equal(v[0], ref[0])
        np.testing.assert_array_equal(v[1], ref[1])
        n_out = int(rng.integers(0, len(held) + 1)) if step % 3 else 0
        out = held.pop(n_out)
        np.testing.assert_array_equal(out[0], ref[0][:n_out])
        np.testing.assert_array_equal(out[1], ref[1][:n_out])
        ref = [a[n_out:] for a in ref]
        assert len(held) == ref[0].size
    cap = held._cols[0].shape[0]
    assert cap <= 2 * most + 3_000 + (1 << 16)
    assert k > 5 * cap                      # so the buffer was reused, not grown to hold every row


def test_a_gap_is_filled_between_the_two_rows_only():
    ev, drone = _scene(seed=8)
    before = [int(round(k * FRAME)) for k in range(3, 9)]     # rows to ~267 ms
    after = [int(round(k * FRAME)) for k in range(15, 25)]    # and again from 500 ms
    causal = drone & _near(ev, 0) & (((ev.t > before[0]) & (ev.t <= before[-1])) | (ev.t >= after[0]))
    label, _, sm, _ = _run(ev, causal, before + after, 1 << 20, lag_us=1_000_000)
    new = (label == 1) & ~causal
    gap = (ev.t > before[-1]) & (ev.t < after[0])
    assert new[drone & gap].mean() > 0.9
    # the first segment claims the drone before its first row; the gap's ends at the previous row
    assert not np.any(new & (ev.t > before[0]) & (ev.t <= before[-1]))
    assert sm.segments == 2


def test_rows_are_added_for_kept_identities_at_the_frames_with_claimed_events():
    ev, drone = _scene()
    rows = [int(round(k * FRAME)) for k in range(16, 30)]
    causal = drone & (ev.t >= rows[0]) & _near(ev, 0)
    label, _, sm, tt = _run(ev, causal, rows, 1 << 20)
    table = tt.table()
    got = sm.add_rows(table)
    added = np.setdiff1d(got["t_us"], table["t_us"])
    # frames t_f = t_s - k frame (k >= 1) after t_s - L (300 ms): their frames hold claimed drone events
    want = np.rint(rows[0] - np.arange(1, 9) * FRAME).astype(np.int64)
    assert np.array_equal(np.sort(added), np.sort(want))
    assert np.all(np.diff(got["t_us"]) >= 0)
    sel = np.isin(got["t_us"], added)
    truth = P0[0] + got["t_us"][sel] * 1e-6 * V[0]
    assert np.max(np.abs(got["cx"][sel] - truth)) < 3.0          # the backward blob's position, px
    # an identity the table does not keep gets no rows
    empty = {k: v[:0] for k, v in table.items()}
    assert sm.add_rows(empty)["t_us"].size == 0


def test_an_identity_not_confirmed_in_time_claims_nothing():
    ev, drone = _scene(seed=9)
    short = [int(round(k * FRAME)) for k in range(12, 15)]   # 67 ms of rows: below a 100 ms confirmation
    causal = drone & (ev.t >= short[0]) & (ev.t <= short[-1]) & _near(ev, 0)
    label, _, sm, _ = _run(ev, causal, short, 50_000, confirm_us=100_000)
    assert np.array_equal(label == 1, causal) and sm.dropped == 1 and sm.segments == 0
    longer = [int(round(k * FRAME)) for k in range(12, 17)]  # 133 ms: confirmed, claims its past
    label, _, sm, _ = _run(ev, causal, longer, 50_000, confirm_us=100_000)
    assert sm.segments == 1 and np.sum((label == 1) & ~causal) > 0.9 * np.sum(drone & (ev.t < short[0]) & (
        ev.t >= short[0] - 300_000))


def test_lag_must_be_positive():
    with pytest.raises(ValueError):
        FixedLagSmoother(tracks=TrackTable(frame_us=FRAME, width=W, height=H), lag_us=0,
                         params=detector_blob_params())
