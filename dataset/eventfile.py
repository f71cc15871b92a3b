"""The event file (design §2.2): events, row-aligned labels, a millisecond time index and track tables in HDF5.

Layout::

    /events/{x,y,t,p}          uint16, uint16, int64 (us, non-decreasing), uint8 (1 = ON)
    /labels/label  uint8[N]    1 = event belongs to a UAV
    /labels/target int32[N]    UAV identity >= 1, 0 = background
    /labels/score  float32[N]  optional detector confidence
    /ms_to_idx     int64[M+1]  ms_to_idx[k] = first event with t >= ms_t0_us + 1000 k  (attr ms_t0_us);
                               the last entry is N
    /tracks/<name>             optional tables, one dataset per column
    root attrs: width, height, format = "esuav-events", format_version, and provenance

``ms_to_idx`` follows DSEC's convention (exactly DSEC's when ``ms_t0_us == 0``) and makes a window look-up
read two index entries plus at most two milliseconds of timestamps, whatever the file length.

The writer streams chunks, compresses with gzip or lzf (readable by plain h5py), writes to a temporary name
beside the target and renames it only when everything is written (:mod:`dataset.atomic`), so a failure never
leaves a partial file or a temporary.
"""

from __future__ import annotations

import os
import queue
import threading
from typing import Iterator, Mapping

import h5py
import numpy as np

from dataset.atomic import PendingFile
from dataset.errors import EsuavError
from dataset.events import Events, P_DTYPE, T_DTYPE, X_DTYPE, Y_DTYPE
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

FORMAT_NAME = "esuav-events"
FORMAT_VERSION = 1
H5_CHUNK = 1 << 16  # HDF5 chunk length, events
LABEL_DTYPES = {"label": np.uint8, "target": np.int32, "score": np.float32}


