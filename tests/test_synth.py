"""Synthetic scenes: determinism, exact labels, fragmented drones, RAW round trip, clutter and noise as label 0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from dataset.errors import EsuavError
from dataset.eventfile import EventFile
from dataset.events import Events
from dataset.synth import SensorConfig, generate_scene, write_scene
from dataset.synth.scene import SceneConfig, Simulator
from dataset.synth.trajectory import Plan

W, H = 640, 360
ARGS = dict(seed=1, duration_s=0.6, drones=3, width=W, height=H)


@pytest.fixture(scope="module")
def scene():
    return generate_scene(**ARGS)


def _keys(ev: Events) -> np.ndarray:
    return ((ev.t.astype(np.int64) * 2048 + ev.x) * 2048 + ev.y) * 2 + ev.p


def test_same_seed_same_events_other_seed_other_events(scene):
    again = generate_scene(**ARGS)
    for a, b in zip(scene.events, again.events):
        assert np.array_equal(a, b)
    assert np.array_equal(scene.label, again.label) and np.array_equal(scene.target, again.target)
    for name in scene.tables:
        for col in scene.tables[name]:
            assert np.array_equal(scene.tables[name][col], again.tables[name][col])
    other = generate_scene(**{**ARGS, "seed": 2})
    assert other.events.size != scene.events.size or not np.array_equal(other.events.x, scene.events.x)


def test_events_are_sorted_inside_the_sensor_with_both_polarities(scene):
    ev = scene.events
    assert np.all(np.diff(ev.t) >= 0)
    assert ev.t[0] >= 0 and ev.t[-1] < 600_000
    assert int(ev.x.max()) < W and int(ev.y.max()) < H
    assert 0.3 < ev.p.mean() < 0.7


def test_streamed_file_equals_the_in_memory_scene(scene, tmp_path):
    out = tmp_path / "s.h5"
    summary = write_scene(out, **ARGS)
    assert summary["events"] == scene.events.size
    with EventFile(out) as f:
        assert (f.info.width, f.info.height) == (W, H)
        ev = f.read()
        for a, b in zip(ev, scene.events):
            assert np.array_equal(a, b)
        assert np.array_equal(f.read_labels("label"), scene.label)
        assert np.array_equal(f.read_labels("target"), scene.target)
        tables = f.tables
    for name in ("gt_drones", "gt_parts"):
        for col, v in scene.tables[name].items():
            assert np.array_equal(tables[name][col], v), (name, col)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_every_labelled_event_lies_in_its_drones_box_for_that_millisecond(scene):
    ev, tgt = scene.events, scene.target
    g = scene.tables["gt_drones"]
    lab = np.nonzero(scene.label)[0]
    assert set(np.unique(tgt[lab])) == {1, 2, 3}  # every drone of the scene is seen
    assert np.array_equal(scene.label.astype(bool), tgt > 0)
    row_key = g["t_us"] // 1000 * 10 + g["target"]
    assert np.all(np.diff(row_key) > 0)
    ev_key = ev.t[lab] // 1000 * 10 + tgt[lab]
    pos = np.searchsorted(row_key, ev_key)
    assert np.all(row_key[pos] == ev_key), "a drone event in a millisecond without a truth row"
    x, y = ev.x[lab].astype(int), ev.y[lab].astype(int)
    assert np.all((g["x0"][pos] <= x) & (x <= g["x1"][pos]) & (g["y0"][pos] <= y) & (y <= g["y1"][pos]))
    # the per-millisecond event counts agree with an independent count of the labels
    counts = np.bincount(pos, minlength=row_key.size)
    assert np.array_equal(counts, g["n_events"])
    # boxes are small: most drones are under 32x32 px
    w = g["x1"] - g["x0"] + 1
    assert np.median(w) < 40


def test_every_drone_breaks_into_several_blobs(scene):
    """Connected components (8-neighbourhood) of one drone's events in 10 ms windows: >= 2 blobs of >= 5 events."""
    ev = scene.events
    for d in (1, 2, 3):
        m = scene.target == d
        t, x, y = ev.t[m], ev.x[m], ev.y[m]
        best = 0
        for w0 in range(0, 600_000, 10_000):
            k = (t >= w0) & (t < w0 + 10_000)
            if k.sum() < 10:
                continue
            img = np.zeros((H, W), np.int32)
            np.add.at(img, (y[k], x[k]), 1)
            comp, n = ndimage.label(img > 0, structure=np.ones((3, 3)))
            sizes = ndimage.sum(img, comp, np.arange(1, n + 1))
            best = max(best, int((sizes >= 5).sum()))
        assert best >= 2, f"drone {d} never shows more than one blob"


