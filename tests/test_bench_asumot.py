"""esuav bench with the ASUMOT detector's variants: rows equal the evaluator on their predictions, the ablation
table marks the switches, GFLOPs come from the verifier's FLOPs report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import tracker.detector.cli  # noqa: F401  (the detector's command must be importable)
from eval import evaluate
from eval.bench.runner import run_bench


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from dataset.synth import write_scene

    root = tmp_path_factory.mktemp("asumot_ds")
    (root / "s0").mkdir()
    write_scene(root / "s0" / "labels.h5", seed=1, duration_s=0.3, drones=2, width=320, height=240)
    return root


def _rows(out: Path, name: str) -> list[dict]:
    return json.loads((out / "tables" / f"{name}.json").read_text())["rows"]


def test_blob_and_ablation_rows(dataset, tmp_path):
    out = tmp_path / "out"
    res = run_bench(dataset, out, detectors=["blob", "asumot-no-mt"])
    assert all(r["status"] == "ok" for r in res.results), [r.get("error") for r in res.results]
    det = {r["method"]: r for r in _rows(out, "detection")}
    assert list(det) == ["Blob-level tracker"]  # ablation variants go to the ablation table only
    ref = evaluate([(dataset / "s0" / "labels.h5", out / "runs" / "blob" / "s0.pred.h5")], field="label").metrics
    for k in ("pd", "acc", "iou"):
        assert det["Blob-level tracker"][k] == pytest.approx(ref[k], nan_ok=True)
    abl = _rows(out, "ablation")
    assert [(r["var"], r["mcc"], r["mce"], r["mt"]) for r in abl] == [(2, True, True, False)]
    ref2 = evaluate([(dataset / "s0" / "labels.h5", out / "runs" / "asumot-no-mt" / "s0.pred.h5")], field="label").metrics
    for k in ("mota", "idf1", "recall", "precision"):
        v = abl[0][k]
        assert (v is None and ref2[k] != ref2[k]) or v == pytest.approx(ref2[k])
    speed = {r["method"]: r for r in _rows(out, "speed")}
    assert speed["ASUMOT w/o MT"]["gflops"] == 0.0  # no verifier, no network FLOPs
    assert speed["Blob-level tracker"]["events_per_s"] > 0


def test_full_asumot_reports_the_verifier_gflops(dataset, tmp_path):
    weights = Path(__file__).resolve().parents[1] / "tracker" / "detector" / "weights" / "verifier.pt"
    assert weights.exists(), f"{weights} is not in the repository"
    from eval.bench.job import load_result
    from tracker.detector.verifier_net import flops_per_patch, load_weight_members

    out = tmp_path / "out"
    res = run_bench(dataset, out, detectors=["asumot"])
    r = load_result(str(out / "runs" / "asumot" / "s0.json"))
    assert r["status"] == "ok", r.get("error")
    info = r["detector_info"]
    frames = 0.3e6 / 33_333.33  # the 0.3 s scene (its events span a little less: the tolerance)
    if info["patches"]:
        # the networks the detector loaded, each counted alone
        shipped = sum(flops_per_patch(n) for n in load_weight_members(weights)[0])
        assert r["gflops"] == pytest.approx(shipped * info["patches"] / frames / 1e9, rel=0.15)
    assert _rows(out, "tracking")[0]["gflops"] == pytest.approx(r["gflops"])
    assert res.results[0]["status"] == "ok"


def test_the_smoothed_asumot_row_runs_with_its_lag(dataset, tmp_path):
    import h5py

    out = tmp_path / "out"
    res = run_bench(dataset, out, detectors=["asumot-lag300"])
    assert all(r["status"] == "ok" for r in res.results), [r.get("error") for r in res.results]
    pred = out / "runs" / "asumot-lag300" / "s0.pred.h5"
    with h5py.File(pred) as f:
        assert "lag_us=300000," in str(f.attrs["detector_config"])
    det = {r["method"]: r for r in _rows(out, "detection")}
    ref = evaluate([(dataset / "s0" / "labels.h5", pred)], field="label").metrics
    for k in ("pd", "acc", "iou"):
        assert det["ASUMOT, 300 ms lag (files)"][k] == pytest.approx(ref[k], nan_ok=True)
