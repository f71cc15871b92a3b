"""``esuav convert`` / ``info`` start Numba without scipy.linalg (and ``info`` of a RAW file without h5py); linear
algebra still works afterwards."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from dataset.eventfile import EventFile, write_event_file
from dataset.events import Events

REPO = Path(__file__).resolve().parents[1]

# A fresh interpreter (Numba's CPU target not yet initialised): convert, then info, then linear algebra.
CHILD = """
import json, sys
import numpy as np
from dataset.cli import main
src, out = sys.argv[1:3]
rc_convert = main(["convert", src, out])
rc_info = main(["info", out, "--json"])
linalg_during = "scipy.linalg" in sys.modules
import numba
import scipy.linalg

@numba.njit
def mv(a, b):
    return np.dot(a, b)

a = np.arange(12.0).reshape(3, 4)
b = np.arange(4.0)
print(json.dumps({"rc": [rc_convert, rc_info], "linalg_during": linalg_during,
                  "dot": mv(a, b).tolist(), "dot_numpy": (a @ b).tolist(),
                  "solve": scipy.linalg.solve(np.eye(2) * 2, np.ones(2)).tolist()}))
"""


def test_convert_and_info_skip_scipy_linalg_then_linalg_works(tmp_path):
    rng = np.random.default_rng(5)
    n = 5000
    ev = Events(rng.integers(0, 320, n).astype(np.uint16), rng.integers(0, 240, n).astype(np.uint16),
                np.sort(rng.integers(0, 3_000_000, n)).astype(np.int64), rng.integers(0, 2, n).astype(np.uint8))
    src, out = tmp_path / "in.h5", tmp_path / "out.h5"
    write_event_file(src, ev, width=320, height=240)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", CHILD, str(src), str(out)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["rc"] == [0, 0]
    assert res["linalg_during"] is False  # the start-up saving: scipy.linalg never loaded by the commands
    assert res["dot"] == res["dot_numpy"]  # Numba's BLAS-backed np.dot compiles and agrees after the block
    assert res["solve"] == [0.5, 0.5]
    with EventFile(out) as f:
        got = f.read()
    for name in ("x", "y", "t", "p"):
        assert np.array_equal(getattr(got, name), getattr(ev, name))


RAW_CHILD = """
import json, sys
from dataset.cli import main
rc = main(["info", sys.argv[1], "--json"])
print(json.dumps({"rc": rc, "h5py": "h5py" in sys.modules, "linalg": "scipy.linalg" in sys.modules}))
"""


def _small_raw(path, n: int, seed: int) -> Events:
    """An EVT 3.0 file of ``n`` random 640x480 events at ``path``; returns the events."""
    from dataset.raw.evt3_encode import write_evt3

    rng = np.random.default_rng(seed)
    ev = Events(rng.integers(0, 640, n).astype(np.uint16), rng.integers(0, 480, n).astype(np.uint16),
                np.sort(rng.integers(0, 2_000_000, n)).astype(np.int64), rng.integers(0, 2, n).astype(np.uint8))
    write_evt3(path, ev, width=640, height=480)
    return ev


def test_info_of_a_raw_file_loads_neither_h5py_nor_scipy_linalg(tmp_path):
    n = 3000
    raw = tmp_path / "small.raw"
    ev = _small_raw(raw, n, seed=6)
    r = subprocess.run([sys.executable, "-c", RAW_CHILD, str(raw)], cwd=tmp_path,
                       env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    info, res = json.loads(lines[-2]), json.loads(lines[-1])
    assert res == {"rc": 0, "h5py": False, "linalg": False}
    assert info["events"] == n and info["t_start_us"] == int(ev.t[0]) and info["t_end_us"] == int(ev.t[-1])


LEAN_CHILD = """
import json, sys
import numpy as np
from dataset.cli import main
from dataset.numba_start import numba_start
rc = main(["info", sys.argv[1], "--json"])
registries = sorted(m for m in ("numba.np.npyimpl", "numba.np.random.generator_methods", "numba.typed.dictimpl")
                    if m in sys.modules)
