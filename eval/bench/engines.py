"""Where benchmark jobs run: this process, a local process pool, or a Ray / Dask cluster.

The job function (:func:`eval.bench.job.run_job`) is a top-level function of plain dicts that writes its own
result file, so every engine runs it unchanged and the tables are the same whichever engine ran it:

* ``local``: ``workers <= 1`` runs the jobs one after the other in this process; ``workers > 1`` uses a
  :class:`concurrent.futures.ProcessPoolExecutor` (spawned workers, one numeric thread each, each exiting
  within a second when the process that started it dies).
* ``ray``: ``ray.remote(run_job)`` tasks; connects to ``RAY_ADDRESS`` when set, else starts a local Ray (no
  dashboard; ``workers`` CPUs when more than 1). A Ray already initialised by the caller is used as it is.
* ``dask``: ``Client.map(run_job, jobs)``; connects to ``DASK_SCHEDULER_ADDRESS`` when set, else starts a
  local cluster of ``workers`` processes.

On a cluster, the dataset folder and the results folder must be on a file system every worker mounts at the
same path (jobs carry absolute paths).
"""

from __future__ import annotations

import os
from typing import Callable

from dataset.errors import EsuavError

ENGINES = ("local", "ray", "dask")


PARENT_POLL_S = 0.5  # how often a local worker checks that the process that started it still runs


def _init_worker(threads: int, parent_pid: int | None = None) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = str(threads)
    if parent_pid is not None:
        _exit_with_parent(parent_pid)


def _exit_with_parent(parent_pid: int) -> None:
    """Ends this worker when ``parent_pid`` is gone (killed, even with SIGKILL, which runs no clean-up there).

    A daemon thread polls the parent's id; when this process has been re-parented (``os.getppid()`` changed)
    the pool that would have sent work or a stop is gone, so the worker exits at once instead of waiting on
    its queue forever. A job file half-written is a temporary the next run removes (:mod:`dataset.atomic`).
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="esuav-parent-watch", daemon=True).start()


def map_jobs(fn: Callable[[dict], dict], jobs: list[dict], *, engine: str = "local", workers: int = 1,
             on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """Runs ``fn(job)`` for every job; returns the results in job order (``on_result`` sees them as they come).

    Raises:
        EsuavError: unknown engine, or Ray / Dask asked for but not installed.
    """
    if engine not in ENGINES:
        raise EsuavError(f"unknown engine {engine!r} (choose from {', '.join(ENGINES)})")
    if workers < 1:
        raise EsuavError(f"--workers must be at least 1, got {workers}")
    out: list[dict | None] = [None] * len(jobs)

    def done(i: int, r: dict) -> None:
        out[i] = r
        if on_result is not None:
            on_result(r)

    if not jobs:
        return []
    if engine == "local" and (workers == 1 or len(jobs) == 1):
        for i, j in enumerate(jobs):
            done(i, fn(j))
    elif engine == "local":
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                                 initializer=_init_worker, initargs=(1, os.getpid())) as pool:
            futs = {pool.submit(fn, j): i for i, j in enumerate(jobs)}
            for f in as_completed(futs):
                done(futs[f], f.result())
    elif engine == "ray":
        try:
            import ray
        except ImportError:
            raise EsuavError("engine 'ray' needs Ray (pip install 'ray[default]')") from None
        if not ray.is_initialized():
            addr = os.environ.get("RAY_ADDRESS")
            # a local Ray: as many CPUs as workers asked for (all of them for the default 1), no dashboard
            local = {} if addr else {"num_cpus": workers if workers > 1 else None, "include_dashboard": False}
            ray.init(address=addr, ignore_reinit_error=True, **local)
        remote = ray.remote(fn)
        refs = {remote.remote(j): i for i, j in enumerate(jobs)}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                done(refs[r], ray.get(r))
    else:
        try:
            from dask.distributed import Client, LocalCluster, as_completed as dask_completed
        except ImportError:
            raise EsuavError("engine 'dask' needs Dask distributed (pip install 'dask[distributed]')") from None
        addr = os.environ.get("DASK_SCHEDULER_ADDRESS")
        cluster = None if addr else LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)
        with Client(addr or cluster) as client:
            futs = client.map(fn, jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futs)}
            for f in dask_completed(futs):
                done(index[f.key], f.result())
        if cluster is not None:
            cluster.close()
    return [r for r in out if r is not None]
