"""Atomic writes (dataset.atomic): complete output or none, no stray temporaries, old targets kept on failure."""

from __future__ import annotations

import json
import math
import os
import stat

import h5py
import numpy as np
import pytest

from dataset import atomic
from dataset.atomic import (PendingFile, atomic_open, atomic_path, remove_temporaries, write_bytes, write_json,
                            write_text)
from dataset.errors import EsuavError
from dataset.eventfile import EventFile, EventFileWriter
from dataset.events import Events

FAILURES = [ValueError("boom"), KeyboardInterrupt()]


def _events(n: int, seed: int = 0) -> Events:
    rng = np.random.default_rng(seed)
    t = 1000 + np.cumsum(rng.integers(0, 40, n))
    return Events.from_arrays(rng.integers(0, 640, n), rng.integers(0, 480, n), t, rng.integers(0, 2, n))


def _listing(folder) -> list[str]:
    return sorted(os.listdir(folder))


def test_helpers_write_exactly_what_they_are_given(tmp_path):
    data = bytes(range(256)) * 3
    write_bytes(tmp_path / "b.bin", data)
    assert (tmp_path / "b.bin").read_bytes() == data
    text = "h\u00e9llo\nw\u00f6rld\n"
    write_text(tmp_path / "t.txt", text)
    assert (tmp_path / "t.txt").read_bytes() == text.encode("utf-8")
    obj = {"a": [1, 2.5, float("nan")], "b": np.float32(0.25), "c": np.arange(3), 4: {"inf": -math.inf}}
    write_json(tmp_path / "j.json", obj)
    assert json.loads((tmp_path / "j.json").read_text()) == {"a": [1, 2.5, None], "b": 0.25, "c": [0, 1, 2],
                                                             "4": {"inf": None}}
    with atomic_open(tmp_path / "o.txt", "w") as f:
        f.write("x")
    assert (tmp_path / "o.txt").read_text() == "x"
    assert _listing(tmp_path) == ["b.bin", "j.json", "o.txt", "t.txt"]  # no temporaries left


def test_replacing_a_target_keeps_its_mode_and_new_files_follow_the_umask(tmp_path):
    plain = tmp_path / "plain"
    with open(plain, "w"):
        pass
    write_text(tmp_path / "new", "a")
    assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == stat.S_IMODE(plain.stat().st_mode)
    os.chmod(tmp_path / "new", 0o640)
    write_text(tmp_path / "new", "b")
    assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == 0o640
    assert (tmp_path / "new").read_text() == "b"


@pytest.mark.parametrize("exc", FAILURES, ids=lambda e: type(e).__name__)
def test_failure_inside_the_block_leaves_no_target_and_no_temporary(tmp_path, exc):
    with pytest.raises(type(exc)):
        with atomic_path(tmp_path / "out.bin") as tmp:
            assert os.path.dirname(tmp) == str(tmp_path) and os.path.basename(tmp).startswith(".out.bin.")
            with open(tmp, "wb") as f:
                f.write(b"half")
            raise exc
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("exc", FAILURES, ids=lambda e: type(e).__name__)
def test_failure_leaves_an_existing_target_untouched(tmp_path, exc):
    target = tmp_path / "keep.txt"
    target.write_bytes(b"old contents")
    before = target.stat()
    with pytest.raises(type(exc)):
        with atomic_open(target, "wb") as f:
            f.write(b"new contents that never land")
            raise exc
    assert target.read_bytes() == b"old contents"
    assert target.stat().st_ino == before.st_ino
    assert _listing(tmp_path) == ["keep.txt"]


def test_failing_rename_removes_the_temporary(tmp_path):
    (tmp_path / "a_folder").mkdir()  # os.replace cannot put a file over a folder
    with pytest.raises(OSError):
        write_bytes(tmp_path / "a_folder", b"x")
    assert _listing(tmp_path) == ["a_folder"] and _listing(tmp_path / "a_folder") == []


def test_missing_folder_is_one_clear_error(tmp_path):
    with pytest.raises(EsuavError, match="output folder does not exist"):
        write_text(tmp_path / "nope" / "x.txt", "x")
    assert _listing(tmp_path) == []


def test_unserialisable_json_writes_nothing(tmp_path):
    with pytest.raises(TypeError):
        write_json(tmp_path / "x.json", {"a": object()})
    assert _listing(tmp_path) == []


def test_remove_temporaries_clears_what_a_killed_writer_left(tmp_path):
    (tmp_path / "sub").mkdir()
    stale = [PendingFile(tmp_path / "a.h5"), PendingFile(tmp_path / "sub" / "b.json")]  # never committed
    (tmp_path / "keep.part.txt").write_text("not a temporary")
    assert all(os.path.basename(p.tmp).endswith(atomic.TEMP_SUFFIX) for p in stale)
    assert remove_temporaries(tmp_path) == 2
    assert _listing(tmp_path) == ["keep.part.txt", "sub"] and _listing(tmp_path / "sub") == []


# -- the project's writers ----------------------------------------------------------------------------------