import numba
with numba_start():  # a kernel that is not in the cache compiles inside the block as usual
    @numba.njit
    def fresh(a):
        return np.sum(a * 2.0)
    got = fresh(np.arange(4.0))
print(json.dumps({"rc": rc, "registries": registries, "fresh": got}))
"""


def test_cached_kernels_load_without_the_compilers_registries(tmp_path):
    """With the decoder's kernels in the cache (the first run fills it when the run's cache is cold), ``info``
    loads them without installing Numba's typing and lowering registries, and decodes the same; compiling
    still works."""
    n = 4000
    raw = tmp_path / "small.raw"
    ev = _small_raw(raw, n, seed=7)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    runs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", LEAN_CHILD, str(raw)], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.strip().splitlines()
        runs.append((json.loads(lines[-2]), json.loads(lines[-1])))
    (info_cold, cold), (info_warm, warm) = runs
    assert warm["registries"] == []  # loaded from the cache: none of the compiler's registries
    assert info_warm == info_cold and info_warm["events"] == n and info_warm["t_end_us"] == int(ev.t[-1])
    assert cold["fresh"] == warm["fresh"] == 12.0


BLAS_CHILD = """
import json, sys
from dataset.cli import main
rc = main(["info", sys.argv[1], "--json"])
from threadpoolctl import threadpool_info
print(json.dumps({"rc": rc, "blas": sorted({p["num_threads"] for p in threadpool_info()
                                            if p["user_api"] == "blas"})}))
"""


def test_info_starts_openblas_with_one_thread_unless_the_user_chose(tmp_path):
    raw = tmp_path / "small.raw"
    _small_raw(raw, 2000, seed=8)
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    env["PYTHONPATH"] = str(REPO)
    got = []
    for chosen in (None, "2"):
        e = dict(env) if chosen is None else dict(env, OPENBLAS_NUM_THREADS=chosen)
        r = subprocess.run([sys.executable, "-c", BLAS_CHILD, str(raw)], cwd=tmp_path, env=e,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        got.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert got[0] == {"rc": 0, "blas": [1]}
    assert got[1] == {"rc": 0, "blas": [2]}


DETECT_CHILD = """
import json, sys
from dataset.cli import main
rc = main(["detect", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "registries": sorted(m for m in ("numba.np.random.generator_methods",
                                                             "numba.typed.dictimpl") if m in sys.modules)}))
"""


def test_detect_loads_cached_kernels_without_the_compilers_registries_and_labels_the_same(tmp_path):
    """``esuav detect`` loads its cached kernels leanly (the second run: the first fills a cold cache) and writes
    the labels and tracks that the detector's API gives in this process, where nothing is lean."""
    import h5py

    from tracker.detector.api import detect_file
    from tracker.detector.toyscene import toy_scene

    sc = toy_scene(seed=11, duration_s=0.6, drones=2, clutter=2)
    src = tmp_path / "toy.h5"
    write_event_file(src, sc.events, width=sc.width, height=sc.height)
    ref = tmp_path / "ref.h5"
    detect_file(src, ref)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for k in range(2):
        out = tmp_path / f"cli{k}.h5"
        r = subprocess.run([sys.executable, "-c", DETECT_CHILD, str(src), str(out)], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr
        res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res == {"rc": 0, "registries": []}
    with h5py.File(ref, "r") as a, h5py.File(out, "r") as b:
        for k in ("label", "target", "score"):
            np.testing.assert_array_equal(a["labels"][k][:], b["labels"][k][:])
        for k in a["tracks/uav_tracks"]:
            np.testing.assert_array_equal(a["tracks/uav_tracks"][k][:], b["tracks/uav_tracks"][k][:])
        assert b["labels/label"][:].any()   # the scene does give UAV labels to compare
