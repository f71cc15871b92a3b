"""``run_bench``: detectors x sequences -> per-sequence result files -> the paper's tables.

Results folder::

    RESULTS_DIR/
      runs/<detector>/<sequence>.json       one result per job, written atomically (resume points)
      runs/<detector>/<sequence>.pred.h5    the prediction (kept unless keep_predictions=False)
      tables/{detection,tracking,ablation,speed,per_sequence}.{md,csv,json}
      tables.md                             every table in one page
      bench.json                            the run's configuration and the pooled metrics per detector

Metrics are pooled over all sequences from the per-sequence counts (never averaged over sequences): EV-UAV
pools Pd, Fa, Acc and IoU over every event of the test set, and MOTA / IDF1 / Rcll / Prcn of a set of
sequences follow from the summed MOT counts, as motmetrics' "OVERALL" row does. The tables are built from the
result files alone, so a resumed run and an uninterrupted one give the same tables.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from dataset.atomic import remove_temporaries, write_json, write_text
from dataset.build.layout import find_sequences
from dataset.errors import EsuavError
from eval.bench import tables as T
from eval.bench.detectors import (ABLATION, DEFAULT_DETECTORS, DetectorSpec, asumot_available,
                                  parse_detectors)
from eval.bench.engines import map_jobs
from eval.bench.job import RESULT_VERSION, load_result

DEFAULT_EVAL: dict = {}
TABLE_NAMES = ("detection", "tracking", "ablation", "speed", "per_sequence")


@dataclass
class BenchResult:
    """What :func:`run_bench` did: the results (job order), the tables, and how many jobs were resumed."""

    results: list[dict]
    tables: dict[str, T.Table]
    pooled: dict[str, dict]
    resumed: int = 0
    skipped: list[str] = field(default_factory=list)


def _job_key(spec: DetectorSpec, labels: Path, eval_options: dict) -> str:
    st = labels.stat()
    blob = json.dumps({"v": RESULT_VERSION, "detector": spec.key(), "eval": eval_options,
                       "labels": [st.st_size, st.st_mtime_ns]}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def spec_eval_defaults(spec: DetectorSpec) -> dict:
    """Evaluation options a detector's output needs: ASUMOT's ``labels/label`` is its decision (promotion at
    tau_y plus UAV-track membership; its ``labels/score``, the verifier's confidence, cut at 0.9 would be
    another operating point, docs/detector.md), so its rows evaluate ``field="label"``; other detectors use the evaluator's default (scores at the
    threshold when present). Explicit evaluation options override these."""
    return {"field": "label"} if spec.kind == "asumot" else {}


def make_jobs(dataset_dir: str | os.PathLike, out_dir: str | os.PathLike, specs: list[DetectorSpec], *,
              eval_options: dict | None = None, keep_predictions: bool = True, sequences: list[str] | None = None,
              threads: int | None = None) -> list[dict]:
    """The job dicts of a benchmark (detector-major order), see :mod:`eval.bench.job`."""
    eval_options = dict(eval_options or DEFAULT_EVAL)
    seqs = [s for s in find_sequences(dataset_dir) if s.labels is not None]
    if sequences:
        names = {s.name for s in seqs}
        missing = [n for n in sequences if n not in names]
        if missing:
            raise EsuavError(f"no sequence {', '.join(missing)} with labels.h5", path=dataset_dir)
        seqs = [s for s in seqs if s.name in set(sequences)]
    if not seqs:
        raise EsuavError("no sequence with labels.h5 found", path=dataset_dir)
    out = Path(out_dir).resolve()
    jobs = []
    for spec in specs:
        ev = {**spec_eval_defaults(spec), **eval_options}
        for s in seqs:
            d = out / "runs" / _safe(spec.name)
            jobs.append({"sequence": s.name, "labels": str(s.labels.resolve()), "detector": spec.to_dict(),
                         "eval": ev, "pred": str(d / f"{_safe(s.name)}.pred.h5"),
                         "result": str(d / f"{_safe(s.name)}.json"), "key": _job_key(spec, s.labels, ev),
                         "keep_pred": keep_predictions, "threads": threads})
    return jobs


def _clean_partials(out: Path) -> None:
    """Removes temporary files a killed run left behind (``.<name>.<pid>-<random>.part``, see dataset.atomic)."""
    remove_temporaries(out / "runs")


def run_bench(dataset_dir: str | os.PathLike, out_dir: str | os.PathLike, *,
              detectors: list[str] | list[DetectorSpec] | None = None, workers: int = 1, engine: str = "local",
              eval_options: dict | None = None, keep_predictions: bool = True,
              sequences: list[str] | None = None, on_result=None) -> BenchResult:
    """Runs every detector on every sequence (resuming finished jobs), then writes the tables.

    Args:
        dataset_dir: the dataset folder (``<sequence>/labels.h5``; see :mod:`dataset.build.layout`).
        out_dir: the results folder (created when missing).
        detectors: names (see :mod:`eval.bench.detectors`) or specs; None: the default set, without the
            ASUMOT rows when the detector is not installed.
        workers: parallel jobs (``engine="local"``: processes).
        engine: ``local``, ``ray`` or ``dask`` (:mod:`eval.bench.engines`).
        eval_options: options of the evaluator (bin, threshold, Fa variant, ...), recorded in the job keys.
        keep_predictions: keep each ``.pred.h5``.
        sequences: only these sequences (default: all).
        on_result: callback ``f(result)`` as each job finishes.
    """
    skipped: list[str] = []
    if detectors is None:
        names = [d for d in DEFAULT_DETECTORS if asumot_available() or not d.startswith(("asumot", "blob"))]
        skipped = [d for d in DEFAULT_DETECTORS if d not in names]
        specs = parse_detectors(names)
    elif detectors and isinstance(detectors[0], DetectorSpec):
        specs = list(detectors)
    else:
        specs = parse_detectors(detectors)
    out = Path(out_dir)
    # the jobs first: a bad dataset folder or sequence name is an error before anything is created
    jobs = make_jobs(dataset_dir, out, specs, eval_options=eval_options, keep_predictions=keep_predictions,
                     sequences=sequences, threads=1 if workers > 1 else None)
    out.mkdir(parents=True, exist_ok=True)
    _clean_partials(out)
    from eval.bench.job import run_job

    results = map_jobs(run_job, jobs, engine=engine, workers=workers, on_result=on_result)
    resumed = sum(1 for r in results if r.get("resumed"))
    stored = [load_result(j["result"], j["key"]) for j in jobs]  # the tables come from the files alone
    stored = [r for r in stored if r is not None]
    tables, pooled = build_tables(stored, specs)
    write_tables(out, tables)
    write_json(out / "bench.json", {"dataset": str(Path(dataset_dir).resolve()), "engine": engine,
                                    "workers": workers, "eval": eval_options or DEFAULT_EVAL,
                                    "detectors": [s.to_dict() for s in specs], "skipped": skipped,
                                    "jobs": len(jobs), "pooled": pooled})
    return BenchResult(results, tables, pooled, resumed, skipped)


def pool_results(results: list[dict]) -> dict:
    """Pooled metrics of one detector's result dicts (see the module docstring)."""
    from eval.bench.evaluate import pool_detection, pool_tracking

    ok = [r for r in results if r.get("status") == "ok"]
    m: dict = {"sequences": len(ok), "errors": len(results) - len(ok)}
    if ok:
        m.update(pool_detection([r["detection"] for r in ok]).metrics())
        tr = [r["tracking"] for r in ok if r.get("tracking") is not None]
        m.update(pool_tracking(tr) if tr and len(tr) == len(ok) else
                 {"mota": None, "idf1": None, "recall": None, "precision": None})
        n = sum(r["n_events"] for r in ok)
        timed = [r for r in ok if r.get("seconds") is not None]
        sec = sum(r["seconds"] for r in timed) if timed else None
        m.update(n_events=n, seconds=sec, cpu_seconds=sum(r["cpu_seconds"] for r in timed) if timed else None,
                 events_per_s=sum(r["n_events"] for r in timed) / sec if sec else None)
        g = [r["gflops"] for r in ok if r.get("gflops") is not None]
        m["gflops"] = sum(g) / len(g) if g else None
    return m