def _checkpoint():
    from tracker.blobs import BlobTracker
    from tracker.params import BlobParams

    trk = BlobTracker(width=64, height=48, params=BlobParams(), capacity=2)
    trk.seed(blob_id=1, target=1, t_us=0, x=10.0, y=20.0)
    return trk.checkpoint()


def _fail_on_third_array(monkeypatch):
    """Makes np.savez raise after two arrays are already in the archive (a failure mid-write)."""
    real, calls = np.lib.format.write_array, [0]

    def write_array(*a, **k):
        calls[0] += 1
        if calls[0] == 3:
            raise OSError("disk full (simulated)")
        return real(*a, **k)

    monkeypatch.setattr(np.lib.format, "write_array", write_array)
    return calls


def test_checkpoint_save_failure_leaves_no_part_file(tmp_path, monkeypatch):
    from tracker.checkpoint import load_checkpoint, save_checkpoint

    cp = _checkpoint()
    save_checkpoint(tmp_path / "cp.npz", cp)
    old = (tmp_path / "cp.npz").read_bytes()
    calls = _fail_on_third_array(monkeypatch)
    with pytest.raises(OSError, match="simulated"):
        save_checkpoint(tmp_path / "cp.npz", cp)
    assert calls[0] == 3  # two arrays were written before the failure
    calls[0] = 0
    with pytest.raises(OSError, match="simulated"):
        save_checkpoint(tmp_path / "other.npz", cp)
    assert calls[0] == 3
    assert _listing(tmp_path) == ["cp.npz"]  # no .part / .part.npz, no half-written other.npz
    assert (tmp_path / "cp.npz").read_bytes() == old
    monkeypatch.undo()
    back = load_checkpoint(tmp_path / "cp.npz")
    assert all(np.array_equal(a, b) for a, b in zip(back.state, cp.state))


def test_checkpoint_keeps_the_given_name(tmp_path):
    from tracker.checkpoint import save_checkpoint

    save_checkpoint(tmp_path / "state.ckpt", _checkpoint())  # numpy would append .npz to a name
    assert _listing(tmp_path) == ["state.ckpt"]


@pytest.mark.parametrize("exc", FAILURES, ids=lambda e: type(e).__name__)
def test_event_file_writer_interrupted_mid_write_leaves_no_output(tmp_path, exc):
    ev = _events(5000)
    with pytest.raises(type(exc)):
        with EventFileWriter(tmp_path / "e.h5", width=640, height=480, labels=("label",)) as w:
            w.append(ev.slice(0, 2000), label=np.ones(2000, np.uint8))
            raise exc
    assert _listing(tmp_path) == []


def test_event_file_writer_error_while_finishing_publishes_nothing(tmp_path):
    ev = _events(3000)
    path = tmp_path / "e.h5"
    EventFileWriter_kw = dict(width=640, height=480)
    with EventFileWriter(path, **EventFileWriter_kw) as w:
        w.append(ev.slice(0, 1000))
    with pytest.raises(TypeError):
        with EventFileWriter(path, **EventFileWriter_kw) as w:
            w.append(ev)
            w.add_table("bad", {"col": np.array([object(), object()])})  # h5py cannot store it: fails on exit
    assert _listing(tmp_path) == ["e.h5"]
    with EventFile(path) as f:  # the earlier complete file is still there, unchanged
        assert f.n_events == 1000
        np.testing.assert_array_equal(f.window(0, 10**12).t, ev.t[:1000])


def test_event_file_writer_failing_to_open_leaves_no_temporary(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise OSError("cannot open (simulated)")

    monkeypatch.setattr(h5py, "File", broken)
    with pytest.raises(OSError, match="simulated"):
        with EventFileWriter(tmp_path / "e.h5", width=640, height=480):
            pass
    assert _listing(tmp_path) == []


def test_evt3_writer_interrupted_mid_stream_leaves_no_output(tmp_path):
    from dataset.raw.evt3_encode import write_evt3

    ev = _events(4000)

    def chunks():
        yield ev.slice(0, 2000)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_evt3(tmp_path / "r.raw", chunks(), width=640, height=480)
    assert _listing(tmp_path) == []


def test_synth_interrupted_leaves_neither_output(tmp_path):
    from dataset.synth import write_scene

    seen = []

    def stop(done_us, total_us):
        seen.append(done_us)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_scene(tmp_path / "s.h5", raw_out=tmp_path / "s.raw", seed=3, duration_s=0.5, drones=1,
                    width=320, height=240, on_chunk=stop)
    assert len(seen) == 2
    assert _listing(tmp_path) == []


def test_project_and_annotator_writers_fail_cleanly(tmp_path):
    from annotator.project_file import write_atomic
    from tracker.project import Project, load_project, save_project

    with pytest.raises(TypeError):
        write_atomic(tmp_path / "x.txt", "not bytes")  # type: ignore[arg-type]
    p = Project(recording="rec.h5", trackers=[])
    save_project(tmp_path / "p.json", p)
    old = (tmp_path / "p.json").read_text()
    p.extra = {"bad": object()}
    with pytest.raises(TypeError):
        save_project(tmp_path / "p.json", p)
    assert _listing(tmp_path) == ["p.json"] and (tmp_path / "p.json").read_text() == old
    assert load_project(tmp_path / "p.json").trackers == []