def test_parts_table_locates_the_emitting_parts(scene):
    ev, tgt, part = scene.events, scene.target, scene.part
    g = scene.tables["gt_parts"]
    lab = np.nonzero(scene.label)[0]
    assert np.all(part[lab] >= 0) and np.all(part[scene.label == 0] == -1)
    key = (g["t_us"] // 1000 * 10 + g["target"]) * 16 + g["part"]
    assert np.all(np.diff(key) > 0)
    ek = (ev.t[lab] // 1000 * 10 + tgt[lab]) * 16 + part[lab]
    pos = np.searchsorted(key, ek)
    assert np.all(key[pos] == ek)
    assert np.array_equal(np.bincount(pos, minlength=key.size), g["n_events"])
    d = np.hypot(ev.x[lab] - g["cx"][pos], ev.y[lab] - g["cy"][pos])
    assert np.all(d <= g["radius_px"][pos] + 2.5)  # anti-aliased edge and sub-ms motion
    # bodies and rotors both fire: the parts a tracker would seed on
    assert {0, 1, 2, 3, 4} <= set(np.unique(g["part"]))


def test_clutter_and_noise_are_labelled_zero(scene):
    """The same scene without drones holds only clutter and noise; all of it reappears in the scene, labelled 0."""
    bare = generate_scene(**{**ARGS, "drones": 0})
    assert bare.label.sum() == 0 and bare.tables["gt_drones"]["t_us"].size == 0
    kb, ka = _keys(bare.events), _keys(scene.events)
    found = np.isin(kb, ka)
    assert found.mean() > 0.98  # only where a drone passes in front of clutter can they differ
    matched = np.isin(ka, kb[found])
    assert matched.sum() >= 0.98 * bare.events.size
    assert np.all(scene.label[matched] == 0)
    # and clutter makes many of them: far more than the noise alone
    quiet = generate_scene(**{**ARGS, "drones": 0, "clutter": False})
    assert bare.events.size > 1.3 * quiet.events.size


def test_noise_rate_and_polarity_follow_the_sensor_config():
    cfg = SensorConfig(noise_hz=0.5, noise_on_fraction=0.7, hot_pixels_per_mpx=0.0)
    s = generate_scene(seed=4, duration_s=0.5, drones=0, clutter=False, width=320, height=180, sensor=cfg)
    expected = 0.5 * 320 * 180 * 0.5
    assert abs(s.events.size - expected) < 5 * np.sqrt(expected) + 0.02 * expected
    assert abs(s.events.p.mean() - 0.7) < 0.02


def test_pixels_respect_the_refractory_period():
    cfg = SensorConfig(noise_hz=0.0, hot_pixels_per_mpx=0.0, refractory_us=300)
    s = generate_scene(seed=5, duration_s=0.4, drones=2, width=W, height=H, sensor=cfg)
    ev = s.events
    assert ev.size > 1000
    pix = ev.y.astype(np.int64) * W + ev.x
    o = np.lexsort((ev.t, pix))
    same = np.diff(pix[o]) == 0
    gaps = np.diff(ev.t[o])[same]
    assert gaps.size > 100 and gaps.min() >= 300


def test_a_hovering_drone_still_fires_from_its_rotors():
    cfg = SceneConfig(seed=3, duration_s=0.3, drones=1, width=320, height=180, clutter=False,
                      sensor=SensorConfig(noise_hz=0.0, hot_pixels_per_mpx=0.0))
    sim = Simulator(cfg)
    d = sim.drones[0]
    d.plan = Plan(*(np.array([v], float) for v in (0.0, 160.0, 60.0, 0.0, 0.0)))  # still, in the sky
    d.wob_a, d.yaw_rate = 0.0, 0.0
    d.drop = type(d.drop)(np.zeros(0), np.zeros(0), np.zeros(0))
    chunks = list(sim.chunks())
    tag = np.concatenate([c.tag for c in chunks])
    part = tag & 15
    late = np.concatenate([c.events.t for c in chunks]) >= 100_000
    rotor = (tag >= 16) & (part >= 1) & (part <= 4) & late
    assert rotor.sum() > 100  # ~0.2 s of hovering: the blades keep firing
    assert set(np.unique(part[rotor])) == {1, 2, 3, 4}
    assert ((tag >= 16) & (part == 0) & late).sum() == 0  # a body that does not move does not fire


def test_event_rate_scale_adds_clutter_and_noise():
    small = generate_scene(seed=6, duration_s=0.3, drones=1, width=W, height=H, event_rate_scale=0.5)
    big = generate_scene(seed=6, duration_s=0.3, drones=1, width=W, height=H, event_rate_scale=3.0)
    assert big.events.size > 2.0 * small.events.size


def test_raw_output_decodes_to_exactly_the_event_file(tmp_path):
    from dataset.readers import open_recording

    h5, raw = tmp_path / "s.h5", tmp_path / "s.raw"
    write_scene(h5, raw_out=raw, seed=2, duration_s=0.3, drones=2, width=W, height=H)
    rec = open_recording(raw)
    assert (rec.info.width, rec.info.height, rec.info.format) == (W, H, "evt3")
    dec = Events.concat(list(rec.chunks()))
    with EventFile(h5) as f:
        ev = f.read()
    assert dec.size == ev.size > 0
    for a, b in zip(dec, ev):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [dict(duration_s=0.0), dict(duration_s=float("nan")), dict(drones=-1),
                                 dict(render_hz=1500), dict(width=8), dict(event_rate_scale=-1.0)])
def test_bad_parameters_raise_one_clear_error(bad, tmp_path):
    args = {**ARGS, "duration_s": 0.1, **bad}
    with pytest.raises(EsuavError):
        generate_scene(**args)
    with pytest.raises(EsuavError):
        write_scene(tmp_path / "x.h5", **args)
    assert not list(tmp_path.iterdir())
