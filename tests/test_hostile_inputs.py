"""Crafted inputs: files whose few bytes claim days, billions of events or huge frame numbers; values that a
cast would silently change; malformed structures that used to end in tracebacks; killed commands.

Each bomb either converts to a file bounded by its events or is refused with one line, inside a 2 GiB
address-space limit (the commands ran in a child process with ``RLIMIT_AS`` set).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

from dataset.cli import main
from dataset.errors import EsuavError
from dataset.eventfile import EventFile, EventFileWriter, write_event_file
from dataset.events import Events
from dataset.raw.evt2_encode import dat_header, encode_dat, encode_evt2, raw_header, write_words

REPO = Path(__file__).resolve().parents[1]
AS_LIMIT = 2 << 30
DAY_US = 86_400_000_000


def run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def one_line_error(argv, match: str) -> str:
    rc, out, err = run(argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (rc, out, err)
    assert len(lines) == 1 and "Traceback" not in err and lines[0].startswith("esuav "), err
    assert match in lines[0], lines[0]
    return lines[0]


def env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO)] + sys.path))


# -- crafted bombs --------------------------------------------------------------------------------------

def evt2_wrap_bomb(path: Path) -> int:
    """EVT 2.0 with 20 events, 4 of them behind a TIME_HIGH that wraps back: each wrap adds 2^34 us (4.8 h)."""
    hdr = raw_header("2.0", 640, 480)
    words = []
    for k in range(20):
        high = 0x0FFFFFFF if k % 2 else 0  # a step back by more than half the range counts a wrap
        words.append((0x8 << 28) | high)
        words.append((0x1 << 28) | (k << 22) | (10 + k) << 11 | 20)
    path.write_bytes(hdr + np.array(words, "<u4").tobytes())
    return 20


def dat_jump_bomb(path: Path) -> int:
    """A DAT file whose 10th record has its timestamp's high bits set: a 35-minute jump, then clamped events."""
    n = 200
    t = np.arange(n, dtype=np.int64) * 50
    ev = Events.from_arrays(np.arange(n) % 300, np.arange(n) % 200, t, np.arange(n) % 2)
    words = encode_dat(ev).copy()
    words[10] |= np.uint64(0x7FFF0000)
    write_words(path, dat_header(304, 240), words)
    return n


