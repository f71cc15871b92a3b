"""Bad input: each case raises one EsuavError line that names the file and the problem."""

from __future__ import annotations

import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.raw.evt2_encode import dat_header, encode_dat, encode_evt2, raw_header, write_words
from dataset.raw.evt3_encode import write_evt3
from dataset.readers import open_recording

HDR3 = b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n"


def small() -> Events:
    return Events.from_arrays([1, 2, 3, 10, 600], [5, 5, 5, 6, 7], [100, 100, 100, 150, 151], [1, 1, 1, 0, 1])


def decode(path, **opts):
    rec = open_recording(path, **opts)
    return Events.concat(list(rec.chunks()))


def check(path, match, **opts):
    with pytest.raises(EsuavError, match=match) as e:
        decode(path, **opts)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_missing_and_empty(tmp_path):
    check(tmp_path / "nope.raw", "no such file")
    (tmp_path / "e.raw").write_bytes(b"")
    check(tmp_path / "e.raw", "empty file")


def test_header_only(tmp_path):
    (tmp_path / "h.raw").write_bytes(HDR3)
    check(tmp_path / "h.raw", "no event data")


def test_evt3_odd_trailing_byte(tmp_path):
    path = tmp_path / "a.raw"
    write_evt3(path, small(), width=640, height=480)
    path.write_bytes(path.read_bytes() + b"\x01")
    check(path, "1 stray byte.*partial 16-bit EVT 3.0 word")


def test_evt2_partial_word(tmp_path):
    path = tmp_path / "a.raw"
    write_words(path, raw_header("2.0", 640, 480), encode_evt2(small()))
    path.write_bytes(path.read_bytes()[:-3])
    check(path, "1 stray byte.*32-bit")


def test_dat_partial_record(tmp_path):
    path = tmp_path / "a.dat"
    write_words(path, dat_header(640, 480), encode_dat(small()))
    path.write_bytes(path.read_bytes() + b"\x00" * 5)
    check(path, "5 stray byte.*DAT record")


def test_cut_vector(tmp_path):
    path = tmp_path / "v.raw"
    words = np.array([0x8001, 0x6005, 0x0003, 0x2004, 0x3010], "<u2")  # ... VECT_BASE_X, then the file ends
    path.write_bytes(HDR3 + words.tobytes())
    check(path, "ends inside a vector")


def test_garbage_and_unknown_headers(tmp_path):
    (tmp_path / "g.raw").write_bytes(b"% hello there\n% nothing useful\n" + b"\x00\x80" * 8)
    check(tmp_path / "g.raw", "names no event format")
    (tmp_path / "u.raw").write_bytes(b"% evt 4.0\n% geometry 640x480\n" + b"\x00\x80" * 8)
    check(tmp_path / "u.raw", "unsupported RAW event format 'evt 4.0'")
    (tmp_path / "b.raw").write_bytes(bytes(range(256)) * 4)
    check(tmp_path / "b.raw", "unrecognised recording format")


def test_no_geometry_needs_width_height(tmp_path):
    path = tmp_path / "n.raw"
    path.write_bytes(b"% evt 3.0\n% plugin_name some_future_sensor\n" + np.array([0x8001, 0x0001, 0x2001], "<u2").tobytes())
    check(path, "pass --width and --height")
    assert decode(path, width=32, height=32).size == 1


def test_extension_that_lies(tmp_path):
    path = tmp_path / "really_dat.raw"
    write_words(path, dat_header(640, 480), encode_dat(small()))
    check(path, "extension says .raw but the content is dat")
    assert decode(path, format="dat").size == 5  # forcing the format reads it


def test_out_of_range_coordinates(tmp_path):
    path = tmp_path / "o.raw"
    # geometry says 640x480 but an event sits at x = 700
    words = np.array([0x8001, 0x6005, 0x0003, 0x2000 | 700], "<u2")
    path.write_bytes(HDR3 + words.tobytes())
    check(path, "x=700, y=3 lies outside the 640x480 sensor")
    p2 = tmp_path / "o.dat"
    write_words(p2, dat_header(64, 48), encode_dat(small()))
    check(p2, "x=600, y=7 lies outside the 64x48 sensor")
