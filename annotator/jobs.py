"""Background jobs (propagation) with progress and cancel; at most one runs at a time."""

from __future__ import annotations

import threading
import traceback
from dataclasses import dataclass, field
from typing import Callable

from dataset.errors import EsuavError


@dataclass
class Job:
    """A running or finished job. ``progress`` in 0..1; ``state`` is running / done / cancelled / failed."""

    name: str
    progress: float = 0.0
    state: str = "running"
    message: str = ""
    cancel_event: threading.Event = field(default_factory=threading.Event)
    finished: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None

    def cancel(self) -> None:
        self.cancel_event.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self.finished.wait(timeout)


class JobRunner:
    """Runs ``fn(job)`` in a thread; a new job cancels and waits for the previous one.

    ``fn`` returns True when it completed and False when it saw ``job.cancel_event`` and stopped.
    ``on_update(job)`` is called on progress (throttled by the caller) and when the job ends.
    """

    def __init__(self, on_update: Callable[[Job], None] | None = None) -> None:
        self.on_update = on_update or (lambda job: None)
        self.current: Job | None = None
        self._lock = threading.Lock()

    def submit(self, name: str, fn: Callable[[Job], bool]) -> Job:
        with self._lock:
            if self.current is not None and not self.current.finished.is_set():
                self.current.cancel()
                self.current.wait()
            job = Job(name)

            def body() -> None:
                try:
                    ok = fn(job)
                    job.state = "done" if ok else "cancelled"
                    if ok:
                        job.progress = 1.0
                except EsuavError as e:
                    job.state, job.message = "failed", str(e)
                except Exception as e:  # reported in the page, never kills the server
                    job.state, job.message = "failed", f"{e.__class__.__name__}: {e}"
                    traceback.print_exc()
                finally:
                    job.finished.set()
                    self.on_update(job)

            job.thread = threading.Thread(target=body, name=f"job-{name}", daemon=True)
            self.current = job
            job.thread.start()
            return job

    def cancel(self) -> bool:
        job = self.current
        if job is None or job.finished.is_set():
            return False
        job.cancel()
        return True

    def busy(self) -> bool:
        return self.current is not None and not self.current.finished.is_set()
