"""Annotator: time to first view of an indexed recording of 10^9 events.

    python benchmarks/annotator_first_view.py [--repeats 30] [--dir /tmp] [--keep PATH]

Builds, in a temporary folder under --dir (deleted at the end; about 3.5 GB for the default 30 repeats), an
event file of ``repeats x 2^25`` events (30: 1.007e9 events, 503 s at 2 Mev/s, 1280x720): one block of 2^25
events over 2^24 us (uniform background plus the three Gaussian drones of ``benchmarks/annotator.py``, 2 events
per us), repeated with its times shifted by ``r 2^24 us``. Only the block is compressed: the file's columns are
HDF5 chunks of 65536 events, shuffle + deflate (what plain h5py reads; the annotator does not care which filter
a file uses), written with ``write_direct_chunk``. The x, y, p chunks of the block are reused as they are; a
time chunk's low three bytes are the same in every repeat (the shift is a multiple of 2^24), so with the
shuffle filter its deflate stream is compressed once up to those byte planes and finished per repeat from a
copy of the compressor (``zlib.compressobj().copy()``). The millisecond index (``/time_index``) is computed
per repeat from the shifted times, as the event-file writer makes it.

Then, each in a fresh state (the Numba kernels compiled beforehand on a tiny file):

* baseline: open the HDF5 file (``dataset.eventfile.EventFile``) and close it;
* first view: ``Annotation.open`` + the first 33 ms window rendered as the app renders it (indexed colour)
  and encoded as a palette PNG (the bytes the app sends), target < 2 s;
* app start: ``Annotation.open`` + ``AnnotatorApp`` built (panels, event-rate plot, timeline) until it has
  sent its first frame.

Prints the events, the file size, the build time and peak memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
import zlib
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

W, H = 1280, 720
CHUNK = 1 << 16          # events per HDF5 chunk (dataset.eventfile.H5_CHUNK)
BLOCK_CHUNKS = 512       # chunks per block: 2^25 events
PERIOD_US = 1 << 24      # block duration and time shift, us
LOW_PLANES = 3           # t < 2^24 in the block: byte planes 0..2 are the same in every repeat


def shuffled(a: np.ndarray) -> np.ndarray:
    """HDF5's shuffle filter: byte plane j is byte j of every element, planes one after another."""
    return np.ascontiguousarray(a.view(np.uint8).reshape(-1, a.dtype.itemsize).T)