class EventFileWriter:
    """Streams events (and optionally labels) into an event file, atomically.

    Use as a context manager; the file appears at ``path`` only when the block exits without an exception::

        with EventFileWriter(out, width=1280, height=720) as w:
            for chunk in rec.chunks():
                w.append(chunk)

    Args:
        path: output ``.h5`` path.
        width, height: sensor geometry, px; coordinates outside it are rejected.
        compression: ``"lzf"`` (fast, default), ``"gzip"`` or ``None``.
        labels: label arrays that ``append`` will receive (subset of ``label``, ``target``, ``score``).
        attrs: extra root attributes (provenance).
        writer_thread: write (and compress) on a background thread: ``append`` checks and indexes a chunk and
            hands it over, so the caller decodes the next chunk meanwhile (h5py releases the GIL while HDF5
            compresses). At most two chunks wait; a write error is raised by the next ``append`` or at the end.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        width: int,
        height: int,
        compression: str | None = "lzf",
        labels: tuple[str, ...] = (),
        attrs: Mapping[str, object] | None = None,
        writer_thread: bool = False,
    ) -> None:
        if compression not in ("lzf", "gzip", None):
            raise EsuavError(f"unknown compression {compression!r} (use lzf, gzip or none)")
        if int(width) <= 0 or int(height) <= 0 or int(width) > 65535 or int(height) > 65535:
            raise EsuavError(f"impossible sensor geometry {width}x{height}")
        for name in labels:
            if name not in LABEL_DTYPES:
                raise EsuavError(f"unknown label array {name!r}")
        self.path = os.fspath(path)
        self.width, self.height = int(width), int(height)
        self.compression = compression
        self.label_names = tuple(labels)
        self.attrs = dict(attrs or {})
        self.n = 0
        self._t_last: int | None = None
        self._ms_t0: int | None = None
        self._ms_index: list[np.ndarray] = []
        self._ms_next = 0  # next millisecond whose first-event index is still unknown
        self._tables: dict[str, dict[str, np.ndarray]] = {}
        self._table_attrs: dict[str, dict] = {}
        self._pending: PendingFile | None = None
        self._h5: h5py.File | None = None
        self._writer_thread = bool(writer_thread)
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._write_error: BaseException | None = None

    # -- context management -------------------------------------------------------------------------
    def __enter__(self) -> "EventFileWriter":
        if self._pending is not None:
            raise RuntimeError("EventFileWriter is already open")
        self._pending = PendingFile(self.path)
        try:
            self._create()
        except BaseException:
            self._abort()
            raise
        return self

    def _create(self) -> None:
        self._h5 = h5py.File(self._pending.tmp, "w")
        opts = dict(chunks=(H5_CHUNK,), maxshape=(None,), compression=self.compression)
        if self.compression == "gzip":
            opts["compression_opts"] = 4
        ev = self._h5.create_group("events")
        self._dsets = {
            "x": ev.create_dataset("x", (0,), dtype=X_DTYPE, **opts),
            "y": ev.create_dataset("y", (0,), dtype=Y_DTYPE, **opts),
            "t": ev.create_dataset("t", (0,), dtype=T_DTYPE, **opts),
            "p": ev.create_dataset("p", (0,), dtype=P_DTYPE, **opts),
        }
        if self.label_names:
            lab = self._h5.create_group("labels")
            for name in self.label_names:
                self._dsets[name] = lab.create_dataset(name, (0,), dtype=LABEL_DTYPES[name], **opts)
        if self._writer_thread:
            self._queue = queue.Queue(maxsize=2)
            self._thread = threading.Thread(target=self._write_loop, name="eventfile-writer", daemon=True)
            self._thread.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pending is None:
            return
        if exc_type is not None:
            self._abort()
            return
        try:  # an error while finishing (or an interrupt) must not publish the file either
            self._stop_writer()
            self._finish()
            self._h5.close()
            self._h5 = None
            self._pending.commit()
            self._pending = None
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        """Closes and deletes the temporary; the target is left as it was."""
        try:
            self._stop_writer()
        except BaseException:
            pass  # the file is being thrown away; the original exception is what matters
        h, self._h5 = self._h5, None
        pending, self._pending = self._pending, None
        try:
            if h is not None:
                h.close()
        except Exception:
            pass  # the file is being thrown away; the original exception is what matters
        finally:
            if pending is not None:
                pending.discard()

    # -- writing --------------------------------------------------------------------------------------
    def append(self, events: Events, **labels: np.ndarray) -> None:
        """Appends a chunk; ``labels`` must hold exactly the arrays named at construction, row-aligned."""
        if self._h5 is None:
            raise RuntimeError("EventFileWriter.append outside its with-block")
        n = events.size
        if set(labels) != set(self.label_names):
            raise EsuavError(f"expected label arrays {self.label_names}, got {tuple(labels)}")
        if n == 0:
            return
        x, y, t, p = Events.from_arrays(*events)
        if int(x.max()) >= self.width or int(y.max()) >= self.height:
            raise EsuavError(
                f"event coordinates outside the {self.width}x{self.height} sensor "
                f"(max x {int(x.max())}, max y {int(y.max())})"
            )
        if int(p.max()) > 1:
            raise EsuavError("polarity must be 0 or 1")
        if (self._t_last is not None and int(t[0]) < self._t_last) or (n > 1 and bool(np.any(np.diff(t) < 0))):
            raise EsuavError("timestamps decrease; the event file needs non-decreasing t")
        start = self.n
        items = [("x", x), ("y", y), ("t", t), ("p", p)]
        for name, arr in labels.items():
            arr = np.asarray(arr)
            if arr.shape != (n,):
                raise EsuavError(f"label array {name!r} has shape {arr.shape}, expected ({n},)")
            items.append((name, arr.astype(LABEL_DTYPES[name], copy=False)))
        if self._queue is not None:
            self._raise_write_error()
            self._queue.put((start, items))
        else:
            for name, arr in items:
                self._put(name, arr, start)
        self._index(t, start)
        self.n += n
        self._t_last = int(t[-1])

    def _put(self, name: str, arr: np.ndarray, start: int) -> None:
        d = self._dsets[name]
        d.resize((start + arr.shape[0],))
        d[start:] = arr

    def _write_loop(self) -> None:
        """The writer thread: writes queued chunks until the ``None`` sentinel; after an error it only drains."""
        while True:
            job = self._queue.get()
            if job is None:
                return
            if self._write_error is None:
                try:
                    start, items = job
                    for name, arr in items:
                        self._put(name, arr, start)
                except BaseException as e:  # handed to the caller thread
                    self._write_error = e
            del job

    def _raise_write_error(self) -> None:
        if self._write_error is not None:
            raise self._write_error

    def _stop_writer(self) -> None:
        """Waits for the queued chunks to be written and ends the writer thread (no-op without one)."""
        th, self._thread = self._thread, None
        if th is not None:
            self._queue.put(None)
            th.join()
            self._queue = None
            self._raise_write_error()

    def _index(self, t: np.ndarray, start: int) -> None:
        if self._ms_t0 is None:
            self._ms_t0 = (int(t[0]) // 1000) * 1000
            self._ms_next = 0
        last_ms = (int(t[-1]) - self._ms_t0) // 1000
        if last_ms < self._ms_next:
            return
        ks = np.arange(self._ms_next, last_ms + 1, dtype=np.int64)
        self._ms_index.append(start + np.searchsorted(t, self._ms_t0 + 1000 * ks, side="left").astype(np.int64))
        self._ms_next = last_ms + 1

    def add_table(self, name: str, columns: Mapping[str, np.ndarray], **attrs) -> None:
        """Stores a table (``/tracks/<name>/<column>``); columns are equal-length arrays."""
        lengths = {len(np.asarray(v)) for v in columns.values()}
        if len(lengths) > 1:
            raise EsuavError(f"table {name!r} has columns of different lengths {sorted(lengths)}")
        self._tables[name] = {k: np.asarray(v) for k, v in columns.items()}
        self._table_attrs[name] = attrs

    def _finish(self) -> None:
        h = self._h5
        idx = np.concatenate(self._ms_index + [np.array([self.n], np.int64)]) if self._ms_index else np.array([0], np.int64)
        ds = h.create_dataset("ms_to_idx", data=idx, compression=self.compression)
        ds.attrs["ms_t0_us"] = np.int64(self._ms_t0 or 0)
        h.attrs["width"] = self.width
        h.attrs["height"] = self.height
        h.attrs["format"] = FORMAT_NAME
        h.attrs["format_version"] = FORMAT_VERSION
        h.attrs["n_events"] = np.int64(self.n)
        h.attrs["t_offset"] = np.int64(0)
        for k, v in self.attrs.items():
            h.attrs[k] = v
        if self._tables:
            g = h.create_group("tracks")
            for name, cols in self._tables.items():
                tg = g.create_group(name)
                for col, arr in cols.items():
                    tg.create_dataset(col, data=arr, compression=self.compression if arr.size else None)
                for k, v in self._table_attrs[name].items():
                    tg.attrs[k] = v


def write_event_file(
    path: str | os.PathLike,
    events: Events,
    *,
    width: int,
    height: int,
    compression: str | None = "lzf",
    tables: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    attrs: Mapping[str, object] | None = None,
    **labels: np.ndarray,
) -> None:
    """Writes an in-memory chunk (and labels) as an event file, atomically. For small data and tests."""
    with EventFileWriter(path, width=width, height=height, compression=compression,
                         labels=tuple(labels), attrs=attrs) as w:
        for s in range(0, max(events.size, 1), DEFAULT_CHUNK):
            w.append(events.slice(s, s + DEFAULT_CHUNK), **{k: v[s:s + DEFAULT_CHUNK] for k, v in labels.items()})
        for name, cols in (tables or {}).items():
            w.add_table(name, cols)


class EventFile:
    """Reads an event file (also a DSEC-style ``events/{x,y,t,p}`` + ``ms_to_idx`` HDF5).

    Args:
        path: the ``.h5`` file.

    Attributes:
        info: :class:`RecordingInfo`, with ``n_events`` and the time span.
        label_names: label arrays present (``label``, ``target``, ``score``).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        if not os.path.exists(self.path):
            raise EsuavError("no such file", path=self.path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as e:
            raise EsuavError(f"not a readable HDF5 file ({e.__class__.__name__})", path=self.path) from None
        h = self._h5
        if "events" not in h or not all(k in h["events"] for k in "xytp"):
            self._h5.close()
            raise EsuavError("HDF5 file has no events/{x,y,t,p} arrays", path=self.path)
        ev = h["events"]
        self._x, self._y, self._t, self._p = ev["x"], ev["y"], ev["t"], ev["p"]
        n = self._t.shape[0]
        if not (self._x.shape[0] == self._y.shape[0] == self._p.shape[0] == n):
            self._h5.close()
            raise EsuavError("events/x, y, t, p have different lengths", path=self.path)
        self.t_offset = int(np.asarray(h["t_offset"])) if "t_offset" in h else int(h.attrs.get("t_offset", 0))
        self.n_events = int(n)
        self.label_names = tuple(k for k in LABEL_DTYPES if "labels" in h and k in h["labels"])
        for k in self.label_names:
            if h["labels"][k].shape[0] != n:
                self._h5.close()
                raise EsuavError(f"labels/{k} has {h['labels'][k].shape[0]} rows for {n} events", path=self.path)
        if "ms_to_idx" in h:
            self._ms = np.asarray(h["ms_to_idx"], dtype=np.int64)
            self._ms_t0 = int(h["ms_to_idx"].attrs.get("ms_t0_us", 0))
        else:
            self._ms, self._ms_t0 = None, 0
        width = h.attrs.get("width", h.attrs.get("sensor_width"))
        height = h.attrs.get("height", h.attrs.get("sensor_height"))
        if width is None or height is None:
            width, height = self._infer_geometry()
        t_start = int(self._t[0]) + self.t_offset if n else None
        t_end = int(self._t[n - 1]) + self.t_offset if n else None
        fmt = str(h.attrs.get("format", "hdf5-dsec"))
        self.info = RecordingInfo(int(width), int(height), "esuav-h5" if fmt == FORMAT_NAME else "hdf5",
                                  self.path, n_events=self.n_events, t_start_us=t_start, t_end_us=t_end,
                                  extra={k: _plain(v) for k, v in h.attrs.items()})

    def _infer_geometry(self) -> tuple[int, int]:
        mx = my = 0
        for s in range(0, self.n_events, DEFAULT_CHUNK):
            mx = max(mx, int(np.max(self._x[s:s + DEFAULT_CHUNK])))
            my = max(my, int(np.max(self._y[s:s + DEFAULT_CHUNK])))
        return mx + 1, my + 1

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> "EventFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- reading --------------------------------------------------------------------------------------
    def read(self, start: int = 0, stop: int | None = None) -> Events:
        """Events ``[start, stop)`` by index."""
        stop = self.n_events if stop is None else min(stop, self.n_events)
        start = max(0, min(start, stop))
        t = np.asarray(self._t[start:stop], dtype=np.int64)
        if self.t_offset:
            t = t + self.t_offset
        return Events.from_arrays(self._x[start:stop], self._y[start:stop], t, self._p[start:stop])

    def read_labels(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        if name not in self.label_names:
            raise EsuavError(f"no labels/{name} array", path=self.path)
        stop = self.n_events if stop is None else stop
        return np.asarray(self._h5["labels"][name][start:stop])

    def chunks(self, chunk_size: int = DEFAULT_CHUNK, start: int = 0, stop: int | None = None) -> Iterator[Events]:
        stop = self.n_events if stop is None else min(stop, self.n_events)
        for s in range(start, stop, chunk_size):
            yield self.read(s, min(s + chunk_size, stop))

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Index range ``[i0, i1)`` of the events with ``t0_us <= t < t1_us``."""
        return self._first_at_or_after(t0_us), self._first_at_or_after(t1_us)

    def window(self, t0_us: int, t1_us: int) -> Events:
        """Events with ``t0_us <= t < t1_us`` (time independent of file length when indexed)."""
        i0, i1 = self.index_range(t0_us, t1_us)
        return self.read(i0, i1)

    def _first_at_or_after(self, t_us: int) -> int:
        n = self.n_events
        t_rel = int(t_us) - self.t_offset
        if self._ms is None or self._ms.size < 2:
            return _bisect_dataset(self._t, t_rel, 0, n)
        k = (t_rel - self._ms_t0) // 1000
        if k < 0:
            return 0
        if k >= self._ms.size - 1:  # past the last millisecond that holds events
            return n
        lo, hi = int(self._ms[k]), int(self._ms[k + 1])
        if lo >= hi:
            return lo
        seg = np.asarray(self._t[lo:hi])
        return lo + int(np.searchsorted(seg, t_rel, side="left"))

    @property
    def tables(self) -> dict[str, dict[str, np.ndarray]]:
        """Track tables: ``{name: {column: array}}``."""
        if "tracks" not in self._h5:
            return {}
        return {name: {c: np.asarray(g[c]) for c in g} for name, g in self._h5["tracks"].items()}


def _bisect_dataset(ds, value: int, lo: int, hi: int) -> int:
    """First index in ``[lo, hi)`` with ``ds[i] >= value`` on a sorted on-disk dataset, reading O(log n) blocks."""
    block = 4096
    while hi - lo > block:
        mid = (lo + hi) // 2
        if int(ds[mid]) < value:
            lo = mid + 1
        else:
            hi = mid
    seg = np.asarray(ds[lo:hi])
    return lo + int(np.searchsorted(seg, value, side="left"))


def _plain(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v
