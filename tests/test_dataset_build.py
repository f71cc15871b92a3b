"""esuav dataset build: manifest counts and hashes, target-size statistics, plots and card, against
independent computations on small hand-made labelled sequences."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from dataset.build import build_dataset, check_dataset, find_sequences
from dataset.build.scan import scan_labels
from dataset.cli import main
from dataset.eventfile import write_event_file
from dataset.events import Events

W, H = 160, 120


def make_sequence(folder, *, seed: int, boxes: dict[int, tuple[int, int, int, int]], n_bg: int = 3000,
                  duration_us: int = 300_000, per_target: int = 1500, recording: bool = True, meta=None):
    """A labelled sequence: background noise plus, per target, events uniform in a fixed box (x0, y0, w, h)."""
    rng = np.random.default_rng(seed)
    xs, ys, ts, labs, tgts = [], [], [], [], []
    xs.append(rng.integers(0, W, n_bg)); ys.append(rng.integers(0, H, n_bg))
    ts.append(rng.integers(0, duration_us, n_bg)); labs.append(np.zeros(n_bg, np.uint8))
    tgts.append(np.zeros(n_bg, np.int32))
    for k, (x0, y0, w, h) in boxes.items():
        xs.append(rng.integers(x0, x0 + w, per_target)); ys.append(rng.integers(y0, y0 + h, per_target))
        ts.append(rng.integers(0, duration_us, per_target)); labs.append(np.ones(per_target, np.uint8))
        tgts.append(np.full(per_target, k, np.int32))
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    x, y = np.concatenate(xs)[order], np.concatenate(ys)[order]
    lab, tgt = np.concatenate(labs)[order], np.concatenate(tgts)[order]
    p = rng.integers(0, 2, t.size)
    ev = Events.from_arrays(x, y, t[order], p)
    folder.mkdir(parents=True, exist_ok=True)
    write_event_file(folder / "labels.h5", ev, width=W, height=H, label=lab, target=tgt)
    if recording:
        write_event_file(folder / "recording.h5", ev, width=W, height=H)
    if meta is not None:
        (folder / "meta.json").write_text(json.dumps(meta))
    return ev, lab, tgt


def brute_sizes(ev: Events, lab, tgt, window_us=33_333, min_events=3):
    """(w, h) per (target, window) by plain Python loops."""
    t0 = int(ev.t[0])
    boxes: dict[tuple[int, int], list[int]] = {}
    for x, y, t, l, k in zip(ev.x.tolist(), ev.y.tolist(), ev.t.tolist(), lab.tolist(), tgt.tolist()):
        if l != 1 or k < 1:
            continue
        key = (k, (t - t0) // window_us)
        b = boxes.setdefault(key, [x, y, x, y, 0])
        b[0], b[1], b[2], b[3], b[4] = min(b[0], x), min(b[1], y), max(b[2], x), max(b[3], y), b[4] + 1
    return sorted((b[2] - b[0] + 1, b[3] - b[1] + 1) for b in boxes.values() if b[4] >= min_events)


@pytest.fixture()
def dataset(tmp_path):
    root = tmp_path / "ds"
    seqs = {
        "seq_a": make_sequence(root / "seq_a", seed=1, boxes={1: (10, 10, 12, 9)},
                               meta={"motion": ["hovering", "abrupt turn"]}),
        "seq_b": make_sequence(root / "seq_b", seed=2, boxes={1: (20, 30, 50, 40), 2: (100, 80, 8, 8)}),
        "seq_c": make_sequence(root / "seq_c", seed=3, boxes={3: (60, 60, 30, 30)}, recording=False,
                               meta={"motion": "hovering, entry/exit"}),
    }
    (root / "notes").mkdir()  # a folder without labels or recording is not a sequence
    return root, seqs


def test_manifest_counts_and_hashes_match_independent_computation(dataset, tmp_path):
    root, seqs = dataset
    res = build_dataset(root, plots=False)
    assert res.problems == []
    m = json.loads((root / "manifest.json").read_text())
    assert [s["name"] for s in m["sequences"]] == ["seq_a", "seq_b", "seq_c"]
    for s in m["sequences"]:
        ev, lab, tgt = seqs[s["name"]]
        assert s["n_events"] == ev.size
        assert s["n_labelled"] == int(lab.sum())
        assert s["duration_s"] == pytest.approx((int(ev.t.max()) - int(ev.t.min())) / 1e6)
        assert s["uav_count"] == len(np.unique(tgt[tgt > 0]))
        assert s["targets"] == {str(k): int((tgt == k).sum()) for k in np.unique(tgt[tgt > 0])}
        packed = np.empty(ev.size, [("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])
        packed["x"], packed["y"], packed["t"], packed["p"] = ev
        assert s["labels"]["events_sha256"] == hashlib.sha256(packed.tobytes()).hexdigest()
        assert s["labels"]["file_sha256"] == hashlib.sha256((root / s["name"] / "labels.h5").read_bytes()).hexdigest()
        if s["name"] == "seq_c":
            assert s["recording"] is None
        else:
            assert s["recording"]["n_events"] == ev.size
            assert s["recording"]["events_sha256"] == s["labels"]["events_sha256"]
            assert s["recording"]["file_sha256"] != s["labels"]["file_sha256"]  # different containers
    assert m["n_events"] == sum(v[0].size for v in seqs.values())
    assert m["sequences"][0]["motion"] == ["hovering", "abrupt turn"]
    assert m["sequences"][2]["motion"] == ["hovering", "entry/exit"]


def test_size_statistics_match_brute_force_and_do_not_depend_on_chunking(dataset):
    root, seqs = dataset
    res = build_dataset(root, plots=False)
    expected = sorted(wh for v in seqs.values() for wh in brute_sizes(*v))
    got = sorted(tuple(r) for r in
                 np.concatenate([scan_labels(root / n / "labels.h5").sizes[:, 2:] for n in seqs]).tolist())
    assert got == expected
    st = res.statistics
    assert st["n_size_samples"] == len(expected)
    small = sum(1 for w, h in expected if w * h < 1024)
    assert st["share_under_32x32"] == pytest.approx(small / len(expected))
    assert 0 < st["share_under_32x32"] < 1  # seq_b's 50x40 target is large, the others small
    assert sum(st["size_histogram"]["counts"]) == len(expected)
    assert st["motion_types"] == {"hovering": 2, "abrupt turn": 1, "entry/exit": 1}
    a = scan_labels(root / "seq_b" / "labels.h5")
    b = scan_labels(root / "seq_b" / "labels.h5", chunk_size=97)
    assert a.stream.events_sha256 == b.stream.events_sha256
    assert np.array_equal(a.sizes, b.sizes)
    assert a.target_events == b.target_events


def test_build_command_writes_plots_card_and_no_partial_files(dataset, capsys):
    root, _ = dataset
    assert main(["dataset", "build", str(root)]) == 0
    for name in ("target_sizes.png", "events_per_sequence.png", "uavs_and_motion.png", "statistics.png"):
        data = (root / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    card = (root / "dataset_card.md").read_text()
    share = json.loads((root / "statistics.json").read_text())["share_under_32x32"]
    assert f"{100 * share:.1f}%" in card
    assert "seq_b" in card and "plots/statistics.png" in card and "found no problem" in card
    assert not list(root.rglob("*.part"))
    # the build's own outputs are not sequences when building again
    assert [s.name for s in find_sequences(root)] == ["seq_a", "seq_b", "seq_c"]
    assert check_dataset(root) == []
    out = capsys.readouterr().out
    assert "3 sequences" in out


def test_build_refuses_a_folder_without_sequences(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["dataset", "build", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "no sequence found" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "empty" / "manifest.json").exists()


def _track(t, cx, cy, half=5.0):
    return dict(t_us=t, target=np.ones_like(t), cx=cx, cy=cy, x0=cx - half, y0=cy - half, x1=cx + half,
                y1=cy + half)


def test_motion_types_derived_from_a_truth_table():
    from dataset.build.motion import motion_from_table

    t = np.arange(0, 1_000_000, 1000)
    # hovers 0.3 s, flies right at 100 px/s, turns 90 deg up at 0.7 s: inside the view all along
    cx = np.where(t < 300_000, 100.0, 100 + (np.minimum(t, 700_000) - 300_000) / 1e4)
    cy = np.where(t < 700_000, 100.0, 100 - (t - 700_000) / 1e4)
    assert motion_from_table(_track(t, cx, cy), width=W * 2, height=H * 2) == ["hovering", "abrupt turn",
                                                                                   "composite"]
    # a straight pass that enters through the left border
    assert motion_from_table(_track(t, t / 1e4, np.full(t.size, 50.0)), width=W, height=H) == [
        "entry/exit", "linear flight"]
    # a slow turn (20 deg) is not abrupt
    ang = np.radians(20) * t / 1e6
    x = 50 + np.cumsum(np.cos(ang)) * 0.1
    y = 50 + np.cumsum(np.sin(ang)) * 0.1
    assert motion_from_table(_track(t, x, y), width=W, height=H) == ["linear flight"]


def test_meta_motion_wins_over_derived_motion(tmp_path):
    from dataset.build import survey

    t = np.arange(0, 300_000, 1000)
    ev = Events.from_arrays(np.full(t.size, 5), np.full(t.size, 5), t, np.zeros(t.size))
    tables = {"gt_drones": _track(t, np.full(t.size, 60.0), np.full(t.size, 60.0))}
    for name in ("derived", "written"):
        (tmp_path / name).mkdir()
        write_event_file(tmp_path / name / "labels.h5", ev, width=W, height=H, tables=tables,
                         label=np.ones(t.size, np.uint8), target=np.ones(t.size, np.int32))
    (tmp_path / "written" / "meta.json").write_text('{"motion": ["composite"]}')
    got = {r.seq.name: r.motion_and_source for r in survey(tmp_path)}
    assert got == {"derived": (["hovering"], "gt_drones"), "written": (["composite"], "meta.json")}