def block_chunk(c: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of chunk ``c`` of the block: 65536 events over ``[c, c + 1) * 2^15`` us."""
    from benchmarks.annotator import DRONES, drone_xy

    span = PERIOD_US // BLOCK_CHUNKS
    t = np.sort(rng.integers(c * span, (c + 1) * span, CHUNK)).astype(np.int64)
    x = rng.integers(0, W, CHUNK)
    y = rng.integers(0, H, CHUNK)
    drone = rng.random(CHUNK) < 0.03
    k = rng.integers(0, len(DRONES), CHUNK)
    for j in range(len(DRONES)):
        sel = drone & (k == j)
        cx, cy = drone_xy(j, t[sel])
        x[sel] = np.clip(np.round(cx + rng.normal(0, 2.0, sel.sum())), 0, W - 1)
        y[sel] = np.clip(np.round(cy + rng.normal(0, 2.0, sel.sum())), 0, H - 1)
    return x.astype(np.uint16), y.astype(np.uint16), t, rng.integers(0, 2, CHUNK).astype(np.uint8)


def build(path: Path, repeats: int, seed: int = 0) -> int:
    """Writes the event file (module docstring); returns its event count."""
    from dataset.eventfile import FORMAT_NAME, FORMAT_VERSION, INDEX_GROUP

    rng = np.random.default_rng(seed)
    n_block = BLOCK_CHUNKS * CHUNK
    n = repeats * n_block
    t_block = np.empty(n_block, np.int64)
    comp = {"x": [], "y": [], "p": [], "t": []}
    for c in range(BLOCK_CHUNKS):
        x, y, t, p = block_chunk(c, rng)
        t_block[c * CHUNK:(c + 1) * CHUNK] = t
        comp["x"].append(zlib.compress(shuffled(x).tobytes(), 1))
        comp["y"].append(zlib.compress(shuffled(y).tobytes(), 1))
        comp["p"].append(zlib.compress(p.tobytes(), 1))
        z = zlib.compressobj(1)
        head = z.compress(shuffled(t)[:LOW_PLANES].tobytes())
        comp["t"].append((head, z))
    opts = dict(chunks=(CHUNK,), maxshape=(None,), compression="gzip", compression_opts=1, shuffle=True)
    with h5py.File(path, "w") as f:
        ev = f.create_group("events")
        d = {name: ev.create_dataset(name, (n,), dtype=dt, **opts)
             for name, dt in (("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8))}
        ix_ms, ix_first = [], []
        for r in range(repeats):
            shift = r * PERIOD_US
            high = np.zeros((8 - LOW_PLANES, CHUNK), np.uint8)
            high[:] = shuffled(np.full(CHUNK, shift, np.int64))[LOW_PLANES:]
            tail = high.tobytes()
            for c in range(BLOCK_CHUNKS):
                off = (r * BLOCK_CHUNKS + c) * CHUNK
                for name in ("x", "y", "p"):
                    d[name].id.write_direct_chunk((off,), comp[name][c])
                head, z = comp["t"][c]
                z2 = z.copy()
                d["t"].id.write_direct_chunk((off,), head + z2.compress(tail) + z2.flush())
            ms = (t_block + shift) // 1000
            new = np.concatenate([[0], np.flatnonzero(ms[1:] != ms[:-1]) + 1])
            if ix_ms and ix_ms[-1][-1] == ms[0]:
                new = new[1:]
            ix_ms.append(ms[new])
            ix_first.append(r * n_block + new.astype(np.int64))
            print(f"\r  building {path.name}: {(r + 1) * n_block / 1e9:.2f} G events", end="", flush=True)
        print()
        ix = f.create_group(INDEX_GROUP)
        ix.create_dataset("ms", data=np.concatenate(ix_ms), chunks=(CHUNK,), maxshape=(None,), compression="gzip")
        ix.create_dataset("first", data=np.concatenate(ix_first), chunks=(CHUNK,), maxshape=(None,),
                          compression="gzip")
        ix.attrs["ms_t0_us"] = np.int64(0)
        f.attrs.update({"width": W, "height": H, "format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                        "n_events": np.int64(n), "t_offset": np.int64(0)})
    return n


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30, help="repeats of the 2^25-event block (30: 1.007e9 events)")
    ap.add_argument("--dir", default=tempfile.gettempdir(), help="where the temporary folder goes")
    ap.add_argument("--keep", default=None, help="keep the built file at this path instead of deleting it")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".numba_cache"))
    from dataset.eventfile import EventFile, EventFileWriter
    from dataset.events import Events

    from annotator.indexed import encode_png_indexed
    from annotator.model import Annotation

    tmp = Path(tempfile.mkdtemp(prefix="esuav_first_view_", dir=args.dir))
    try:
        # warm the kernels (compile / cache load is not what is measured)
        tiny = tmp / "tiny.h5"
        with EventFileWriter(tiny, width=W, height=H) as w:
            w.append(Events.from_arrays(np.arange(1000) % W, np.arange(1000) % H, np.arange(1000) * 100,
                                        np.ones(1000)))
        a = Annotation.open(tiny, project=tmp / "tiny.json")
        encode_png_indexed(a.render_indexed(0, 33_000))
        a.close()

        path = tmp / "big.h5"
        t = time.perf_counter()
        n = build(path, args.repeats)
        t_build = time.perf_counter() - t
        size = path.stat().st_size
        print(f"recording: {n:,} events ({n / 1e9:.3f} G), {W}x{H}, {n * 1e6 / (args.repeats * PERIOD_US) / 1e6:.1f}"
              f" Mev/s over {args.repeats * PERIOD_US / 1e6:.0f} s; {size / 1e9:.2f} GB on disk, built in "
              f"{t_build:.1f} s ({n / t_build / 1e6:.0f} Mev/s)")

        t = time.perf_counter()
        ef = EventFile(path)
        assert ef.n_events == n
        ef.close()
        base = time.perf_counter() - t
        with EventFile(path) as ef:  # the last repeat reads back as the block shifted, through the time index
            k = n - 3 * CHUNK // 2
            last, first_rep = ef.read(k, k + 1000), ef.read(k - n + n // args.repeats, k - n + n // args.repeats + 1000)
            assert np.array_equal(last.t, first_rep.t + (args.repeats - 1) * PERIOD_US)
            assert np.array_equal(last.x, first_rep.x) and np.array_equal(last.p, first_rep.p)
            assert ef.index_range(int(last.t[0]), int(last.t[-1]) + 1)[0] <= k

        t = time.perf_counter()
        ann = Annotation.open(path, project=tmp / "big.esuav.json")
        png = encode_png_indexed(ann.render_indexed(ann.source.t_start_us, 33_000))
        first = time.perf_counter() - t
        assert ann.source.n_events == n
        i0, i1 = ann.source.index_range(ann.source.t_start_us, ann.source.t_start_us + 33_000)
        ann.close()
        print(f"time to first view: {first * 1e3:.0f} ms (target < 2000 ms; {i1 - i0:,} events in the window, "
              f"png {len(png) / 1e3:.0f} kB)  [baseline: open the HDF5 file only {base * 1e3:.0f} ms]")

        from annotator.app import AnnotatorApp

        t = time.perf_counter()
        ann = Annotation.open(path, project=tmp / "big.esuav.json")
        app = AnnotatorApp(ann, port=0)
        end = time.monotonic() + 120
        while (getattr(app, "frame", None) is None or app.frame.version < 1) and time.monotonic() < end:
            time.sleep(0.005)
        app_first = time.perf_counter() - t
        app.stop()
        ann.close()
        print(f"app start to first frame sent: {app_first * 1e3:.0f} ms (Annotation.open + AnnotatorApp; "
              f"no browser connected)")
        print(f"peak memory {peak_mb():.0f} MB")
        if args.keep:
            shutil.move(str(path), args.keep)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
