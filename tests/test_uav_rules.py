"""Two rules of the UAV layer (docs/tracker.md, Rules): a UAV that leaves the sensor waits at its exit and takes
its drone back when it returns there; a hovering UAV spawns no sibling blob on static clutter beside it."""

from __future__ import annotations

import numpy as np

from tracker.testing import GaussBlob, blob_scene
from tracker.uav.options import UavOptions
from tracker.uav.state import auto_target, is_auto_id
from tracker.uav.tracker import UavTracker

W, H = 640, 480


def _run(ev, x, y, **options):
    """(assign, label, target) of one UAV seeded at (x, y) px at t 0 with ``options``, over ``ev`` in chunks."""
    trk = UavTracker(width=W, height=H, uavs={1: UavOptions(**options)})
    trk.seed(blob_id=1, target=1, t_us=0, x=x, y=y)
    cuts = list(range(0, ev.size, 30_000)) + [ev.size]
    outs = [trk.step(ev.slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:])]
    return tuple(np.concatenate([getattr(o, f) for o in outs]) for f in ("assign", "label", "target"))


def exit_scene(seed=5):
    """A drone flies out over the left edge (at 100 ms) and comes back 15 px lower 600 ms later."""
    out = GaussBlob(x0=40, y0=200, vx=-400, vy=0, s1=3, s2=2.5, rate=8000, t1_us=200_000, target=1)
    back = GaussBlob(x0=0, y0=215, vx=300, vy=10, s1=3, s2=2.5, rate=8000, t0_us=700_000, t1_us=1_200_000,
                     target=1)
    return blob_scene([out, back], width=W, height=H, duration_us=1_200_000, noise_rate=2e4, seed=seed)


def test_a_drone_that_comes_back_where_it_left_is_reacquired_under_its_uav():
    ev, src = exit_scene()
    back = (ev.t >= 720_000) & (src == 1)  # blob_scene's source: the index of the emitting blob
    gone = (ev.t >= 200_000) & (ev.t < 700_000)
    res = {reentry_us: _run(ev, 40.0, 200.0, reentry_us=reentry_us) for reentry_us in (3_000_000, 0)}
    assign, lab, tgt = res[3_000_000]
    assert float(np.mean(lab[back] > 0)) > 0.8
    ids = np.unique(assign[back & (assign > 0)])
    assert ids.size >= 1 and all(is_auto_id(int(b)) and auto_target(int(b)) == 1 for b in ids)
    assert np.all(tgt[lab > 0] == 1)
    assert int(lab[gone].sum()) < 20  # nothing labelled while it was away
    # without the wait the UAV ends at the edge and the returning drone stays unlabelled
    assert float(np.mean(res[0][1][back] > 0)) < 0.05


def hover_scene(seed=6):
    """A hovering drone with a static piece of clutter (a tree's tip, target 0) 24 px beside it."""
    drone = GaussBlob(x0=300, y0=240, s1=3, s2=3, rate=6000, target=1)
    clutter = GaussBlob(x0=324, y0=240, s1=3, s2=3, rate=6000, t0_us=100_000, target=0)
    return blob_scene([drone, clutter], width=W, height=H, duration_us=600_000, noise_rate=2e4, seed=seed)


def test_a_hovering_uav_spawns_no_sibling_on_static_clutter_beside_it():
    ev, src = hover_scene()
    drone = (ev.t >= 150_000) & (src == 0)  # blob_scene's source: the index of the emitting blob
    clutter = (ev.t >= 150_000) & (src == 1)
    res = {v_min: _run(ev, 300.0, 240.0, fragment_min_speed_px_s=v_min) for v_min in (75.0, 0.0)}
    assign, lab, _ = res[75.0]
    assert float(np.mean(lab[drone] > 0)) > 0.95
    assert float(np.mean(lab[clutter] > 0)) < 0.05
    assert not is_auto_id(assign[assign > 0]).any()
    # the velocity test alone (no minimum speed) does take the clutter for a part of the drone
    assert float(np.mean(res[0.0][1][clutter] > 0)) > 0.5
