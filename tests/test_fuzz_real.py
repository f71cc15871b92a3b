"""Mutated real recordings: every `esuav convert` / `esuav info` ends in exit 0 with a contract-valid event
file, or exit 2 with one line; never a traceback, a hang or a leftover temporary.

The mutations (fixed seed, 60 per recording): bit flips, truncation at an odd offset (mid-word), garbage in
the header, shuffled and zeroed 4 KiB blocks of the data, junk appended. The CLI's ``main`` runs in-process
(fast); a few cases also run through a real ``python -m dataset.cli`` process.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile
from dataset.raw.header import read_header

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

RECORDINGS = ("driving_evt3_1280x720.raw", "spinner_evt2.raw", "ncars_obj_004397_td.dat")
CASES_PER_FILE = 60
SEED = 1717
HANG_S = 30


def _data_start(path) -> int:
    with open(path, "rb") as f:
        h = read_header(f, str(path))
    return h.size + (2 if str(path).endswith(".dat") else 0)


HEADER_JUNK = (b"% format ;\n", b"% format EVT3;height=;width=abc\n", b"% geometry 99999x0\n", b"% evt 9.9\n",
               b"% format EVT2;width=0;height=0\n", b"%\n", b"% Width -5\n% Height 1e9\n", b"% end\n\x00\xff",
               b"% format EVT21;endianness=legacy;height=720;width=1280\n", b"%" + b"x" * 300 + b"\n")


def mutate(data: bytes, start: int, rng: np.random.Generator, kind: str) -> bytes:
    b = bytearray(data)
    n = len(b) - start
    if kind == "flip1" or kind == "flip32":
        for _ in range(1 if kind == "flip1" else 32):
            i = start + int(rng.integers(0, n))
            b[i] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    if kind == "truncate":
        cut = start + int(rng.integers(0, n // 2)) * 2 + 1  # an odd number of data bytes: mid-word
        return bytes(b[:cut])
    if kind == "header":
        junk = HEADER_JUNK[int(rng.integers(0, len(HEADER_JUNK)))]
        pos = int(rng.integers(0, max(1, start)))
        if rng.random() < 0.5:  # insert a bad line at a line start
            pos = data.rfind(b"\n", 0, pos) + 1
            return bytes(b[:pos]) + junk + bytes(b[pos:])
        for i in range(pos, min(start, pos + 8)):  # overwrite a few header bytes
            b[i] = int(rng.integers(0, 256))
        return bytes(b)
    blocks = [(s, min(s + 4096, len(b))) for s in range(start, len(b), 4096)]
    if kind == "shuffle":
        k = min(len(blocks), int(rng.integers(2, 6)))
        pick = rng.choice(len(blocks), size=k, replace=False)
        parts = [bytes(b[s:e]) for s, e in (blocks[i] for i in pick)]
        order = rng.permutation(k)
        for i, j in zip(pick, order):  # equal-size blocks only move among themselves
            s, e = blocks[i]
            if len(parts[j]) == e - s:
                b[s:e] = parts[j]
        return bytes(b)
    if kind == "zero":
        s, e = blocks[int(rng.integers(0, len(blocks)))]
        b[s:e] = bytes(e - s)
        return bytes(b)
    if kind == "append":
        return bytes(b) + rng.integers(0, 256, int(rng.integers(1, 1000))).astype(np.uint8).tobytes()
    raise ValueError(kind)


KINDS = ("flip1", "flip1", "flip32", "truncate", "header", "shuffle", "zero", "append")


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def run_main(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue()


def assert_contract(path) -> int:
    """The written file satisfies the event-file contract; returns its event count."""
    with EventFile(path) as ef:
        n = ef.n_events
        w, h = ef.info.width, ef.info.height
        ev = ef.read(0, n)
        assert n > 0 and ev.size == n
        assert int(ev.x.max()) < w and int(ev.y.max()) < h
        assert set(np.unique(ev.p).tolist()) <= {0, 1}
        assert np.all(ev.t[1:] >= ev.t[:-1])
        rng = np.random.default_rng(n)
        lo, hi = int(ev.t[0]) - 5, int(ev.t[-1]) + 5
        for a in rng.integers(lo, hi, 6).tolist() + [lo, hi, int(ev.t[n // 2])]:
            b = a + int(rng.integers(0, 3000))
            assert ef.index_range(a, b) == (int(np.searchsorted(ev.t, a)), int(np.searchsorted(ev.t, b)))
    assert os.path.getsize(path) <= 64 * 1024 + 32 * n  # bounded by the events, not by the clock
    return n


def check_outcome(name, rc, out, err, folder, target) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, f"{name}: traceback\n{err}"
    leftovers = [f for f in os.listdir(folder) if f.startswith(".")]
    assert not leftovers, f"{name}: leftovers {leftovers}"
    if rc == 0:
        if target is not None:
            assert_contract(target)
        notes = [ln for ln in lines if ": note: " not in ln]
        assert not notes, f"{name}: exit 0 but stderr {lines}"
        return "ok"
    assert rc == 2, f"{name}: exit {rc}, stderr {err!r}"
    errors = [ln for ln in lines if ": note: " not in ln]
    assert len(errors) == 1 and errors[0].startswith("esuav "), f"{name}: not one line: {lines}"
    assert target is None or not os.path.exists(target), f"{name}: exit 2 but {target} written"
    return "refused"


@pytest.mark.parametrize("recording", RECORDINGS)
def test_mutated_recordings_convert_or_refuse_in_one_line(real_data, tmp_path, recording):
    src = real_data / recording
    data = src.read_bytes()
    start = _data_start(src)
    rng = np.random.default_rng([SEED, RECORDINGS.index(recording)])
    ext = os.path.splitext(recording)[1]
    outcomes = {"ok": 0, "refused": 0}
    for case in range(CASES_PER_FILE):
        kind = KINDS[case % len(KINDS)]
        mutant = mutate(data, start, rng, kind)
        folder = tmp_path / f"c{case}"
        folder.mkdir()
        inp = tmp_path / f"m{case}{ext}"
        inp.write_bytes(mutant)
        target = folder / "out.h5"
        name = f"{recording} case {case} ({kind})"
        rc, out, err = run_main(["convert", str(inp), str(target)])
        outcomes[check_outcome(name, rc, out, err, folder, target)] += 1
        if case % 3 == 0:
            rc, out, err = run_main(["info", "--json", str(inp)])
            check_outcome(name + " info", rc, out, err, folder, None)
        inp.unlink()
    # the mutations are neither all harmless nor all fatal: both branches are exercised
    assert outcomes["ok"] > 0 and outcomes["refused"] > 0, outcomes


def test_mutants_through_the_real_command_line(real_data, tmp_path):
    """A few cases as real processes: exit status and stderr exactly as a user sees them."""
    src = real_data / "driving_evt3_1280x720.raw"
    data = src.read_bytes()
    start = _data_start(src)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO)] + sys.path))
    rng = np.random.default_rng(SEED)
    cases = [("truncate", mutate(data, start, rng, "truncate")),
             ("header", data[:start].replace(b"% evt 3.0\n", b"% format ;\n% evt 3.0\n") + data[start:]),
             ("append", mutate(data, start, rng, "append"))]
    for kind, mutant in cases:
        folder = tmp_path / kind
        folder.mkdir()
        inp = tmp_path / f"{kind}.raw"
        inp.write_bytes(mutant)
        target = folder / "out.h5"
        p = subprocess.run([sys.executable, "-m", "dataset.cli", "convert", str(inp), str(target)], env=env,
                           capture_output=True, text=True, timeout=120)
        check_outcome(f"subprocess {kind}", p.returncode, p.stdout, p.stderr, folder, target)


def _event_file_inputs(real_data, folder) -> list:
    """The real DAT recording as an lzf and a gzip event file and as an EV-UAV npz (compressed members)."""
    out = []
    for comp in ("lzf", "gzip"):
        path = folder / f"ncars_{comp}.h5"
        rc, _, err = run_main(["convert", "--compression", comp, str(real_data / RECORDINGS[2]), str(path)])
        assert rc == 0, err
        out.append(path)
    with EventFile(out[0]) as ef:
        ev = ef.read()
    mat = np.stack([ev.x, ev.y, ev.t, ev.p, (ev.x < 100), ev.x // 100], 1).astype(np.int64)
    np.savez_compressed(folder / "ncars.npz", events=mat)
    out.append(folder / "ncars.npz")
    return out


def test_mutated_event_files_and_archives_convert_or_refuse_in_one_line(real_data, tmp_path):
    """HDF5 and zip structures mutated: corrupt B-trees, chunks, deflate streams and CRCs are one line each."""
    rng = np.random.default_rng([SEED, 99])
    for base in _event_file_inputs(real_data, tmp_path):
        data = base.read_bytes()
        for case in range(40):
            kind = ("flip1", "flip32", "truncate", "zero", "append")[case % 5]
            mutant = mutate(data, 0, rng, kind if kind != "truncate" else "truncate")
            folder = tmp_path / f"{base.stem}_{case}"
            folder.mkdir()
            inp = tmp_path / f"m{base.suffix}"
            inp.write_bytes(mutant)
            target = folder / "out.h5"
            name = f"{base.name} case {case} ({kind})"
            rc, out, err = run_main(["convert", str(inp), str(target)])
            check_outcome(name, rc, out, err, folder, target)
            rc, out, err = run_main(["info", "--json", str(inp)])
            check_outcome(name + " info", rc, out, err, folder, None)
