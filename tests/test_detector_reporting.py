"""tracker.detector.reporting.TrackTable: track confirmation keeps exactly the identities whose rows span at least
min_span_us, with all of their rows (checked against a direct per-identity computation)."""

from __future__ import annotations

import numpy as np

from tracker.detector.reporting import TABLE_COLUMNS, TrackTable


def _table_with(rows) -> TrackTable:
    tt = TrackTable(frame_us=33_333.33, width=640, height=480)
    for t, lab in rows:
        for k in TABLE_COLUMNS:
            tt._rows[k].append({"t_us": t, "target": lab}.get(k, float(lab) + t * 1e-6))
    return tt


def test_confirmation_keeps_the_identities_that_last_with_all_their_rows():
    rng = np.random.default_rng(4)
    rows = []
    for lab in range(1, 30):
        start = int(rng.integers(0, 1_000_000))
        n = int(rng.integers(1, 8))  # 1-7 frames: spans of 0-200 ms
        rows += [(start + 33_333 * k, lab) for k in range(n)]
    order = rng.permutation(len(rows))  # interleaved identities, as several UAVs are written frame by frame
    rows = [rows[i] for i in order]
    tt = _table_with(rows)
    full = tt.table()
    assert full["t_us"].size == len(rows)
    for span in (0, 33_333, 100_000, 150_000):
        got = tt.table(min_span_us=span)
        keep = {lab for lab in {l for _, l in rows}
                if max(t for t, l in rows if l == lab) - min(t for t, l in rows if l == lab) >= span}
        want = [(t, l) for t, l in rows if l in keep]  # every row of a kept identity, in the original order
        assert list(zip(got["t_us"].tolist(), got["target"].tolist())) == want
        assert np.array_equal(got["cx"], np.asarray([float(l) + t * 1e-6 for t, l in want], np.float32))
        assert got["target"].dtype == np.int32 and got["t_us"].dtype == np.int64
    assert 0 < len(set(tt.table(min_span_us=100_000)["target"].tolist())) < 29  # the filter removes some, not all


def test_empty_table_with_confirmation():
    got = TrackTable(frame_us=33_333.33, width=64, height=64).table(min_span_us=100_000)
    assert all(got[k].size == 0 for k in TABLE_COLUMNS)
