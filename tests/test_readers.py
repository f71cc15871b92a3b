"""Readers other than EVT 3.0: EVT 2.0 / 2.1 / DAT round trips and real files, npz, CSV, DSEC and Metavision
HDF5, AEDAT4's optional dependency."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.raw.evt2_encode import (dat_header, encode_dat, encode_evt2, encode_evt21, raw_header,
                                     write_words)
from dataset.readers import open_recording


def events(n=20_000, seed=3, w=640, h=480, t0=1_000_000) -> Events:
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.choice([0, 0, 0, 1, 2, 70, 5000], n))
    x, y, p = rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n)
    x[100:400] = np.arange(300)  # a dense row: multi-bit EVT 2.1 masks
    y[100:400], p[100:400], t[100:400] = 9, 1, t[100]
    o = np.lexsort((x, p, y, t))
    return Events.from_arrays(x[o], y[o], t[o], p[o])


def read_all(path, **opts) -> tuple[Events, object]:
    rec = open_recording(path, **opts)
    return Events.concat(list(rec.chunks(777))), rec


def assert_same(a: Events, b: Events) -> None:
    assert a.size == b.size
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def test_evt2_round_trip(tmp_path):
    ev = events()
    path = tmp_path / "a.raw"
    write_words(path, raw_header("2.0", 640, 480), encode_evt2(ev))
    got, rec = read_all(path)
    assert rec.info.format == "evt2" and (rec.info.width, rec.info.height) == (640, 480)
    assert_same(got, ev)


@pytest.mark.parametrize("legacy", [False, True])
def test_evt21_round_trip_both_layouts(tmp_path, legacy):
    ev = events(w=1280, h=720)
    words = encode_evt21(ev, legacy=legacy)
    std = encode_evt21(ev)
    assert np.count_nonzero((std >> np.uint64(60)) <= 1) < ev.size - 250  # the dense row shares vector words
    path = tmp_path / "a.raw"
    write_words(path, raw_header("2.1", 1280, 720, ";endianness=legacy" if legacy else ""), words)
    got, rec = read_all(path)
    assert rec.info.extra["evt21_layout"] == ("legacy" if legacy else "standard")
    assert_same(got, ev)


def test_dat_round_trip_and_header_geometry(tmp_path):
    ev = events(w=304, h=240)
    path = tmp_path / "a.dat"
    write_words(path, dat_header(304, 240), encode_dat(ev))
    got, rec = read_all(path)
    assert (rec.info.format, rec.info.width, rec.info.height, rec.info.n_events) == ("dat", 304, 240, ev.size)
    assert_same(got, ev)


def _numpy_evt2(words: np.ndarray) -> Events:
    """Independent vectorised EVT 2.0 decoder (no wrap): forward-filled TIME_HIGH."""
    w = words.astype(np.int64)
    typ = w >> 28
    is_th = typ == 8
    th_idx = np.where(is_th, np.arange(w.size), -1)
    last_th = np.maximum.accumulate(th_idx)
    cd = (typ <= 1) & (last_th >= 0)
    high = (w[last_th[cd]] & 0x0FFFFFFF)
    return Events.from_arrays((w[cd] >> 11) & 0x7FF, w[cd] & 0x7FF, (high << 6) | ((w[cd] >> 22) & 63), typ[cd])


def test_real_spinner_evt2(real_data):
    path = real_data / "spinner_evt2.raw"
    got, rec = read_all(path)
    assert (rec.info.format, rec.info.width, rec.info.height) == ("evt2", 640, 480)
    assert got.size == 539_481
    assert (int(got.t.min()), int(got.t.max())) == (1_317_888, 1_367_888)
    assert int(got.x.max()) < 640 and int(got.y.max()) < 480
    ref = _numpy_evt2(np.frombuffer(path.read_bytes()[rec.header.size:], "<u4"))
    assert_same(got, ref)


def test_real_ncars_dat(real_data):
    path = real_data / "ncars_obj_004397_td.dat"
    got, rec = read_all(path)
    assert got.size == 4_407 and rec.info.format == "dat"
    raw = np.frombuffer(path.read_bytes()[rec.header.size + 2:], "<u4").reshape(-1, 2)
    np.testing.assert_array_equal(got.t, raw[:, 0])
    np.testing.assert_array_equal(got.x, raw[:, 1] & 0x3FFF)
    np.testing.assert_array_equal(got.y, (raw[:, 1] >> 14) & 0x3FFF)
    assert int(got.x.max()) < rec.info.width and int(got.y.max()) < rec.info.height


def test_real_ncars_dat_agrees_with_expelliarmus(real_data):
    """Cross-check with an independent decoder (expelliarmus: the ``bench`` extra, skipped without it)."""
    expelliarmus = pytest.importorskip("expelliarmus")
    path = real_data / "ncars_obj_004397_td.dat"
    got, _ = read_all(path)
    ref = expelliarmus.Wizard(encoding="dat").read(str(path))
    np.testing.assert_array_equal(got.t, ref["t"])
    np.testing.assert_array_equal(got.x, ref["x"])
    np.testing.assert_array_equal(got.p, ref["p"])


# -- npz ---------------------------------------------------------------------------------------------
def test_evuav_npz_matrix_with_labels(tmp_path):
    ev = events(n=5000, w=346, h=260)
    label = (ev.x > 200).astype(np.float64)
    ident = np.where(label > 0, 2, 0)
    mat = np.stack([ev.x, ev.y, ev.t, np.where(ev.p == 1, 1, -1), label, ident], axis=1).astype(np.float64)
    path = tmp_path / "test_000.npz"
    np.savez_compressed(path, events=mat)
    rec = open_recording(path)
    assert (rec.info.width, rec.info.height) == (346, 260) and rec.label_names == ("label", "target")
    parts = list(rec.chunks_with_labels(999))
    got = Events.concat([e for e, _ in parts])
    assert_same(got, ev)
    np.testing.assert_array_equal(np.concatenate([l["label"] for _, l in parts]), label.astype(np.uint8))
    np.testing.assert_array_equal(np.concatenate([l["target"] for _, l in parts]), ident)


def test_npz_named_columns(tmp_path):
    ev = events(n=3000, w=1280, h=720)
    path = tmp_path / "a.npz"
    np.savez(path, x=ev.x, y=ev.y, timestamp=ev.t, polarity=np.where(ev.p == 1, 1, -1).astype(np.int8))
    got, rec = read_all(path)
    assert rec.info.extra["geometry_from"] == "data" and rec.label_names == ()
    assert_same(got, ev)


# -- CSV / TXT ---------------------------------------------------------------------------------------
def _csv(path, ev, order, header=False, sep=",", seconds=False):
    cols = {"t": ev.t / 1e6 if seconds else ev.t, "x": ev.x, "y": ev.y, "p": ev.p}
    with open(path, "w") as f:
        if header:
            f.write(sep.join({"t": "timestamp", "x": "x", "y": "y", "p": "polarity"}[c] for c in order) + "\n")
        for row in zip(*(cols[c] for c in order)):
            f.write(sep.join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in row) + "\n")


@pytest.mark.parametrize("order,header,sep,fmt", [
    ("txyp", True, ",", None), ("xypt", True, " ", None),  # header lines name the order
    ("txyp", False, ",", None), ("xypt", False, " ", None),  # inferred from the data
    ("xypt", False, ",", "csv-xypt"),  # forced (AEMOT order)
])
def test_csv_orders(tmp_path, order, header, sep, fmt):
    ev = events(n=2000, w=346, h=260)
    path = tmp_path / "ev.csv"
    _csv(path, ev, order, header, sep)
    got, rec = read_all(path, format=fmt)
    assert rec.info.extra["columns"] == order
    assert_same(got, ev)


def test_txt_seconds(tmp_path):
    ev = events(n=500)
    path = tmp_path / "ev.txt"
    _csv(path, ev, "txyp", sep=" ", seconds=True)
    got, rec = read_all(path, width=640, height=480)
    assert rec.info.extra["time_unit"] == "s"
    assert_same(got, ev)


def test_csv_ambiguous_needs_format(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("1,1,1,1\n1,1,1,1\n")
    with pytest.raises(EsuavError, match="--format csv-txyp"):
        open_recording(path)


# -- HDF5 --------------------------------------------------------------------------------------------
def test_dsec_style_hdf5(tmp_path):
    ev = events(n=10_000, t0=0)
    path = tmp_path / "dsec.h5"
    with h5py.File(path, "w") as h:
        g = h.create_group("events")
        g["x"], g["y"], g["p"] = ev.x, ev.y, ev.p
        g["t"] = ev.t.astype(np.uint32)
        h["t_offset"] = np.int64(5_000_000)
        ks = np.arange(int(ev.t[-1]) // 1000 + 1)
        h["ms_to_idx"] = np.searchsorted(ev.t, ks * 1000, side="left").astype(np.uint64)
    rec = open_recording(path)
    got = Events.concat(list(rec.chunks(3333)))
    np.testing.assert_array_equal(got.t, ev.t + 5_000_000)
    t0, t1 = 5_000_000 + int(ev.t[2000]) + 1, 5_000_000 + int(ev.t[7000])
    win = rec.window(t0, t1)
    sel = (got.t >= t0) & (got.t < t1)
    assert_same(win, got.take(np.nonzero(sel)[0]))


def _metavision(path, ev, **dset_opts):
    dt = np.dtype([("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    a = np.empty(ev.size, dt)
    a["x"], a["y"], a["p"], a["t"] = ev.x, ev.y, ev.p, ev.t
    with h5py.File(path, "w") as h:
        h.attrs["geometry"] = "1280x720"
        d = h.create_group("CD").create_dataset("events", data=a if not dset_opts else None,
                                                shape=a.shape, dtype=dt, chunks=(1024,), **dset_opts)
    return a


def test_metavision_hdf5(tmp_path):
    ev = events(n=4000, w=1280, h=720)
    path = tmp_path / "rec.hdf5"
    _metavision(path, ev)
    got, rec = read_all(path)
    assert (rec.info.format, rec.info.width, rec.info.height) == ("metavision-hdf5", 1280, 720)
    assert_same(got, ev)


def test_metavision_ecf_missing_names_the_plugin(tmp_path):
    if h5py.h5z.filter_avail(36559):
        pytest.skip("the ECF plugin is installed here")
    path = tmp_path / "ecf.hdf5"
    dt = np.dtype([("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    with h5py.File(path, "w") as h:
        d = h.create_group("CD").create_dataset("events", shape=(1024,), dtype=dt, chunks=(1024,),
                                                compression=36559, allow_unknown_filter=True)
        d.id.write_direct_chunk((0,), b"\x00" * 64)
    with pytest.raises(EsuavError, match="hdf5_ecf.*HDF5_PLUGIN_PATH") as e:
        open_recording(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


def test_aedat4_without_package(tmp_path, monkeypatch):
    import dataset.readers.aedat4 as mod

    monkeypatch.setattr(mod, "_import_aedat", lambda: None)
    path = tmp_path / "a.aedat4"
    path.write_bytes(b"#!AER-DAT4.0\r\n" + b"\x00" * 64)
    with pytest.raises(EsuavError, match="pip install aedat"):
        open_recording(path)
