"""The Python API and ``esuav eval`` end to end on small event files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import write_event_file
from dataset.events import Events
from eval import count_arrays, evaluate, evaluate_pair

W, H = 64, 48


def scene(seed=0, n=6000, duration_us=1_000_000):
    """Background noise plus two drones moving on straight lines (targets 1 and 2)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, duration_us, n)).astype(np.int64) + 5_000
    x = rng.integers(0, W, n)
    y = rng.integers(0, H, n)
    tg = np.where(rng.random(n) < 0.3, rng.integers(1, 3, n), 0).astype(np.int32)
    s = (t - t[0]) / duration_us
    d1, d2 = tg == 1, tg == 2
    x[d1] = (5 + 40 * s[d1] + rng.integers(0, 3, d1.sum())).astype(int)
    y[d1] = 10 + rng.integers(0, 3, d1.sum())
    x[d2] = 50 + rng.integers(0, 3, d2.sum())
    y[d2] = (40 - 30 * s[d2] + rng.integers(0, 3, d2.sum())).astype(int)
    return Events.from_arrays(x, y, t, rng.integers(0, 2, n)), tg


@pytest.fixture()
def files(tmp_path):
    ev, tg = scene()
    lab = (tg > 0).astype(np.uint8)
    gt = tmp_path / "gt.h5"
    write_event_file(gt, ev, width=W, height=H, label=lab, target=tg)
    rng = np.random.default_rng(1)
    score = np.where(lab == 1, rng.uniform(0.5, 1, lab.size), rng.uniform(0, 0.95, lab.size)).astype(np.float32)
    pred = tmp_path / "pred.h5"
    write_event_file(pred, ev, width=W, height=H, score=score, target=np.where(score >= 0.9, tg, 0))
    return dict(gt=gt, pred=pred, ev=ev, tg=tg, lab=lab, score=score, tmp=tmp_path)


