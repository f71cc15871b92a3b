"""The review queue (tracker.review, annotator.review) and ``esuav review``: a scene with a known fade and a known
loss lists both at the right times and places; the CLI prints the list the annotator's model shows; decisions
are stored in the project and nothing else in it changes; the timeline lanes match the trackers' spans."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dataset.cli import main as esuav
from dataset.eventfile import write_event_file
from tracker.testing import GaussBlob, blob_scene

from annotator import timeline as TL
from annotator.model import Annotation
from annotator.panels import REVIEW_HOTKEYS
from annotator.review import ReviewQueue, review_input
from tracker.review import DETECTORS, REASONS, Problem, ReviewParams, rank, review

W, H = 1280, 720
FADE_US = 1_000_000  # drone 1 stops firing for 150 ms here
DASH_US = 600_000  # drone 2 dashes away at 2,500 px/s here: its tracker loses it


def scene(tmp_path):
    blobs = [GaussBlob(x0=150, y0=200, vx=40, vy=0, rate=6000, t0_us=0, t1_us=FADE_US, target=1),
             GaussBlob(x0=190, y0=200, vx=40, vy=0, rate=6000, t0_us=FADE_US + 150_000, t1_us=2_000_000, target=1),
             GaussBlob(x0=300, y0=350, vx=150, vy=0, rate=6000, t0_us=0, t1_us=DASH_US, target=2),
             GaussBlob(x0=390, y0=350, vx=2500, vy=-300, rate=6000, t0_us=DASH_US, t1_us=700_000, target=2),
             GaussBlob(x0=640, y0=320, vx=100, vy=0, rate=6000, t0_us=700_000, t1_us=2_000_000, target=2)]
    ev, _ = blob_scene(blobs, width=W, height=H, duration_us=2_000_000, noise_rate=50_000, seed=1)
    rec = tmp_path / "scene.h5"
    write_event_file(rec, ev, width=W, height=H)
    return rec


@pytest.fixture(scope="module")
def propagated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("review")
    rec = scene(tmp)
    ann = Annotation.open(rec)
    ann.add_seed(t_us=20_000, x=151.0, y=200.0)
    ann.add_seed(t_us=20_000, x=303.0, y=350.0)
    ann.wait()
    ann.propagate().wait()
    q = ReviewQueue(ann)
    q.refresh()
    yield ann, q
    ann.close()


def test_fade_and_loss_are_listed_at_their_time_and_place(propagated):
    ann, q = propagated
    assert q.found, "no problem found"
    # the fade: drone 1 at x = 150 + 40 t px, y = 200, from 1.0 s to 1.15 s
    fade = [p for p in q.found if p.target == 1 and FADE_US - 60_000 <= p.t_us <= FADE_US + 150_000]
    assert fade, q.found
    p = fade[0]
    assert abs(p.x - (150 + 40 * FADE_US * 1e-6)) < 15 and abs(p.y - 200) < 15, p
    # the loss: drone 2 leaves its tracker at 0.6 s, from (390, 350) px
    loss = [p for p in q.found if p.target == 2 and DASH_US - 60_000 <= p.t_us <= DASH_US + 100_000]
    assert loss, q.found
    assert min(np.hypot(p.x - 390, p.y - 350) for p in loss) < 60, loss
    # nothing is reported for drone 1 while it flies steadily, before the fade
    assert not [p for p in q.found if p.target == 1 and p.t_us < FADE_US - 100_000], q.found
    # ranked: scores do not increase down the list
    s = [p.score for p in q.found]
    assert s == sorted(s, reverse=True)
    assert {p.reason for p in q.found} <= set(REASONS)


def test_review_is_a_pure_function_of_the_replay(propagated):
    ann, q = propagated
    inp = review_input(ann)
    assert review(inp) == review(inp) == q.found
    # each reason is one detector; the list takes a new one without other changes
    extra = lambda inp, prm: [Problem(123, 1.0, 2.0, 1, None, "custom", 5.0)]  # noqa: E731
    out = review(inp, detectors=DETECTORS + [extra])
    assert out[0].reason == "custom" and out[1:] == q.found


def test_rank_merges_close_problems_of_one_uav_and_reason():
    ps = [Problem(1_000_000, 0, 0, 1, 1, "lost", 0.5), Problem(1_050_000, 0, 0, 1, 1, "lost", 0.9),
          Problem(1_050_000, 0, 0, 2, 3, "lost", 0.4), Problem(2_000_000, 0, 0, 1, 1, "lost", 0.2)]
    out = rank(ps, merge_us=ReviewParams().merge_us)
    assert [(p.t_us, p.target, p.score) for p in out] == [(1_050_000, 1, 0.9), (1_050_000, 2, 0.4),
                                                          (2_000_000, 1, 0.2)]


def test_cli_json_equals_the_annotator_queue_and_decisions_persist(tmp_path, capsys):
    rec = scene(tmp_path)
    proj = tmp_path / "scene.esuav.json"
    ann = Annotation.open(rec, project=proj)
    try:
        ann.add_seed(t_us=20_000, x=151.0, y=200.0)
        ann.add_seed(t_us=20_000, x=303.0, y=350.0)
        ann.wait()
        ann.propagate().wait()
        q = ReviewQueue(ann)
        q.refresh()
        shown = [p.to_json() for p in q.open()]
        assert shown
        before = json.loads(proj.read_text())
        first = q.step(+1)
        q.decide("dismissed")
        after = json.loads(proj.read_text())
    finally:
        ann.close()
    # the decision is stored under extra.review; the trackers and the annotator's own state are untouched
    assert after["trackers"] == before["trackers"]
    assert after["extra"]["annotator"]["targets"] == before["extra"]["annotator"]["targets"]
    assert after["extra"]["review"]["dismissed"][0]["reason"] == first.reason
    # another tool's entry in extra survives the annotator's saves
    after["extra"]["other_tool"] = {"keep": 1}
    proj.write_text(json.dumps(after))

    assert esuav(["review", str(proj), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"problems": shown[1:]}
    assert esuav(["review", str(proj), "--json", "--all"]) == 0
    assert json.loads(capsys.readouterr().out) == {"problems": shown}
    assert esuav(["review", str(proj)]) == 0
    text = capsys.readouterr().out
    assert f"{len(shown)} problems ({len(shown) - 1} open, 0 reviewed, 1 dismissed)" in text

    ann = Annotation.open(proj)
    try:
        ann.save()
    finally:
        ann.close()
    assert json.loads(proj.read_text())["extra"]["other_tool"] == {"keep": 1}


def test_cli_bad_input(tmp_path, capsys):
    assert esuav(["review", str(tmp_path / "missing.json")]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert esuav(["review", str(bad)]) == 2
    assert bad.read_text() == "{not json"
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "esuav review: error" in err


def test_timeline_lanes_and_jumps(propagated):
    ann, _ = propagated
    inp = review_input(ann)
    ls = TL.lanes(inp)
    assert [(ln.uav, ln.tracker) for ln in ls] == [(1, None), (1, 1), (2, None), (2, 2)]
    # a tracker lane's spans are exactly where it has trajectory samples
    t = inp.tracks["t_us"][inp.tracks["blob_id"] == 2]
    trk2 = ls[3]
    assert trk2.spans[0][0] == t.min() and trk2.spans[-1][1] == t.max()
    assert TL.tracker_start(ls, 2) == t.min()
    end = TL.tracker_end(ls, 2)
    assert end is None or end[0] == trk2.spans[0][1]
    assert TL.next_seed(ls, 0) == 20_000 and TL.next_seed(ls, 20_000) is None
    assert TL.next_uav_event(ls, 2, 0) == 20_000
    img = TL.draw(ls, t0_us=inp.t_start_us, t1_us=inp.t_end_us, cursor_us=500_000, problems=ReviewQueue(ann).found)
    assert img.shape == (4 * TL.LANE_PX + 14, 560, 3)
    # the alive bar of tracker 2 is drawn in UAV 2's colour over its span, nowhere else on its lane
    from annotator.render import uav_colour

    row = img[3 * TL.LANE_PX + TL.LANE_PX // 2, TL.LABEL_PX:]
    on = np.all(row == np.array(uav_colour(2), np.uint8), axis=1)
    assert on.any() and not on[-5:].any() or trk2.spans[-1][1] >= inp.t_end_us - 2_000


def test_review_hotkeys_avoid_camera_keys():
    from annotator.app import HOTKEYS, VISER_CAMERA_KEYS

    for label, (key, mod) in REVIEW_HOTKEYS.items():
        assert key not in VISER_CAMERA_KEYS, label
        assert (key, mod) not in HOTKEYS.values(), label
    assert len(set(REVIEW_HOTKEYS.values())) == len(REVIEW_HOTKEYS)


def test_slow_steps_say_so_and_quick_ones_do_not():
    import io
    import threading

    from annotator.startup import slow_step

    out = io.StringIO()
    with slow_step("quick", after_s=0.5, stream=out):
        pass
    assert out.getvalue() == ""
    release = threading.Event()

    def said():
        return "slow ..." in out.getvalue()

    with slow_step("slow", after_s=0.05, every_s=10, stream=out):
        end = time.monotonic() + 10
        while not said() and time.monotonic() < end:  # the step lasts until it has been announced
            release.wait(0.01)
    lines = out.getvalue().splitlines()
    assert lines[0] == "esuav annotate: slow ..." and lines[-1].startswith("esuav annotate: slow: done in ")


def _auto_input(counts_uav1: np.ndarray, *, lost_events: bool):
    """A replay by hand: seeded tracker 1 (UAV 1) alive 0-1 s at x = 100 + 50 t px, an automatic blob of UAV 1
    (the UAV layer's id) taking over at 1 s until 2 s; the recording runs 3 s. ``lost_events``: unlabelled
    events keep arriving where the automatic blob was heading after it stops."""
    from tracker.project import TrackerSeed
    from tracker.review import ReviewInput
    from tracker.uav.state import auto_id

    auto = auto_id(1, 0, 1)
    t1 = np.arange(0, 1_000_000, 1000)
    t2 = np.arange(1_000_000, 2_000_000, 1000)
    t = np.concatenate([t1, t2])
    x = 100 + 50 * t * 1e-6
    tracks = {"blob_id": np.concatenate([np.full(t1.size, 1), np.full(t2.size, auto)]).astype(np.int64),
              "t_us": t.astype(np.int64), "x": x, "y": np.full(t.size, 300.0), "vx": np.full(t.size, 50.0),
              "vy": np.zeros(t.size), "l1": np.full(t.size, 2.0), "l2": np.full(t.size, 2.0)}
    rng = np.random.default_rng(0)

    def window(a, b):
        n_bg = 50
        ex, ey = rng.uniform(0, W, n_bg), rng.uniform(0, H, n_bg)
        if lost_events and a >= 2_000_000:
            cx = 100 + 50 * (0.5 * (a + b)) * 1e-6
            ex = np.concatenate([ex, cx + rng.normal(0, 1.5, 40)])
            ey = np.concatenate([ey, 300 + rng.normal(0, 1.5, 40)])
        return ex.astype(np.uint16), ey.astype(np.uint16), np.zeros(ex.size, np.int32)

    return ReviewInput(W, H, 0, 2_999_999, [(0, 3_000_000)], [TrackerSeed(id=1, target=1, t_us=0, x=100.0, y=300.0)],
                       tracks, 0, 50_000, {1: counts_uav1}, window), auto


def test_review_follows_the_uav_layer_automatic_blobs():
    """An automatic blob that takes over from the seeded tracker is the UAV still tracked (no gap, no loss
    while it lives); the UAV's loss is where its last blob stops with events still arriving ahead of it; a jump of
    the UAV's labelled events over twice their running level is a rate-rise at the automatic blob."""
    counts = np.full(60, 100, np.int64)
    counts[30:34] = 400  # 1.5-1.7 s: the UAV's blobs take on something else
    counts[40:] = 0  # the blobs end at 2 s
    inp, auto = _auto_input(counts, lost_events=True)
    found = review(inp)
    reasons = {(p.reason, p.t_us // 50_000) for p in found}
    assert not any(r == "gap" for r, _ in reasons), found
    assert not [p for p in found if p.reason == "lost" and p.t_us < 1_900_000], found
    lost = [p for p in found if p.reason == "lost"]
    assert len(lost) == 1 and abs(lost[0].t_us - 1_999_000) <= 2_000 and lost[0].tracker is None, found
    assert abs(lost[0].x - (100 + 50 * 2.0)) < 15 and abs(lost[0].y - 300) < 5
    rise = [p for p in found if p.reason == "rate-rise"]
    assert [p.t_us for p in rise] == [1_500_000], found
    assert rise[0].tracker is None and abs(rise[0].x - (100 + 50 * 1.525)) < 1.0  # the automatic blob then
    # the UAV's timeline lane runs on through the automatic blob; the tracker's lane ends with the tracker
    ls = TL.lanes(inp)
    assert [(ln.uav, ln.tracker) for ln in ls] == [(1, None), (1, 1)]
    assert ls[0].spans == [(0, 1_999_000)] and ls[1].spans == [(0, 999_000)]
    # without events ahead of it, the end of the last blob is no loss
    inp2, _ = _auto_input(counts, lost_events=False)
    assert not [p for p in review(inp2) if p.reason == "lost"]


def test_bin_edges_from_the_millisecond_index_equal_time_lookups(tmp_path):
    from dataset.events import Events

    from annotator.review import bin_edges
    from annotator.source import EventSource

    rng = np.random.default_rng(2)
    t = np.sort(np.concatenate([rng.integers(3_000, 400_000, 5000), rng.integers(700_000, 1_234_567, 5000),
                                np.full(30, 650_000)]))  # a 300 ms gap and 30 events in one microsecond
    ev = Events.from_arrays(rng.integers(0, W, t.size), rng.integers(0, H, t.size), t, rng.integers(0, 2, t.size))
    rec = tmp_path / "gaps.h5"
    write_event_file(rec, ev, width=W, height=H)
    src = EventSource.open(rec)
    try:
        t0 = src.t_start_us - src.t_start_us % 1000
        n_bins = -(-(src.t_end_us + 1 - t0) // 50_000)
        want = np.array([src.index_range(t0 + k * 50_000, t0 + k * 50_000)[0] for k in range(n_bins)]
                        + [src.n_events])
        assert src.file.ms_counts() is not None
        assert np.array_equal(bin_edges(src, t0, 50_000, n_bins), want)
        # the independent count: events per bin from the timestamps themselves
        assert np.array_equal(np.diff(bin_edges(src, t0, 50_000, n_bins)),
                              np.bincount((t - t0) // 50_000, minlength=n_bins))
    finally:
        src.close()


def test_split_flags_two_far_blobs_of_one_uav_at_the_newer_one():
    """Seeded tracker 1 of UAV 1 flies at y = 300; an automatic blob of UAV 1 appears at 0.5 s 20 px away (a
    fragment: no split) and one at 1.2 s 80 px away (supports 80 - 2 x 3 sqrt(9.21) = 62 px apart: a split)."""
    from tracker.project import TrackerSeed
    from tracker.review import ReviewInput, detect_split
    from tracker.uav.state import auto_id

    t = np.arange(0, 2_000_000, 1000)
    rows = [(np.full(t.size, 1), t, 100 + 50 * t * 1e-6, np.full(t.size, 300.0))]
    near = t[(t >= 500_000) & (t < 900_000)]
    rows.append((np.full(near.size, auto_id(1, 0, 1)), near, 120 + 50 * near * 1e-6, np.full(near.size, 300.0)))
    far = t[t >= 1_200_000]
    rows.append((np.full(far.size, auto_id(1, 1, 1)), far, 100 + 50 * far * 1e-6, np.full(far.size, 380.0)))
    bid, tt, x, y = (np.concatenate(c) for c in zip(*rows))
    n = bid.size
    tracks = {"blob_id": bid.astype(np.int64), "t_us": tt.astype(np.int64), "x": x, "y": y, "vx": np.full(n, 50.0),
              "vy": np.zeros(n), "l1": np.full(n, 1.0), "l2": np.full(n, 1.0)}
    empty = lambda a, b: (np.empty(0, np.uint16), np.empty(0, np.uint16), np.empty(0, np.int32))  # noqa: E731
    inp = ReviewInput(W, H, 0, 1_999_999, [(0, 2_000_000)], [TrackerSeed(id=1, target=1, t_us=0, x=100.0, y=300.0)],
                      tracks, 0, 50_000, {1: np.full(40, 100)}, empty)
    out = detect_split(inp, ReviewParams())
    assert [(p.t_us, p.reason, p.target, p.tracker) for p in out] == [(1_200_000, "split", 1, None)], out
    assert abs(out[0].x - (100 + 50 * 1.2)) < 1e-6 and out[0].y == 380.0
    assert [p for p in review(inp) if p.reason == "split"][0].t_us == 1_200_000


def _jump_input(*, drone_events: bool):
    """A replay by hand: seeded tracker 1 (UAV 1) follows its drone at x = 100 + 50 t px, y = 300 until 1 s; an
    automatic blob of UAV 1 starts at 1.05 s 150 px below (y = 450, on something else) and runs to 3 s.
    ``drone_events``: from 1 s on the drone keeps firing, unlabelled, on its path (40 events per 50 ms bin)."""
    from tracker.project import TrackerSeed
    from tracker.review import ReviewInput
    from tracker.uav.state import auto_id

    auto = auto_id(1, 0, 1)
    t1 = np.arange(0, 1_000_000, 1000)
    t2 = np.arange(1_050_000, 3_000_000, 1000)
    t = np.concatenate([t1, t2])
    tracks = {"blob_id": np.concatenate([np.full(t1.size, 1), np.full(t2.size, auto)]).astype(np.int64),
              "t_us": t.astype(np.int64), "x": 100 + 50 * t * 1e-6,
              "y": np.concatenate([np.full(t1.size, 300.0), np.full(t2.size, 450.0)]), "vx": np.full(t.size, 50.0),
              "vy": np.zeros(t.size), "l1": np.full(t.size, 2.0), "l2": np.full(t.size, 2.0)}
    rng = np.random.default_rng(3)

    def window(a, b):
        ex, ey = rng.uniform(0, W, 50), rng.uniform(0, H, 50)
        if drone_events and a >= 1_000_000:
            cx = 100 + 50 * (0.5 * (a + b)) * 1e-6
            ex = np.concatenate([ex, cx + rng.normal(0, 1.5, 40)])
            ey = np.concatenate([ey, 300 + rng.normal(0, 1.5, 40)])
        return ex.astype(np.uint16), ey.astype(np.uint16), np.zeros(ex.size, np.int32)

    counts = np.full(60, 100, np.int64)
    return ReviewInput(W, H, 0, 2_999_999, [(0, 3_000_000)], [TrackerSeed(id=1, target=1, t_us=0, x=100.0, y=300.0)],
                       tracks, 0, 50_000, {1: counts}, window)


def test_unlabelled_drone_where_the_uav_left_it_for_a_far_blob():
    """The UAV's only blob alive is 150 px from its drone, which fires unlabelled where the tracker was heading:
    an unlabelled-blob problem there from the tracker's end on, listed again every blob_repeat_us while the
    drone stays unlabelled within far_ended_keep_us; none from the far blob's surroundings alone."""
    from dataclasses import replace

    from tracker.review import detect_unlabelled_blob

    prm = ReviewParams()
    out = detect_unlabelled_blob(_jump_input(drone_events=True), prm)
    assert out, "the unlabelled drone is not listed"
    assert out[0].t_us == 1_000_000 and out[0].target == 1, out
    for p in out:  # on the drone's path, at the time of the problem
        assert abs(p.x - (100 + 50 * (p.t_us + 25_000) * 1e-6)) < 3 and abs(p.y - 300) < 3, p
    # listed again while it lasts: at 1.0 s and 1.5 s; the tracker's end is then older than far_ended_keep_us
    assert [p.t_us for p in out] == [1_000_000, 1_500_000], out
    once = detect_unlabelled_blob(_jump_input(drone_events=True), replace(prm, blob_repeat_us=0))
    assert [p.t_us for p in once] == [1_000_000], once
    # without the search where the UAV left its drone, the far blob's surroundings show nothing
    assert not detect_unlabelled_blob(_jump_input(drone_events=True), replace(prm, blob_search_far_ended=False))
    assert not detect_unlabelled_blob(_jump_input(drone_events=False), prm)


def test_jump_flags_an_automatic_blob_that_starts_far_from_its_uav():
    """The automatic blob starts 150 px from where the UAV's tracker ended 50 ms before (gate 30 + 2 x 2
    sqrt(9.21) + 400 x 0.05 = 62 px): a jump at its start and place; off by default (jump_px infinite)."""
    from dataclasses import replace

    from tracker.review import detect_jump

    inp = _jump_input(drone_events=False)
    assert not detect_jump(inp, ReviewParams())
    out = detect_jump(inp, replace(ReviewParams(), jump_px=30.0))
    assert [(p.t_us, p.reason, p.target, p.tracker) for p in out] == [(1_050_000, "jump", 1, None)], out
    assert abs(out[0].x - (100 + 50 * 1.05)) < 1e-6 and out[0].y == 450.0
    # a gate wider than the jump: nothing
    assert not detect_jump(inp, replace(ReviewParams(), jump_px=150.0))
    # listed again every jump_repeat_us while the UAV has no new seed: 1.05, 1.55, 2.05, 2.55 s
    rep = detect_jump(inp, replace(ReviewParams(), jump_px=30.0, jump_repeat_us=500_000))
    assert [p.t_us for p in rep] == [1_050_000, 1_550_000, 2_050_000, 2_550_000], rep
