"""The scripts in ``benchmarks/`` turn bad input into one line on stderr and exit 2 (``dataset.errors.run_main``),
as the ``esuav`` commands do."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dataset.errors import EXIT_BAD_INPUT, EsuavError, run_main

REPO = Path(__file__).resolve().parents[1]


def test_run_main_turns_an_input_error_into_one_line(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["probe.py"])

    def bad():
        raise EsuavError("not a readable HDF5 file", path="/x/scene.h5")

    assert run_main(bad) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err == "probe.py: error: /x/scene.h5: not a readable HDF5 file\n"
    assert run_main(lambda: None) == 0
    assert run_main(lambda: 3) == 3


def test_run_main_lets_other_errors_through():
    def broken():
        raise ZeroDivisionError

    with pytest.raises(ZeroDivisionError):
        run_main(broken)


@pytest.mark.parametrize("script, args", [
    ("drone_evaluations.py", ["{missing}", "1"]),
    ("drone_latency.py", ["{missing}"]),
    ("candidate_fates.py", ["{missing}"]),
    ("trigger_discrimination.py", ["{missing}"]),
    ("drone_latency.py", ["{garbage}"]),
    ("faint_discrimination.py", ["{garbage}"]),
    ("label_gap.py", ["--scenes", "{missing}", "--a", "{missing}", "--b", "{missing}"]),
])
def test_diagnostic_scripts_refuse_bad_scenes_in_one_line(tmp_path, script, args):
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not hdf5 at all" * 10)
    missing = tmp_path / "missing.h5"
    argv = [a.format(missing=missing, garbage=garbage) for a in args]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *argv], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == EXIT_BAD_INPUT, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{script}: error: "), r.stderr
    assert str(missing if any("{missing}" in a for a in args) else garbage) in lines[0]
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["garbage.h5"]   # nothing written
