"""esuav bench: tables equal the evaluator's pooled results, per-sequence rows equal `esuav eval`, resuming
after a killed run gives the same tables, the process pool gives the same tables, external predictions."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile
from eval import evaluate
from eval.bench.runner import run_bench

W, H = 320, 240
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Three synthetic scenes (0.3 s, 1-2 drones, clutter), each as recording.raw + labels.h5."""
    from dataset.synth import write_scene

    root = tmp_path_factory.mktemp("bench_ds")
    for i, d in enumerate((1, 2, 1)):
        (root / f"seq{i}").mkdir()
        write_scene(root / f"seq{i}" / "labels.h5", raw_out=root / f"seq{i}" / "recording.raw", seed=(0, 2, 5)[i],
                    duration_s=0.3, drones=d, width=W, height=H)
    (root / "seq1" / "meta.json").write_text('{"motion": ["hovering", "abrupt turn"]}')
    return root


def test_the_synthetic_dataset_is_consistent(dataset):
    from dataset.build import build_dataset

    res = build_dataset(dataset, plots=False)
    assert res.problems == []  # recording.raw and labels.h5 hold the same events, labels consistent
    assert [s["uav_count"] for s in res.manifest["sequences"]] == [1, 2, 1]


@pytest.fixture(scope="module")
def clean_run(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_out")
    res = run_bench(dataset, out, detectors=["oracle", "frame"], workers=1)
    return out, res


def rows(out: Path, name: str) -> list[dict]:
    return json.loads((out / "tables" / f"{name}.json").read_text())["rows"]


TIMING = ("events_per_s", "seconds", "cpu_seconds")


def untimed(rs: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rs]


def test_tables_equal_the_evaluators_pooled_metrics(dataset, clean_run):
    out, res = clean_run
    det, trk = rows(out, "detection"), rows(out, "tracking")
    assert [r["method"] for r in det] == ["Oracle (ground truth)", "Event-frame CC + IoU"]
    for i, name in enumerate(("oracle", "frame")):
        pairs = [(dataset / s / "labels.h5", out / "runs" / name / f"{s}.pred.h5") for s in ("seq0", "seq1", "seq2")]
        ref = evaluate(pairs).metrics
        for k in ("pd", "fa", "acc", "iou"):
            assert det[i][k] == pytest.approx(ref[k], rel=1e-12, abs=1e-15), (name, k)
        for k in ("mota", "idf1", "recall", "precision"):
            assert trk[i][k] == pytest.approx(ref[k], rel=1e-12), (name, k)
    oracle = det[0]
    assert oracle["pd"] == oracle["acc"] == oracle["iou"] == 1.0 and oracle["fa"] == 0.0
    frame = det[1]
    assert 0.2 < frame["acc"] < 1.0 and frame["fa"] > 0  # a real detector: useful but not perfect
    md = (out / "tables" / "detection.md").read_text()
    assert "| Oracle (ground truth) | Labels | 100.0 | 0.000 | 100.0 | 100.0 |" in md
    assert f"{100 * frame['iou']:.1f}" in md
    with open(out / "tables" / "tracking.csv") as f:
        csv_rows = list(csv.DictReader(f))
    assert float(csv_rows[1]["mota"]) == pytest.approx(trk[1]["mota"])


def test_per_sequence_rows_equal_esuav_eval_json(dataset, clean_run, capsys):
    out, _ = clean_run
    per = {(r["method"], r["sequence"]): r for r in rows(out, "per_sequence")}
    assert len(per) == 6
    for seq in ("seq0", "seq2"):
        capsys.readouterr()
        assert main(["eval", str(dataset / seq / "labels.h5"), str(out / "runs" / "frame" / f"{seq}.pred.h5"),
                     "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        row = per[("Event-frame CC + IoU", seq)]
        for k in ("pd", "fa", "acc", "iou", "mota", "idf1", "recall", "precision"):
            assert row[k] == pytest.approx(d[k], rel=1e-12, abs=1e-15), (seq, k)


def test_resume_after_a_killed_run_gives_the_same_tables(dataset, clean_run, tmp_path):
    ref_out, _ = clean_run
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal
        import eval.bench.frame_baseline as fb
        orig, calls = fb.detect_frame, [0]
        def dying(*a, **k):
            calls[0] += 1
            if calls[0] == 14:  # inside the frame baseline's second sequence (10 frames each)
                os.kill(os.getpid(), signal.SIGKILL)
            return orig(*a, **k)
        fb.detect_frame = dying
        from eval.bench.runner import run_bench
        run_bench({str(dataset)!r}, {str(out)!r}, detectors=["oracle", "frame"], workers=1)
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-c", script], env=env, cwd=REPO, capture_output=True, timeout=120)
    assert p.returncode == -9, p.stderr.decode()[-2000:]
    done = sorted(str(f.relative_to(out)) for f in (out / "runs").rglob("*.json"))
    assert done == ["runs/frame/seq0.json", "runs/oracle/seq0.json", "runs/oracle/seq1.json", "runs/oracle/seq2.json"]
    assert list((out / "runs").rglob(".*.part"))  # the killed job's prediction was half written
    assert not (out / "tables").exists()
    mtimes = {f: f.stat().st_mtime_ns for f in (out / "runs").rglob("*.json")}

    res = run_bench(dataset, out, detectors=["oracle", "frame"], workers=1)
    assert res.resumed == 4
    assert all(f.stat().st_mtime_ns == m for f, m in mtimes.items())  # finished jobs were not recomputed
    assert not list(out.rglob(".*.part"))
    for name in ("detection", "tracking", "ablation", "per_sequence"):
        assert untimed(rows(out, name)) == untimed(rows(ref_out, name)), name
    with EventFile(out / "runs" / "frame" / "seq1.pred.h5") as a, \
            EventFile(ref_out / "runs" / "frame" / "seq1.pred.h5") as b:
        assert np.array_equal(a.read_labels("target"), b.read_labels("target"))


def test_process_pool_gives_the_same_tables(dataset, clean_run, tmp_path):
    ref_out, _ = clean_run
    out = tmp_path / "pool"
    res = run_bench(dataset, out, detectors=["oracle", "frame"], workers=2)
    assert res.resumed == 0 and len(res.results) == 6
    for name in ("detection", "tracking", "per_sequence"):
        assert untimed(rows(out, name)) == untimed(rows(ref_out, name)), name


def mot_lines(gt: Path, shift: float) -> str:
    """MOT text boxes (frame, id, left, top, w, h) from each target's labelled events per 33.33 ms frame."""
    with EventFile(gt) as ef:
        ev = ef.read()
        tgt = ef.read_labels("target")
    t0 = int(ev.t[0])
    f = ((ev.t - t0) // (1e6 / 30)).astype(int) + 1
    lines = []
    for fr in np.unique(f):
        for k in np.unique(tgt[(f == fr) & (tgt > 0)]):
            m = (f == fr) & (tgt == k)
            x0, y0 = ev.x[m].min() + shift, ev.y[m].min()
            lines.append(f"{fr},{k},{x0},{y0},{ev.x[m].max() - ev.x[m].min() + 1},{ev.y[m].max() - ev.y[m].min() + 1}")
    return "\n".join(lines) + "\n"


def test_external_predictions_take_their_place_in_the_tables(dataset, tmp_path):
    boxes = tmp_path / "boxes"
    boxes.mkdir()
    scores = tmp_path / "scores"
    scores.mkdir()
    (boxes / "gflops.json").write_text('{"gflops": 6.5}')
    rng = np.random.default_rng(0)
    for s in ("seq0", "seq1", "seq2"):
        (boxes / f"{s}.txt").write_text(mot_lines(dataset / s / "labels.h5", shift=2.0))
        with EventFile(dataset / s / "labels.h5") as ef:
            lab = ef.read_labels("label").astype(np.float32)
        np.save(scores / f"{s}.npy", np.clip(lab * 0.95 + rng.normal(0, 0.1, lab.size), 0, 1).astype(np.float32))
    out = tmp_path / "out"
    res = run_bench(dataset, out, detectors=[f"external:boxmethod={boxes}", f"external:scores={scores}/{{sequence}}.npy"])
    det, trk = rows(out, "detection"), rows(out, "tracking")
    for i, pred in enumerate((lambda s: boxes / f"{s}.txt", lambda s: scores / f"{s}.npy")):
        ref = evaluate([(dataset / s / "labels.h5", pred(s)) for s in ("seq0", "seq1", "seq2")]).metrics
        for k in ("pd", "fa", "acc", "iou"):
            assert det[i][k] == pytest.approx(ref[k], rel=1e-12, abs=1e-15)
        for k in ("mota", "idf1", "recall", "precision"):
            assert trk[i][k] == pytest.approx(ref[k], rel=1e-12, nan_ok=True) or trk[i][k] is None
    assert trk[0]["gflops"] == 6.5 and trk[1]["gflops"] is None
    assert det[0]["acc"] > 0.5  # shifted boxes still cover most target events
    assert all(r["status"] == "ok" for r in res.results)
    assert rows(out, "speed")[0]["events_per_s"] is None  # imported, not run: no speed claimed
    assert all(f.exists() for f in boxes.glob("*.txt"))  # external files are never touched


def test_bad_inputs_are_one_line_errors(dataset, tmp_path, capsys):
    assert main(["bench", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "not a dataset folder" in capsys.readouterr().err
    assert main(["bench", str(dataset), "--out", str(tmp_path / "o"), "--detectors", "yolo"]) == 2
    err = capsys.readouterr().err
    assert "unknown detector 'yolo'" in err and len(err.strip().splitlines()) == 1
    assert main(["bench", str(dataset), "--out", str(tmp_path / "o"), "--detectors", "external:x"]) == 2
    assert "external:NAME=PATH" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing created for a bad dataset or detector list
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        assert main(["bench", str(dataset), "--out", str(tmp_path / "o"), "--detectors", "oracle",
                     "--engine", "ray"]) == 2
        assert "needs Ray" in capsys.readouterr().err
    # a missing external file fails that job, not the run: the row says why and the exit status is 1
    assert main(["bench", str(dataset), "--out", str(tmp_path / "o2"), "--detectors",
                 f"external:m={tmp_path}/{{sequence}}.npy"]) == 1
    per = rows(tmp_path / "o2", "per_sequence")
    assert all(r["status"].startswith("error: ") and "no prediction" in r["status"] for r in per)


class _Ref:
    def __init__(self, value):
        self.value = value


class _FakeRay:
    """The slice of Ray's API the engine uses, run in-process (Ray itself is not a dependency)."""

    def __init__(self):
        self.submitted = 0

    def is_initialized(self):
        return False

    def init(self, address=None, ignore_reinit_error=False, **options):
        self.address, self.options = address, options

    def remote(self, fn):
        fake = self

        class Remote:
            def remote(self, job):
                fake.submitted += 1
                return _Ref(fn(job))
        return Remote()

    def wait(self, pending, num_returns=1):
        return pending[-num_returns:], pending[:-num_returns]  # out of order on purpose

    def get(self, ref):
        return ref.value


def test_ray_engine_glue_gives_the_same_tables(dataset, clean_run, tmp_path, monkeypatch):
    ref_out, _ = clean_run
    fake = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    out = tmp_path / "ray"
    res = run_bench(dataset, out, detectors=["oracle", "frame"], engine="ray")
    assert fake.submitted == 6
    assert [(r["detector"], r["sequence"]) for r in res.results] == [
        (d, s) for d in ("oracle", "frame") for s in ("seq0", "seq1", "seq2")]  # job order, whatever the completion
    for name in ("detection", "tracking", "per_sequence"):
        assert untimed(rows(out, name)) == untimed(rows(ref_out, name)), name
