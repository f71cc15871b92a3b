"""Scene families of ``esuav synth`` (dataset/synth/families.py): each generates, its ground truth is
consistent with its events, its drones follow the family's ranges, and a seed fixes the scene."""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from dataset.synth import generate_scene
from dataset.synth.api import _config
from dataset.synth.defaults import FAMILY_NAMES
from dataset.synth.families import FAMILIES, HELD_OUT, TRAIN
from dataset.synth.objects import N_PARTS
from dataset.synth.scene import SceneConfig, Simulator
from dataset.synth.sensor import SensorConfig

W, H = 640, 360
DUR = 0.25


def _scene(family: str, seed: int):
    return generate_scene(seed=seed, duration_s=DUR, drones=3, width=W, height=H, family=family)


def test_family_names_and_split_cover_every_family():
    assert tuple(FAMILIES) == FAMILY_NAMES  # the command line's list (a light module) matches the families
    assert set(TRAIN) | set(HELD_OUT) == set(FAMILIES) and not set(TRAIN) & set(HELD_OUT)
    spans = [FAMILIES[f]["drone_span_px"] for f in FAMILIES]
    assert min(s[0] for s in spans) == 2.0 and max(s[1] for s in spans) == 40.0


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_ground_truth_is_consistent(family):
    sc = _scene(family, seed=11)
    cfg = sc.config
    assert cfg.family == family
    ev, g = sc.events, sc.tables["gt_drones"]
    lab = sc.label.astype(bool)
    assert lab.any(), "the family's drones fire"
    assert np.array_equal(lab, sc.target > 0) and np.all(sc.part[lab] >= 0) and np.all(sc.part[lab] < N_PARTS)
    # every drone event lies inside its drone's box of that millisecond
    key_gt = g["t_us"].astype(np.int64) * 1000 + g["target"]
    order = np.argsort(key_gt)
    key_ev = (ev.t[lab] // 1000 * 1000).astype(np.int64) * 1000 + sc.target[lab]
    pos = order[np.searchsorted(key_gt[order], key_ev)]
    assert np.array_equal(key_gt[pos], key_ev)
    x, y = ev.x[lab].astype(np.int64), ev.y[lab].astype(np.int64)
    assert np.all((x >= g["x0"][pos]) & (x <= g["x1"][pos]) & (y >= g["y0"][pos]) & (y <= g["y1"][pos]))
    # per-row event counts are the labelled events counted independently
    counts = np.bincount(pos, minlength=g["t_us"].size)
    assert np.array_equal(counts, g["n_events"])
    # the drones' sizes and models come from the family's ranges
    fam = FAMILIES[family]
    sim = Simulator(cfg)
    lo, hi = fam["drone_span_px"]
    assert all(lo <= d.span <= hi for d in sim.drones)
    assert {d.model for d in sim.drones} <= set(fam["drone_models"])
    # the file's config records the family and its values
    d = cfg.to_dict()
    assert d["family"] == family and cfg.drone_models == fam["drone_models"]


@pytest.mark.parametrize("family", ["hexa-buildings", "windy-noisy"])
def test_family_is_deterministic_per_seed(family):
    a, b, c = _scene(family, 5), _scene(family, 5), _scene(family, 6)
    for k in ("x", "y", "t", "p"):
        assert np.array_equal(getattr(a.events, k), getattr(b.events, k))
    assert np.array_equal(a.target, b.target) and np.array_equal(a.part, b.part)
    assert a.events.size != c.events.size or not np.array_equal(a.events.t, c.events.t)


def test_models_draw_their_parts():
    """A hexacopter fires on its fifth and sixth rotors (parts 9, 10); a fixed-wing only on fuselage, propeller,
    wings and tail (0, 1, 5-7); a quad on parts 0-8."""
    seen = {}
    for model in ("quad", "hexa", "fixed-wing"):
        cfg = SceneConfig(seed=2, duration_s=0.2, drones=2, width=W, height=H, clutter=False,
                          drone_models=(model,), drone_span_px=(30.0, 40.0)).validate()
        sc = generate_scene(seed=2, duration_s=0.2, drones=2, width=W, height=H, clutter=False,
                            drone_span_px=(30.0, 40.0)) if model == "quad" else None
        sim = Simulator(cfg)
        parts = set()
        for ch in sim.chunks():
            tag = ch.tag[ch.tag >= 16]
            parts |= set((tag & 15).tolist())
        seen[model] = parts
        if sc is not None:
            assert parts == set(np.unique(sc.part[sc.part >= 0]).tolist())
    assert seen["quad"] <= set(range(9)) and {1, 2, 3, 4} <= seen["quad"]
    assert {9, 10} <= seen["hexa"]
    assert seen["fixed-wing"] <= {0, 1, 5, 6, 7} and {0, 5, 6} <= seen["fixed-wing"]


def test_refractory_spread_changes_the_pixel_periods_only_when_asked():
    base = Simulator(SceneConfig(seed=1, duration_s=0.01, drones=0, width=64, height=32))
    assert np.all(base.refr == 100)
    s = SensorConfig(refractory_sigma_us=60.0)
    spread = Simulator(SceneConfig(seed=1, duration_s=0.01, drones=0, width=64, height=32, sensor=s))
    assert spread.refr.min() >= 0 and 40 < spread.refr.std() < 80 and abs(spread.refr.mean() - 100) < 10


def test_default_config_records_no_variety_fields():
    """The default scene's stored config is the same as before families existed (the file's bytes follow it)."""
    d = _config(5, 0.6, 3, 1280, 720, True, 1.0, 1000, (16.0, 36.0), None).to_dict()
    for k in ("family", "drone_models", "background", "birds", "wind"):
        assert k not in d
    assert "refractory_sigma_us" not in d["sensor"]
    assert _config(5, 0.6, 3, 1280, 720, True, 1.0, 1000, (16.0, 36.0), None, "flock").to_dict()["birds"] == 6.0


def test_cli_family_option(tmp_path):
    out = tmp_path / "s.h5"
    r = subprocess.run([sys.executable, "-m", "dataset.cli", "synth", "--family", "tiny-drones", "--seed", "3",
                        "--duration", "0.1", "--width", "320", "--height", "180", "--out", str(out), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["family"] == "tiny-drones" and all(2.0 <= d["span_px"] <= 12.0 for d in summary["drones"])
    with h5py.File(out) as f:
        assert json.loads(f.attrs["synth_config"])["family"] == "tiny-drones"
    bad = subprocess.run([sys.executable, "-m", "dataset.cli", "synth", "--family", "nope", "--out",
                          str(tmp_path / "b.h5")], capture_output=True, text=True)
    assert bad.returncode == 2 and not (tmp_path / "b.h5").exists()


def _factors(name: str) -> dict[str, object]:
    """The factor values of a family (docs/detector.md, "Scene families and the split")."""
    f = {**SceneConfig().__dict__, **FAMILIES[name]}
    lo, hi = f["drone_span_px"]
    sizes = {b for b, (a, z) in {"small": (2, 8), "medium": (8, 30), "large": (30, 40)}.items() if lo < z and hi > a}
    clutter = set()
    if f["birds"] >= 6.0:
        clutter.add("flock")
    if f["trees"] >= 3.0 and f["wind"] >= 4.0:
        clutter.add("gale")
    if f["cars"] >= 2.0:
        clutter.add("traffic")
    fast = f["drone_speed_px_s"][1] > 300.0
    return {"models": set(f["drone_models"]), "sizes": sizes, "background": {f["background"]},
            "clutter": clutter, "noisy": {f["sensor"].noise_hz > SensorConfig().noise_hz}, "fast": {fast}}


def test_split_is_compositional():
    """Every factor value of a held-out family occurs in some training family, and no training family has a
    held-out family's combination of drone model, size, background, clutter and sensor."""
    train = {t: _factors(t) for t in TRAIN}
    for h in HELD_OUT:
        fh = _factors(h)
        for k, vals in fh.items():
            for v in vals:
                assert any(v in ft[k] for ft in train.values()), (h, k, v)
        for t, ft in train.items():
            same = all(fh[k] <= ft[k] for k in fh if fh[k]) and fh["clutter"] == ft["clutter"]
            assert not same, f"held-out {h} is a subset of training family {t}"
