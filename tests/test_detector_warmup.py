"""tracker.detector.warmup: after warm_up(config) a detector of that configuration loads no further Numba kernel
on a cluttered scene with two drones (so a live stream never stalls on a first load), for every variant; without
it the same run does load kernels (the check can fail). Each case runs in a fresh process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys
from numba.core.registry import CPUDispatcher
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.toyscene import toy_scene
from tracker.detector.warmup import warm_up

def loaded():
    n = {}
    for mod in list(sys.modules.values()):
        name = getattr(mod, "__name__", "") or ""
        if name.startswith(("tracker", "dataset")):
            for k, v in list(vars(mod).items()):
                if isinstance(v, CPUDispatcher):
                    n[f"{name}.{k}"] = len(v.overloads)
    return n

cfg = DetectorConfig(**json.loads(sys.argv[1]))
if sys.argv[2] == "warm":
    warm_up(cfg)
sc = toy_scene(seed=5, duration_s=1.0, drones=2, clutter=4, clutter_rate=60_000.0, drone_rate=80_000.0, size=20.0)
det = Detector(width=sc.width, height=sc.height, config=cfg)
before = loaded()
ev = sc.events
for s in range(0, ev.size, 20_000):
    det.process(ev.slice(s, min(s + 20_000, ev.size)))
det.finish()
after = loaded()
print(json.dumps({"new": sorted(k for k in after if after[k] > before.get(k, 0)), "promoted": det.stats.promoted,
                  "mce": det.stats.mce_calls, "uavs": len(det.stats.uav_tracks)}))
"""


def _run(switches: dict, mode: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(switches), mode], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("switches", [{}, {"tiny": True}, {"use_mcc": False}, {"use_mce": False},
                                      {"use_mt": False}], ids=["full", "tiny", "no-mcc", "no-mce", "no-mt"])
def test_after_warm_up_the_detector_loads_no_kernel(switches):
    out = _run(switches, "warm")
    assert out["new"] == []
    assert out["promoted"] > 0 and out["uavs"] > 0  # the run reached the roles whose kernels load late


def test_without_warm_up_the_same_run_loads_kernels():
    out = _run({}, "cold")
    assert len(out["new"]) >= 5, out  # MCE, spawn, verifier, UAV layer, track table load during the stream