def build_tables(results: list[dict], specs: list[DetectorSpec]) -> tuple[dict[str, T.Table], dict[str, dict]]:
    """The tables and the pooled metrics per detector from stored result dicts."""
    by_det: dict[str, list[dict]] = {s.name: [] for s in specs}
    for r in results:
        by_det.setdefault(r["detector"], []).append(r)
    pooled = {s.name: pool_results(by_det[s.name]) for s in specs}
    main = [s for s in specs if s.name not in ABLATION[:-1]]
    det = T.Table("detection", "Detection (event level, pooled over sequences)", T.DETECTION_COLUMNS)
    trk = T.Table("tracking", "Tracking (pooled over sequences)", T.TRACKING_COLUMNS)
    spd = T.Table("speed", "Speed (detector only, pooled over sequences)", T.SPEED_COLUMNS)
    for s in main:
        row = dict(pooled[s.name], method=s.label or s.name, data_format=s.data_format)
        det.rows.append(row)
        trk.rows.append(row)
    for s in specs:
        spd.rows.append(dict(pooled[s.name], method=s.label or s.name))
    abl = T.Table("ablation", "Ablation (pooled over sequences)", T.ABLATION_COLUMNS,
                  notes=["MCC: motion-consistency clustering; MCE: motion-consistency estimation (off: "
                         "linear-regression trigger); MT: the multi-task verifier."])
    for name in (n for n in ABLATION if n in pooled):
        sw = next(x for x in specs if x.name == name).switches
        abl.rows.append(dict(pooled[name], var=ABLATION.index(name) + 1, mcc=sw["use_mcc"], mce=sw["use_mce"],
                             mt=sw["use_mt"]))
    per = T.Table("per_sequence", "Per sequence", T.PER_SEQUENCE_COLUMNS)
    label = {s.name: s.label or s.name for s in specs}
    for s in specs:
        for r in sorted(by_det[s.name], key=lambda r: r["sequence"]):
            row = {"method": label[s.name], "sequence": r["sequence"], "status": r["status"]}
            if r["status"] == "ok":
                row.update(r["metrics"], n_events=r["n_events"], events_per_s=r.get("events_per_s"))
            else:
                row["status"] = f"error: {r.get('error')}"
            per.rows.append(row)
    errors = [f"{r['detector']}/{r['sequence']}: {r.get('error')}" for r in results if r.get("status") != "ok"]
    if errors:
        for t in (det, trk, spd):
            t.notes.append(f"{len(errors)} job(s) failed and are left out; see per_sequence.")
    return {"detection": det, "tracking": trk, "ablation": abl, "speed": spd, "per_sequence": per}, pooled


def write_tables(out: str | os.PathLike, tables: dict[str, T.Table]) -> None:
    """Writes every table as markdown, CSV and JSON under ``out/tables/`` plus ``out/tables.md``."""
    folder = Path(out) / "tables"
    folder.mkdir(parents=True, exist_ok=True)
    for name, t in tables.items():
        write_text(folder / f"{name}.md", T.to_markdown(t))
        write_text(folder / f"{name}.csv", T.to_csv(t))
        write_text(folder / f"{name}.json", T.to_json(t))
    page = ["# Benchmark results", ""] + [T.to_markdown(tables[n]) for n in TABLE_NAMES if n in tables]
    write_text(Path(out) / "tables.md", "\n".join(page))


def _print(r: dict) -> None:
    state = "resumed" if r.get("resumed") else r.get("status")
    extra = f" ({r.get('error')})" if r.get("status") != "ok" else ""
    print(f"  {r['detector']} / {r['sequence']}: {state}{extra}", file=sys.stderr)