def _json(capsys, *argv):
    assert main(["eval", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_json_matches_counts(files, capsys):
    d = _json(capsys, files["gt"], files["pred"])
    for k in ("pd", "fa", "acc", "iou", "mota", "idf1", "recall", "precision"):
        assert k in d
    ev = files["ev"]
    ref = count_arrays(ev.x, ev.y, ev.t, files["lab"], files["tg"], files["score"], width=W, height=H).metrics()
    for k in ("pd", "fa", "acc", "iou", "fa_evuav_official", "fa_event_rate"):
        assert d[k] == pytest.approx(ref[k])
    assert 0 < d["pd"] <= 1 and 0 < d["iou"] < 1 and d["fa"] > 0
    assert d["sequences"][0]["tracks_source"] == {"gt": "ground truth labels/target",
                                                  "pred": "prediction scores + labels/target"}
    assert 0 < d["mota"] <= 1
    # the official variant and edges are selectable
    d2 = _json(capsys, files["gt"], files["pred"], "--fa", "evuav-official", "--bins", "evuav-official")
    assert d2["fa"] == d2["fa_evuav_official"] != d["fa_evuav_official"]
    # the text form prints the same Pd
    assert main(["eval", str(files["gt"]), str(files["pred"])]) == 0
    assert f"Pd  {100 * d['pd']:.2f} %" in capsys.readouterr().out


def test_perfect_empty_and_all_positive_files(files, capsys):
    ev, tg, lab, tmp = files["ev"], files["tg"], files["lab"], files["tmp"]
    # gzip here, lzf in the ground truth: the stored chunks differ, so check=full compares decoded x, y, t
    write_event_file(tmp / "perfect.h5", ev, width=W, height=H, label=lab, target=tg, compression="gzip")
    d = _json(capsys, files["gt"], tmp / "perfect.h5")
    assert d["pd"] == d["acc"] == d["iou"] == 1.0 and d["fa"] == 0.0
    assert d["mota"] == d["idf1"] == d["recall"] == d["precision"] == 1.0
    # ground truth with labels/label only: one target; the same numbers for a single-drone prediction
    write_event_file(tmp / "label_only.h5", ev, width=W, height=H, label=lab)
    d1 = _json(capsys, tmp / "label_only.h5", tmp / "perfect.h5")
    assert d1["sequences"][0]["tracks_source"]["gt"] == "ground truth labels/label (one target)"
    assert d1["pd"] == d1["iou"] == 1.0 and d1["counts"]["objects"] < d["counts"]["objects"]
    np.save(tmp / "empty.npy", np.zeros(ev.size, np.float32))
    d = _json(capsys, files["gt"], tmp / "empty.npy")
    assert d["pd"] == d["acc"] == d["iou"] == d["fa"] == 0.0
    assert d["mota"] == 0.0 and d["recall"] == 0.0 and d["precision"] is None
    np.save(tmp / "all.npy", np.ones(ev.size, np.uint8))
    d = _json(capsys, files["gt"], tmp / "all.npy")
    assert d["pd"] == d["acc"] == 1.0 and d["fa_event_rate"] == 1.0
    assert d["iou"] == pytest.approx(lab.mean())
    assert d["sequences"][0]["tracks_source"]["pred"] == "prediction labels (one target)"


def test_track_tables_are_preferred(files, capsys):
    ev, tg, lab, tmp = files["ev"], files["tg"], files["lab"], files["tmp"]
    # per-millisecond ground-truth drone table, as synthetic scenes write it
    ms = np.arange(ev.t[0], ev.t[-1] + 1, 1000)
    s = (ms - ev.t[0]) / 1e6
    table = {"t_us": np.concatenate([ms, ms]), "target": np.repeat([1, 2], ms.size),
             "cx": np.concatenate([6 + 40 * s, 51 + 0 * s]), "cy": np.concatenate([11 + 0 * s, 41 - 30 * s])}
    table.update(x0=table["cx"] - 2, y0=table["cy"] - 2, x1=table["cx"] + 2, y1=table["cy"] + 2)
    write_event_file(tmp / "gt_t.h5", ev, width=W, height=H, label=lab, target=tg, tables={"gt_drones": table})
    far = dict(table, cx=table["cx"] + 200.0)  # a predicted track table 200 px off: nothing matches
    write_event_file(tmp / "pred_t.h5", ev, width=W, height=H, label=lab, target=tg, tables={"uav_tracks": far})
    d = _json(capsys, tmp / "gt_t.h5", tmp / "pred_t.h5")
    assert d["sequences"][0]["tracks_source"] == {"gt": "ground truth /tracks/gt_drones",
                                                  "pred": "prediction /tracks/uav_tracks"}
    assert d["recall"] == 0.0 and d["pd"] == 1.0
    d = _json(capsys, tmp / "gt_t.h5", tmp / "pred_t.h5", "--gate-px", "250")
    assert d["recall"] == 1.0 and d["mota"] == 1.0


def test_box_prediction_end_to_end(files, capsys):
    ev, tmp = files["ev"], files["tmp"]
    # one MOT box per frame around drone 1's path: its events are predicted, drone 2's are not
    n_frames = int((ev.t[-1] - ev.t[0]) * 30 // 1_000_000) + 1
    lines = []
    for f in range(n_frames):
        cx = 5 + 40 * (f / 30)
        lines.append(f"{f + 1}, 1, {cx - 3:.3f}, 8, 12, 8, 1, -1, -1, -1")
    (tmp / "det.txt").write_text("\n".join(lines) + "\n")
    d = _json(capsys, files["gt"], tmp / "det.txt")
    assert d["sequences"][0]["tracks_source"]["pred"] == "prediction boxes (mot)"
    assert 0.3 < d["acc"] < 0.7  # about half the UAV events (drone 1)
    assert d["mot_num_switches"] == 0 and d["recall"] == pytest.approx(0.5, abs=0.05)


def test_folders_pool_sequences(files, capsys):
    tmp = files["tmp"]
    (tmp / "G").mkdir()
    (tmp / "P").mkdir()
    parts = []
    for i in range(2):
        ev, tg = scene(seed=10 + i, n=3000 + 1000 * i)
        lab = (tg > 0).astype(np.uint8)
        sc = np.random.default_rng(i).random(ev.size).astype(np.float32)
        write_event_file(tmp / "G" / f"s{i}.h5", ev, width=W, height=H, label=lab, target=tg)
        np.save(tmp / "P" / f"s{i}.npy", sc)
        parts.append(count_arrays(ev.x, ev.y, ev.t, lab, tg, sc, width=W, height=H))
    d = _json(capsys, tmp / "G", tmp / "P")
    ref = (parts[0] + parts[1]).metrics()
    for k in ("pd", "fa", "acc", "iou"):
        assert d[k] == pytest.approx(ref[k])
    r = evaluate([(tmp / "G" / "s0.h5", tmp / "P" / "s0.npy"), (tmp / "G" / "s1.h5", tmp / "P" / "s1.npy")])
    assert r.metrics["mota"] == pytest.approx(d["mota"]) and len(r.sequences) == 2


def test_bad_input_is_a_clear_error(files, capsys):
    ev, tg, lab, tmp = files["ev"], files["tg"], files["lab"], files["tmp"]
    np.save(tmp / "short.npy", np.zeros(ev.size - 1, np.float32))
    assert main(["eval", str(files["gt"]), str(tmp / "short.npy")]) == 2
    assert "row-aligned" in capsys.readouterr().err
    write_event_file(tmp / "shifted.h5", Events(ev.x, ev.y, ev.t + 1, ev.p), width=W, height=H, label=lab)
    assert main(["eval", str(files["gt"]), str(tmp / "shifted.h5")]) == 2
    assert "differs from the ground truth" in capsys.readouterr().err
    write_event_file(tmp / "nolab.h5", ev, width=W, height=H)
    assert main(["eval", str(tmp / "nolab.h5"), str(files["pred"])]) == 2
    assert "no labels/label" in capsys.readouterr().err
    write_event_file(tmp / "empty.h5", Events.empty(), width=W, height=H, label=np.zeros(0, np.uint8))
    with pytest.raises(EsuavError, match="empty sequence"):
        evaluate_pair(tmp / "empty.h5", tmp / "short.npy")
    with pytest.raises(EsuavError, match="unknown Fa variant"):
        evaluate_pair(files["gt"], files["pred"], fa="nope")