def bomb_files(d: Path) -> dict:
    """name -> (path, events it holds)."""
    files = {}
    files["evt2"] = (d / "wrap.raw", evt2_wrap_bomb(d / "wrap.raw"))
    files["dat"] = (d / "jump.dat", dat_jump_bomb(d / "jump.dat"))
    (d / "big_t.csv").write_text("t,x,y,p\n0,1,1,1\n5,2,2,0\n900000000000000,3,3,1\n")
    files["csv"] = (d / "big_t.csv", 3)
    np.savez(d / "big_t.npz", x=np.array([1, 2, 3]), y=np.array([1, 2, 3]), t=np.array([0, 10, 1 << 52]),
             p=np.array([1, 0, 1]))
    files["npz"] = (d / "big_t.npz", 3)
    with h5py.File(d / "big_t.h5", "w") as h:
        g = h.create_group("events")
        g["x"], g["y"] = np.array([1, 2, 3], np.uint16), np.array([1, 2, 3], np.uint16)
        g["t"], g["p"] = np.array([0, 10, 1 << 52], np.uint64), np.array([1, 0, 1], np.uint8)
    files["hdf5"] = (d / "big_t.h5", 3)
    with h5py.File(d / "mv.hdf5", "w") as h:
        dt = np.dtype([("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
        a = np.zeros(3, dt)
        a["x"], a["y"], a["p"], a["t"] = [1, 2, 3], [1, 2, 3], [1, 0, 1], [0, 10, 1 << 50]
        h.create_dataset("CD/events", data=a)
        h.attrs["geometry"] = "640x480"
    files["metavision"] = (d / "mv.hdf5", 3)
    return files


def claim_files(d: Path) -> dict:
    """Files that claim far more than they hold."""
    with h5py.File(d / "claims.h5", "w") as h:  # 10^12 events, one chunk stored: the rest reads as fill value
        g = h.create_group("events")
        for k, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8)):
            ds = g.create_dataset(k, shape=(10**12,), dtype=dt, chunks=(1 << 16,), compression="lzf")
            ds[:4] = np.arange(4)
        h.attrs["width"], h.attrs["height"] = 640, 480
    with zipfile.ZipFile(d / "claims.npz", "w") as zf:  # header says 10^12 rows, holds 4
        for k in "xytp":
            hdr = io.BytesIO()
            np.lib.format.write_array_header_1_0(hdr, {"descr": "<i8", "fortran_order": False,
                                                       "shape": (10**12,)})
            zf.writestr(f"{k}.npy", hdr.getvalue() + np.arange(4, dtype="<i8").tobytes())
    return {"hdf5": d / "claims.h5", "npz": d / "claims.npz"}


BOMB_RUNNER = textwrap.dedent("""
    import contextlib, io, json, resource, sys
    resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
    from dataset.cli import main
    out = []
    for argv in json.load(open(sys.argv[1])):
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                rc = main(argv)
        except BaseException as e:  # MemoryError or anything else: the test reports it
            rc, err = -1, io.StringIO(repr(e))
        out.append([rc, err.getvalue()])
    json.dump({{"results": out, "maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}},
              open(sys.argv[2], "w"))
""")


def run_limited(tmp_path: Path, argvs: list[list[str]]) -> list[tuple[int, str]]:
    """Runs each argv through ``main`` in one child process limited to ``AS_LIMIT`` bytes of address space."""
    (tmp_path / "argv.json").write_text(json.dumps([[str(a) for a in argv] for argv in argvs]))
    script = BOMB_RUNNER.format(limit=AS_LIMIT)
    p = subprocess.run([sys.executable, "-c", script, tmp_path / "argv.json", tmp_path / "res.json"], env=env(),
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return [tuple(r) for r in json.loads((tmp_path / "res.json").read_text())["results"]]


def test_bombs_convert_bounded_or_refuse_in_one_line(tmp_path):
    files = bomb_files(tmp_path)
    claims = claim_files(tmp_path)
    argvs, expect = [], []
    for name, (path, n) in files.items():
        out_default = tmp_path / f"{name}.default.h5"
        out_allowed = tmp_path / f"{name}.allowed.h5"
        argvs.append(["convert", path, out_default])
        expect.append(("refused", name, out_default, "time gap"))
        argvs.append(["convert", "--allow-gaps", path, out_allowed])
        expect.append(("ok", name, out_allowed, n))
    argvs.append(["info", files["evt2"][0]])
    expect.append(("refused", "info evt2", None, "time gap"))
    for name, path in claims.items():
        argvs.append(["convert", path, tmp_path / f"claim_{name}.h5"])
        expect.append(("refused", f"claims {name}", tmp_path / f"claim_{name}.h5", "claims"))
        argvs.append(["info", path])
        expect.append(("refused", f"info claims {name}", None, "claims"))
    results = run_limited(tmp_path, argvs)
    for (rc, err), (want, name, out, what) in zip(results, expect):
        lines = [ln for ln in err.splitlines() if ln.strip() and ": note: " not in ln]
        if want == "refused":
            assert rc == 2 and len(lines) == 1 and what in lines[0], (name, rc, err)
            assert out is None or not out.exists()
            continue
        assert rc == 0 and not lines, (name, rc, err)
        with EventFile(out) as ef:
            assert ef.n_events == what
            assert ef.info.t_end_us - ef.info.t_start_us > 10_000_000  # the jump is kept, as asked
            t = ef.read().t
            for a in (int(t[0]), int(t[-1]), int(t[-1]) - 1, int(t[0]) + 1):
                assert ef.index_range(a, a + 1) == (int(np.searchsorted(t, a)), int(np.searchsorted(t, a + 1)))
        assert out.stat().st_size <= 64 * 1024 + 32 * what, (name, out.stat().st_size)
    assert "note: time gap" in results[1][1]  # --allow-gaps still reports the gap


def test_box_files_with_huge_frame_numbers_stay_bounded(tmp_path):
    n = 2000
    rng = np.random.default_rng(3)
    t = np.sort(rng.integers(0, 2_000_000, n))
    ev = Events.from_arrays(rng.integers(0, 100, n), rng.integers(0, 100, n), t, rng.integers(0, 2, n))
    gt = tmp_path / "gt.h5"
    inside = (ev.x >= 10) & (ev.x < 30) & (ev.y >= 10) & (ev.y < 30)
    write_event_file(gt, ev, width=100, height=100, label=inside.astype(np.uint8),
                     target=inside.astype(np.int32))
    (tmp_path / "far.txt").write_text("1,1,10,10,20,20\n1000000000,1,10,10,20,20\n")  # frame 10^9: 1 year
    (tmp_path / "huge.txt").write_text("1,1,10,10,20,20\n1000000000000,1,10,10,20,20\n")  # beyond 2^53 us
    (tmp_path / "fred.txt").write_text("0.033333: 10, 10, 30, 30\n1000000000.0: 10, 10, 30, 30\n")
    res = run_limited(tmp_path, [["eval", "--json", gt, tmp_path / "far.txt"],
                                 ["eval", "--json", gt, tmp_path / "huge.txt"],
                                 ["eval", "--json", gt, tmp_path / "fred.txt"]])
    assert res[0][0] == 0, res[0]
    assert res[1][0] == 2 and "2^53" in res[1][1] and len(res[1][1].strip().splitlines()) == 1, res[1]
    assert res[2][0] == 0, res[2]


# -- silent coercions are errors ------------------------------------------------------------------------

def _npz(path, **cols):
    base = dict(x=np.array([1, 2, 3]), y=np.array([1, 2, 3]), t=np.array([0, 10, 20]), p=np.array([1, 0, 1]))
    base.update(cols)
    np.savez(path, **base)
    return path


@pytest.mark.parametrize("case, cols, match", [
    ("t_1e30", dict(t=np.array([0.0, 10.0, 1e30])), "t row 2: 1e+30 is outside"),
    ("nan_x", dict(x=np.array([1.0, np.nan, 3.0])), "x row 1: nan is not a finite number"),
    ("int32_wrap_x", dict(x=np.array([1, -65536 + 7, 3], np.int32)), "x row 1: -65529 is outside [0, 65535]"),
    ("id_2_40", dict(label=np.array([1, 1, 0]), id=np.array([1, 1 << 40, 0])), "id row 1: 1099511627776"),
    ("nan_label", dict(label=np.array([1.0, np.nan, 0.0])), "label row 1: nan is not a finite"),
    ("fraction_x", dict(x=np.array([1.0, 2.5, 3.0])), "x row 1: 2.5 is not a whole number"),
    ("back_t", dict(t=np.array([0, 20, 10])), "t row 2: 10 is below the previous row's 20"),
    ("p_2", dict(p=np.array([1, 2, 0])), "p row 1: 2 is outside [-1, 1]"),
])
def test_npz_values_that_a_cast_would_change_are_errors(tmp_path, case, cols, match):
    path = _npz(tmp_path / f"{case}.npz", **cols)
    one_line_error(["convert", path, tmp_path / "o.h5"], match)
    assert not (tmp_path / "o.h5").exists()


def test_hdf5_and_csv_values_that_a_cast_would_change_are_errors(tmp_path):
    with h5py.File(tmp_path / "i32.h5", "w") as h:
        g = h.create_group("events")
        g["x"], g["y"] = np.array([1, -65536 + 4], np.int32), np.array([1, 1], np.int32)
        g["t"], g["p"] = np.array([0, 5], np.int64), np.array([1, 0], np.int8)
        h.attrs["width"], h.attrs["height"] = 640, 480
    one_line_error(["convert", tmp_path / "i32.h5", tmp_path / "o.h5"], "events/x row 1: -65532 is outside")
    with h5py.File(tmp_path / "ft.h5", "w") as h:
        g = h.create_group("events")
        g["x"], g["y"] = np.array([1, 2], np.uint16), np.array([1, 1], np.uint16)
        g["t"], g["p"] = np.array([0.0, 1e30]), np.array([1, 0], np.uint8)
    one_line_error(["convert", tmp_path / "ft.h5", tmp_path / "o.h5"], "events/t row 1: 1e+30 is outside")
    (tmp_path / "x.csv").write_text("t,x,y,p\n0,1,1,1\n5,2.5,2,0\n")
    one_line_error(["convert", tmp_path / "x.csv", tmp_path / "o.h5"], "row 1: 2.5 is not a whole number")
    (tmp_path / "t.csv").write_text("t,x,y,p\n0,1,1,1\n1e30,2,2,0\n")
    one_line_error(["convert", tmp_path / "t.csv", tmp_path / "o.h5"], "row 1: 1e+30 is outside")
    assert not (tmp_path / "o.h5").exists()


def test_writer_time_order_check_does_not_overflow(tmp_path):
    ev = Events.from_arrays([1, 2], [1, 1], np.array([100, np.iinfo(np.int64).min], np.int64), [1, 0])
    with pytest.raises(EsuavError, match="timestamps decrease"):
        write_event_file(tmp_path / "o.h5", ev, width=10, height=10)
    ev = Events.from_arrays([1, 2], [1, 1], np.array([0, 1 << 60], np.int64), [1, 0])
    with pytest.raises(EsuavError, match="2\\^53"):
        write_event_file(tmp_path / "o.h5", ev, width=10, height=10)
    with pytest.raises(EsuavError, match="labels/label row 1: nan"):
        write_event_file(tmp_path / "o.h5", Events.from_arrays([1, 2], [1, 1], [0, 1], [1, 0]), width=10,
                         height=10, label=np.array([0.0, np.nan]))
    assert not list(tmp_path.iterdir())


def _labelled(tmp_path) -> Path:
    n = 3000
    rng = np.random.default_rng(5)
    ev = Events.from_arrays(rng.integers(0, 64, n), rng.integers(0, 64, n), np.sort(rng.integers(0, 500_000, n)),
                            rng.integers(0, 2, n))
    lab = (ev.x < 20).astype(np.uint8)
    write_event_file(tmp_path / "gt.h5", ev, width=64, height=64, label=lab, target=lab.astype(np.int32),
                     compression="gzip")
    return tmp_path / "gt.h5"


@pytest.mark.parametrize("option, value", [("--gate-px", "nan"), ("--gate-px", "-1"), ("--bin-ms", "nan"),
                                           ("--bin-ms", "inf"), ("--frame-hz", "inf"), ("--threshold", "nan"),
                                           ("--min-fraction", "2"), ("--chunk", "0")])
def test_eval_options_are_checked(tmp_path, option, value):
    gt = _labelled(tmp_path)
    one_line_error(["eval", gt, gt, option, value], option)


def test_other_command_options_are_checked(tmp_path):
    one_line_error(["convert", tmp_path / "in.csv", tmp_path / "o.h5", "--max-gap-s", "nan"], "--max-gap-s")
    one_line_error(["synth", "--out", tmp_path / "s.h5", "--duration", "nan"], "--duration")
    one_line_error(["synth", "--out", tmp_path / "s.h5", "--event-rate-scale", "inf"], "--event-rate-scale")
    one_line_error(["dataset", "build", tmp_path, "--size-window-ms", "nan"], "--size-window-ms")


# -- malformed structures: one line, not a traceback ----------------------------------------------------

def test_malformed_structures_give_one_line(tmp_path):
    hdr = b"% format ;\n% evt 2.0\n% geometry 640x480\n% end\n"
    (tmp_path / "f.raw").write_bytes(hdr + np.array([0x80000000, 0x10000000], "<u4").tobytes())
    rc, out, err = run(["convert", tmp_path / "f.raw", tmp_path / "o.h5"])  # '% format ;' is no format line
    assert rc == 0 and "Traceback" not in err
    with h5py.File(tmp_path / "g.h5", "w") as h:  # events/x a group
        h.create_group("events/x")
        for k in "ytp":
            h[f"events/{k}"] = np.zeros(2, np.uint16)
    one_line_error(["info", tmp_path / "g.h5"], "no events/{x,y,t,p}")
    with h5py.File(tmp_path / "w.h5", "w") as h:  # garbage attributes
        for k in "xytp":
            h[f"events/{k}"] = np.zeros(2, np.uint16)
        h.attrs["width"], h.attrs["height"] = "abc", 480
    one_line_error(["info", tmp_path / "w.h5"], "attribute width has dtype")
    with h5py.File(tmp_path / "l.h5", "w") as h:  # label rows that do not match (message from an open file)
        for k in "xytp":
            h[f"events/{k}"] = np.zeros(2, np.uint16)
        h["labels/label"] = np.zeros(3, np.uint8)
    one_line_error(["info", tmp_path / "l.h5"], "labels/label has shape (3,) for 2 events")
    with h5py.File(tmp_path / "m.hdf5", "w") as h:  # Metavision layouts that are not
        h.create_group("CD/events/inner")
    one_line_error(["info", tmp_path / "m.hdf5"], "m.hdf5")
    with h5py.File(tmp_path / "m2.hdf5", "w") as h:
        h["CD/events"] = np.zeros(4, np.int64)
    one_line_error(["info", tmp_path / "m2.hdf5"], "expected x, y, p, t")
    with h5py.File(tmp_path / "m3.hdf5", "w") as h:
        dt = np.dtype([("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
        h.create_dataset("CD/events", data=np.zeros(2, dt))
        h.attrs["width"], h.attrs["height"] = "wide", "tall"
    one_line_error(["info", tmp_path / "m3.hdf5"], "bad width / height")
    # a corrupt deflate stream inside an npz (zlib.error / CRC)
    np.savez_compressed(tmp_path / "z.npz", x=np.arange(5000) % 300, y=np.arange(5000) % 200,
                        t=np.arange(5000), p=np.arange(5000) % 2)
    raw = bytearray((tmp_path / "z.npz").read_bytes())
    for i in range(200, 1200, 7):
        raw[i] ^= 0x5A
    (tmp_path / "zc.npz").write_bytes(bytes(raw))
    one_line_error(["convert", tmp_path / "zc.npz", tmp_path / "o2.h5"], "zc.npz")


def test_corrupt_compressed_chunk_in_eval_is_one_line(tmp_path):
    gt = _labelled(tmp_path)
    pred = tmp_path / "pred.h5"
    pred.write_bytes(gt.read_bytes())
    with h5py.File(pred, "r") as h:
        off = h["events/t"].id.get_chunk_info(0).byte_offset
    raw = bytearray(pred.read_bytes())
    raw[off + 20: off + 60] = bytes(40)
    pred.write_bytes(bytes(raw))
    one_line_error(["eval", gt, pred], "pred.h5")
    one_line_error(["eval", pred, gt], "pred.h5")


# -- labelled inputs ------------------------------------------------------------------------------------

def test_convert_carries_labels_of_event_files(tmp_path):
    gt = _labelled(tmp_path)
    rc, out, err = run(["convert", gt, tmp_path / "c.h5"])
    assert rc == 0, err
    with EventFile(gt) as a, EventFile(tmp_path / "c.h5") as b:
        assert a.label_names == b.label_names == ("label", "target")
        for k in a.label_names:
            np.testing.assert_array_equal(a.read_labels(k), b.read_labels(k))
        np.testing.assert_array_equal(a.read().t, b.read().t)


def test_version1_dense_index_files_are_still_read(tmp_path):
    """A file written with the dense /ms_to_idx of format version 1 answers window look-ups the same."""
    n = 5000
    rng = np.random.default_rng(9)
    t = np.sort(rng.integers(3_000_000, 3_400_000, n))
    path = tmp_path / "v1.h5"
    with h5py.File(path, "w") as h:
        for k, v in (("x", rng.integers(0, 64, n)), ("y", rng.integers(0, 64, n)), ("t", t),
                     ("p", rng.integers(0, 2, n))):
            h[f"events/{k}"] = v.astype({"t": np.int64, "p": np.uint8}.get(k, np.uint16))
        t0 = (int(t[0]) // 1000) * 1000
        ks = np.arange((int(t[-1]) - t0) // 1000 + 1)
        d = h.create_dataset("ms_to_idx", data=np.append(np.searchsorted(t, t0 + 1000 * ks), n).astype(np.int64))
        d.attrs["ms_t0_us"] = t0
        h.attrs.update(width=64, height=64, format="esuav-events", format_version=1)
    with EventFile(path) as ef:
        for a in rng.integers(2_990_000, 3_410_000, 200).tolist():
            b = a + int(rng.integers(0, 5000))
            assert ef.index_range(a, b) == (int(np.searchsorted(t, a)), int(np.searchsorted(t, b)))
        start, counts = ef.ms_counts()
        assert counts.sum() == n


# -- killed commands leave nothing the next run does not remove ----------------------------------------

def _slow_input(tmp_path) -> Path:
    """An EVT 2.0 file big enough that `convert --compression gzip` runs for a few seconds."""
    n = 6_000_000
    rng = np.random.default_rng(0)
    ev = Events.from_arrays(rng.integers(0, 640, n), rng.integers(0, 480, n), np.arange(n) // 4,
                            rng.integers(0, 2, n))
    path = tmp_path / "slow.raw"
    write_words(path, raw_header("2.0", 640, 480), encode_evt2(ev))
    return path


def _start_convert(src: Path, folder: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dataset.cli", "convert", "--compression", "gzip", str(src),
                             str(folder / "out.h5")], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for_part(proc, folder: Path, deadline_s: float = 120) -> list[str]:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        parts = [f for f in os.listdir(folder) if f.endswith(".part")]
        if parts and os.path.getsize(folder / parts[0]) > 0:
            return parts
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.005)
    raise AssertionError("no temporary appeared")


def test_killed_convert_leaves_temporaries_that_the_next_convert_removes(tmp_path):
    src = _slow_input(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    proc = _start_convert(src, folder)
    parts = _wait_for_part(proc, folder)
    proc.kill()
    proc.wait(timeout=60)
    assert [f for f in os.listdir(folder) if f.endswith(".part")] == parts  # SIGKILL runs no clean-up
    small = tmp_path / "small.npz"
    _npz(small)
    rc, out, err = run(["convert", small, folder / "other.h5"])
    assert rc == 0, err
    assert "removed 1 leftover" in err and parts[0] in err
    assert sorted(os.listdir(folder)) == ["other.h5"]


def test_sigterm_unwinds_like_ctrl_c(tmp_path):
    src = _slow_input(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    proc = _start_convert(src, folder)
    _wait_for_part(proc, folder)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, (proc.returncode, err)
    assert err.strip().splitlines()[-1] == "esuav convert: terminated"
    assert os.listdir(folder) == []


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_label_scratch_folders_of_ended_processes_are_removed(tmp_path):
    from tracker.label import WORK_PREFIX, remove_leftovers

    dead = _dead_pid()
    stale = tmp_path / f"{WORK_PREFIX}{dead}-0123abcd"
    stale.mkdir()
    (stale / "events.h5").write_bytes(b"x" * 1000)
    live = tmp_path / f"{WORK_PREFIX}{os.getppid()}-0123abcd"  # a running process's folder is kept
    live.mkdir()
    part = tmp_path / f".out.h5.{dead}-deadbeef.part"
    part.write_bytes(b"y" * 10)
    removed = remove_leftovers(tmp_path / "out.h5")
    assert sorted(os.path.basename(p) for p, _ in removed) == sorted([stale.name, part.name])
    assert sum(b for _, b in removed) == 1010
    assert sorted(os.listdir(tmp_path)) == [live.name]


WORKER_JOB = textwrap.dedent("""
    import os, time
    def job(j):
        open(os.path.join(j["dir"], f"{os.getpid()}.pid"), "w").close()
        time.sleep(120)
        return j
""")


def test_bench_workers_exit_when_their_parent_dies(tmp_path):
    (tmp_path / "benchjob.py").write_text(WORKER_JOB)
    parent = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        from benchjob import job
        from eval.bench.engines import map_jobs
        map_jobs(job, [{{"dir": {str(tmp_path)!r}}}] * 2, workers=2)
    """)
    e = env()
    e["PYTHONPATH"] = os.pathsep.join([str(tmp_path), e["PYTHONPATH"]])
    proc = subprocess.Popen([sys.executable, "-c", parent], env=e)
    end = time.monotonic() + 120
    while len(list(tmp_path.glob("*.pid"))) < 2:
        assert time.monotonic() < end and proc.poll() is None, "workers did not start"
        time.sleep(0.05)
    pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
    proc.kill()
    proc.wait()
    end = time.monotonic() + 30
    from dataset.atomic import pid_alive

    def gone(pid):
        if not pid_alive(pid):
            return True
        try:  # a zombie (exited, not yet reaped by init) counts as gone
            return open(f"/proc/{pid}/stat").read().split(")")[-1].split()[0] == "Z"
        except OSError:
            return True

    while not all(gone(p) for p in pids):
        assert time.monotonic() < end, f"workers {pids} still running"
        time.sleep(0.05)


def test_mutated_eval_inputs_give_one_line(tmp_path):
    """Byte flips and truncations of a ground truth (gzip and lzf), an npz prediction and a MOT file: `eval`
    reports metrics or one error line, never a traceback."""
    n = 20000
    rng = np.random.default_rng(2)
    ev = Events.from_arrays(rng.integers(0, 64, n), rng.integers(0, 64, n), np.sort(rng.integers(0, 2_000_000, n)),
                            rng.integers(0, 2, n))
    lab = (ev.x < 20).astype(np.uint8)
    for comp in ("gzip", "lzf"):
        write_event_file(tmp_path / f"gt_{comp}.h5", ev, width=64, height=64, label=lab,
                         target=lab.astype(np.int32), score=lab.astype(np.float32), compression=comp)
    np.savez_compressed(tmp_path / "pred.npz", score=lab.astype(np.float32), target=lab.astype(np.int32))
    (tmp_path / "pred.txt").write_text("".join(f"{f},1,0,0,20,64\n" for f in range(1, 61)))
    ref = tmp_path / "gt_lzf.h5"
    outcomes = {0: 0, 2: 0}
    for base in ("gt_gzip.h5", "gt_lzf.h5", "pred.npz", "pred.txt"):
        data = (tmp_path / base).read_bytes()
        for case in range(20):
            b = bytearray(data)
            r = np.random.default_rng([case, len(base)])
            for _ in range((1, 8, 64)[case % 3]):
                i = int(r.integers(0, len(b)))
                b[i] ^= 1 << int(r.integers(0, 8))
            if case % 4 == 3:
                b = b[:int(r.integers(0, len(b)))]
            mut = tmp_path / f"mut_{base}"
            mut.write_bytes(bytes(b))
            cmds = [["eval", "--json", ref, mut]] + ([["eval", "--json", mut, ref]] if base.endswith(".h5") else [])
            for cmd in cmds:
                rc, out, err = run(cmd)
                lines = [ln for ln in err.splitlines() if ln.strip()]
                assert rc in (0, 2) and "Traceback" not in err, (base, case, rc, err)
                assert rc == 0 or (len(lines) == 1 and lines[0].startswith("esuav eval: error:")), (base, case, err)
                outcomes[rc] += 1
    assert outcomes[0] > 0 and outcomes[2] > 0, outcomes


_LOST_RAISE = r"""
import os, signal, sys
from dataset.atomic import atomic_path
from dataset.errors import Terminated, terminate_like_interrupt

terminate_like_interrupt()

class SignalledWhileCollected:
    def __del__(self):  # Python prints and drops an exception raised here
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):
            pass

out = sys.argv[1]
try:
    with atomic_path(out) as tmp:
        open(tmp, "wb").write(b"x")
        SignalledWhileCollected()  # collected at once: the handler runs inside __del__
        print("survived the lost raise", flush=True)
except Terminated:
    print("terminated at commit", flush=True)
print(sorted(os.listdir(os.path.dirname(out))))
"""


def test_sigterm_whose_raise_is_lost_still_commits_nothing(tmp_path):
    """A SIGTERM handled inside a finaliser (where Python drops the exception) still stops the commit."""
    out = tmp_path / "out" / "x.h5"
    out.parent.mkdir()
    p = subprocess.run([sys.executable, "-c", _LOST_RAISE, str(out)], env=env(), capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Exception ignored" in p.stderr and "Terminated" in p.stderr  # the raise really was lost
    assert p.stdout.splitlines() == ["survived the lost raise", "terminated at commit", "[]"]
