"""``esuav info`` / ``esuav convert`` end to end: real counts, round trip, windows, labels, clean failures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset.cli import main
from dataset.eventfile import EventFile
from dataset.events import Events
from dataset.raw.evt3_encode import write_evt3
from dataset.readers import open_recording


def info_json(capsys, *args) -> dict:
    assert main(["info", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("name,n,t0,t1,w,h", [
    ("driving_evt3_1280x720.raw", 219_596, 11_718_656, 11_727_457, 1280, 720),
    ("spinner_evt2.raw", 539_481, 1_317_888, 1_367_888, 640, 480),
    ("ncars_obj_004397_td.dat", 4_407, None, None, None, None),
])
def test_info_real_recordings(real_data, capsys, name, n, t0, t1, w, h):
    out = info_json(capsys, real_data / name)
    assert out["events"] == n
    if t0 is not None:
        assert (out["t_start_us"], out["t_end_us"], out["width"], out["height"]) == (t0, t1, w, h)
    if name.startswith("driving"):
        assert out["time_backsteps"] == 9 and out["events_clamped"] == 0 and out["max_backstep_us"] == 11


def test_convert_round_trip_and_window(real_data, tmp_path, capsys):
    src = real_data / "driving_evt3_1280x720.raw"
    out = tmp_path / "d.h5"
    assert main(["convert", str(src), str(out), "--chunk", "30000"]) == 0
    assert capsys.readouterr().out.startswith("wrote 219596 events")
    ref = Events.concat(list(open_recording(src).chunks()))
    with EventFile(out) as f:
        got = f.read()
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)
        assert (f.info.width, f.info.height) == (1280, 720)
        t0, t1 = 11_720_001, 11_723_500
        sel = np.nonzero((ref.t >= t0) & (ref.t < t1))[0]
        win = f.window(t0, t1)
        np.testing.assert_array_equal(win.t, ref.t[sel])
        np.testing.assert_array_equal(win.x, ref.x[sel])
    assert info_json(capsys, out)["events"] == ref.size


def test_convert_npz_keeps_labels(tmp_path, capsys):
    n = 3000
    rng = np.random.default_rng(0)
    mat = np.stack([rng.integers(0, 346, n), rng.integers(0, 260, n), np.sort(rng.integers(0, 10**6, n)),
                    rng.choice([-1, 1], n), rng.integers(0, 2, n), rng.integers(0, 3, n)], 1)
    src, out = tmp_path / "s.npz", tmp_path / "s.h5"
    np.savez(src, events=mat)
    assert main(["convert", str(src), str(out), "--chunk", "1000"]) == 0
    with EventFile(out) as f:
        assert f.label_names == ("label", "target")
        np.testing.assert_array_equal(f.read_labels("target"), mat[:, 5])
        np.testing.assert_array_equal(f.read().p, mat[:, 3] > 0)


def test_convert_truncated_leaves_nothing(tmp_path, capsys):
    src = tmp_path / "t.raw"
    ev = Events.from_arrays(np.arange(50) % 640, np.arange(50) % 480, np.arange(50) * 10, np.ones(50))
    write_evt3(src, ev, width=640, height=480)
    src.write_bytes(src.read_bytes() + b"\x07")
    out = tmp_path / "t.h5"
    assert main(["convert", str(src), str(out), "--chunk", "16"]) == 2
    err = capsys.readouterr().err.strip()
    assert "stray byte" in err and str(src) in err and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == [src]


def test_info_missing_file_exit_code(tmp_path, capsys):
    assert main(["info", str(tmp_path / "none.raw")]) == 2
    assert "no such file" in capsys.readouterr().err
