"""Start-up steps that may take more than a second say so on stderr, with the time they took.

    with slow_step("generating the demo scene"):
        path = demo_recording()

prints ``esuav annotate: generating the demo scene ...`` once the step has run for ``after_s`` (1 s), then every
``every_s`` the time so far, and ``... done in 12.3 s`` at its end; a step that finishes within ``after_s`` prints
nothing.
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager


@contextmanager
def slow_step(label: str, *, prefix: str = "esuav annotate", after_s: float = 1.0, every_s: float = 5.0,
              stream=None):
    stream = stream or sys.stderr
    done = threading.Event()
    t0 = time.monotonic()
    said = [False]

    def watch() -> None:
        if done.wait(after_s):
            return
        said[0] = True
        print(f"{prefix}: {label} ...", file=stream, flush=True)
        while not done.wait(every_s):
            print(f"{prefix}: {label} ... {time.monotonic() - t0:.0f} s", file=stream, flush=True)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    try:
        yield
    finally:
        done.set()
        th.join()
        if said[0]:
            print(f"{prefix}: {label}: done in {time.monotonic() - t0:.1f} s", file=stream, flush=True)
