"""The per-sequence benchmark job: run one detector on one sequence, evaluate it, write the result file.

:func:`run_job` takes and returns plain JSON-able dicts and touches only the paths the job names, so it runs
unchanged in this process, in a local process pool, as a Ray task (``ray.remote(run_job)``) or a Dask task
(``client.submit(run_job, job)``); the only requirement on a cluster is that the dataset and the results folder
are on a file system every worker sees. Everything a job computes is deterministic except its timings, so the
tables are identical whichever engine ran the jobs.

A job dict::

    {"sequence": "seq01", "labels": "/data/ds/seq01/labels.h5",
     "detector": DetectorSpec.to_dict(), "eval": {...evaluation options...},
     "pred": "/results/runs/frame/seq01.pred.h5", "result": "/results/runs/frame/seq01.json",
     "key": "...", "keep_pred": true, "threads": 1}

Resumability: the result file is written atomically (temporary name, then rename) as the job's very last
step, and it records the job's ``key`` (a hash of the detector spec, the evaluation options and the labels
file's size and mtime); a job whose result file exists with the same key returns it without recomputing.
"""

from __future__ import annotations

import json
import os
import time

from dataset.atomic import write_json
from dataset.errors import EsuavError

RESULT_FORMAT = "esuav-bench-result"
RESULT_VERSION = 1


def load_result(path: str, key: str | None = None) -> dict | None:
    """The result stored at ``path`` (None when missing, unreadable, or made with another key)."""
    try:
        with open(path, encoding="utf-8") as f:
            r = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(r, dict) or r.get("format") != RESULT_FORMAT:
        return None
    if key is not None and r.get("key") != key:
        return None
    return r


def run_job(job: dict) -> dict:
    """Runs (or resumes) one detector x sequence job; returns its result dict (also written to ``job["result"]``).

    Result keys: ``sequence``, ``detector``, ``key``, ``status`` (``"ok"`` or ``"error"``), ``error``,
    ``n_events``, ``seconds`` (detector wall time), ``cpu_seconds``, ``events_per_s``, ``gflops``,
    ``detection`` (pooled-able counts), ``tracking`` (pooled-able counts or None), ``metrics`` (this
    sequence alone) and ``resumed`` (True when read back from an earlier run; not stored).
    """
    old = load_result(job["result"], job["key"])
    if old is not None and old.get("status") == "ok":
        old["resumed"] = True
        return old
    from eval.bench.detectors import DetectorSpec
    from eval.bench.evaluate import evaluate_pair
    from eval.bench.run_detector import run_detector

    _limit_threads(job.get("threads"))
    spec = DetectorSpec.from_dict(job["detector"])
    base = {"format": RESULT_FORMAT, "format_version": RESULT_VERSION, "sequence": job["sequence"],
            "detector": spec.name, "key": job["key"]}
    os.makedirs(os.path.dirname(job["result"]), exist_ok=True)
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        info = run_detector(spec, job["labels"], job["pred"], sequence=job["sequence"])
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        pred = info.get("pred_path", job["pred"])
        ev = evaluate_pair(job["labels"], pred, **job.get("eval", {}))
    except Exception as e:  # noqa: BLE001 - one failing job must not stop the others; its row says why
        msg = str(e) if isinstance(e, EsuavError) else f"{e.__class__.__name__}: {e}"
        res = dict(base, status="error", error=msg)
        if not isinstance(e, EsuavError):
            import traceback

            res["traceback"] = traceback.format_exc()[-4000:]
        write_json(job["result"], res)
        res["resumed"] = False
        return res
    n = ev["n_events"]
    external = bool(info.get("external"))
    if external:  # imported, not run here: no timing
        seconds = cpu = None
    res = dict(base, status="ok", error=None, n_events=n, seconds=seconds, cpu_seconds=cpu,
               events_per_s=n / seconds if seconds else None, gflops=info.get("gflops"),
               detector_info=info, detection=ev["detection"], tracking=ev["tracking"], metrics=ev["metrics"],
               tracks_source=ev["tracks_source"],
               pred=pred if external else (os.path.basename(pred) if job.get("keep_pred", True) else None))
    if not external and not job.get("keep_pred", True) and os.path.exists(pred):
        os.unlink(pred)
    write_json(job["result"], res)  # last step: its presence marks the job done
    res["resumed"] = False
    return res


def _limit_threads(n) -> None:
    """Caps the threads of the numeric libraries inside a worker (None: leave them)."""
    if not n:
        return
    try:
        import numba

        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    except Exception:
        pass
    try:
        import sys

        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(int(n))
    except Exception:
        pass
