"""The event file: events, row-aligned labels, a millisecond time index and track tables in HDF5.

Layout::

    /events/{x,y,t,p}          uint16, uint16, int64 (us, non-decreasing), uint8 (1 = ON)
    /labels/label  uint8[N]    1 = event belongs to a UAV
    /labels/target int32[N]    UAV identity >= 1, 0 = background
    /labels/score  float32[N]  optional detector confidence
    /time_index/ms    int64[K] the milliseconds that hold events, ``(t - ms_t0_us) // 1000``, increasing
    /time_index/first int64[K] the first event of each (attr ``ms_t0_us`` on the group: the first event's ms)
    /tracks/<name>             optional tables, one dataset per column
    root attrs: width, height, format = "esuav-events", format_version, and provenance

The time index holds one entry per millisecond that holds events, so its size is bounded by the event count
whatever the clock does (a corrupt wrap that makes a recording span days adds one entry, not 10^8). A window
look-up bisects it in memory (O(log K)) and reads at most a millisecond of timestamps at each end, whatever
the file length. Files of format version 1 (a dense DSEC-style ``/ms_to_idx[k]``, the first event with
``t >= ms_t0_us + 1000 k``) and DSEC files are read as before.

The writer streams chunks, compresses with gzip or lzf (readable by plain h5py; lzf chunks of the event and label
columns are encoded by :mod:`dataset.lzf`, faster than the filter itself), writes to a temporary name
beside the target and renames it only when everything is written (:mod:`dataset.atomic`), so a failure never
leaves a partial file or a temporary.
"""

from __future__ import annotations

import os
from typing import Iterator, Mapping

import h5py
import numba as nb
import numpy as np

from dataset.defaults import DEFAULT_MAX_GAP_US  # noqa: F401  (re-exported)

from dataset import validate
from dataset.atomic import PendingFile
from dataset.errors import EsuavError
from dataset.events import Events, P_DTYPE, T_DTYPE, X_DTYPE, Y_DTYPE
from dataset.lzf import ChunkColumn
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

FORMAT_NAME = "esuav-events"
FORMAT_VERSION = 2  # 2: sparse /time_index; 1: dense /ms_to_idx (still read)
H5_CHUNK = 1 << 16  # HDF5 chunk length, events
LABEL_DTYPES = {"label": np.uint8, "target": np.int32, "score": np.float32}
INDEX_GROUP = "time_index"
INDEX_IN_MEMORY = 1 << 22  # index entries held in memory (64 MiB); a larger index is bisected on disk
OWN_LZF = True  # lzf chunks of the row-aligned columns encoded by dataset.lzf; False: by h5py's filter (the
# baseline of benchmarks/convert.py; the files read the same)
MAX_H5_CHUNK_BYTES = 64 << 20  # an HDF5 chunk is decompressed whole: refuse chunks larger than this
# what h5py raises on a corrupt or unexpected structure (a B-tree signature, a wrong object kind, a bad attribute)
H5_ERRORS = (OSError, KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError, RuntimeError)


class TimeGapError(EsuavError):
    """A time gap between consecutive events longer than the writer's ``max_gap_us``."""


def describe_gap(gap_us: int, index: int, t_prev: int, t_start: int) -> str:
    """One line naming a time gap between events ``index - 1`` and ``index``."""
    return (f"time gap of {gap_us / 1e6:.6g} s between events {index - 1} and {index} "
            f"(t {t_prev} -> {t_prev + gap_us} us, {(t_prev - t_start) / 1e6:.6g} s into the recording)")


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
        max_gap_us: refuse (EsuavError naming the events) a time gap between consecutive events longer than
            this, us; None accepts any gap. The largest gap is kept in ``largest_gap`` either way.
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
        max_gap_us: int | None = None,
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
        self.max_gap_us = None if max_gap_us is None else int(max_gap_us)
        self.n = 0
        self.t_first: int | None = None
        self._t_last: int | None = None
        self.largest_gap: tuple[int, int, int] | None = None  # (gap us, index of the event after it, t before)
        self._ms_t0: int | None = None
        self._ms_last: int | None = None  # the last millisecond already in the index
        self._ix_ms: list[np.ndarray] = []  # index entries not yet flushed to the file
        self._ix_first: list[np.ndarray] = []
        self._ix_pending = 0
        self._ix_buf = (np.empty(0, np.int64), np.empty(0, np.int64))  # index entries of one chunk
        self._tables: dict[str, dict[str, np.ndarray]] = {}
        self._table_attrs: dict[str, dict] = {}
        self._pending: PendingFile | None = None
        self._h5: h5py.File | None = None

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
        ix = self._h5.create_group(INDEX_GROUP)
        self._ix_dsets = (ix.create_dataset("ms", (0,), dtype=np.int64, **opts),
                          ix.create_dataset("first", (0,), dtype=np.int64, **opts))
        if self.label_names:
            lab = self._h5.create_group("labels")
            for name in self.label_names:
                self._dsets[name] = lab.create_dataset(name, (0,), dtype=LABEL_DTYPES[name], **opts)
        # lzf: the row-aligned columns are encoded here, chunk by chunk (dataset.lzf), and handed to HDF5
        # already filtered; the lzf filter stays on the datasets for reading
        self._cols = {}
        if self.compression == "lzf" and OWN_LZF:
            self._cols = {name: ChunkColumn(d, bits=d.dtype.itemsize == 1) for name, d in self._dsets.items()}

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pending is None:
            return
        if exc_type is not None:
            self._abort()
            return
        try:  # an error while finishing (or an interrupt) must not publish the file either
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
        x, y, t, p = Events.coerce(events)
        ms_t0 = self._ms_t0 if self._ms_t0 is not None else (int(t[0]) // 1000) * 1000
        if self._ix_buf[0].size < n:
            self._ix_buf = (np.empty(n, np.int64), np.empty(n, np.int64))
        mx, my, mp, back, gap, gap_at, k, ms_end = _scan_chunk(
            x, y, t, p, ms_t0, -1 if self._ms_last is None else self._ms_last, *self._ix_buf, self._gap_floor())
        if mx >= self.width or my >= self.height:
            raise EsuavError(
                f"event coordinates outside the {self.width}x{self.height} sensor (max x {mx}, max y {my})"
            )
        if mp > 1:
            raise EsuavError("polarity must be 0 or 1")
        # compared, not differenced: a difference of extreme int64 values overflows and hides a step back
        if (self._t_last is not None and int(t[0]) < self._t_last) or back >= 0:
            raise EsuavError("timestamps decrease; the event file needs non-decreasing t")
        if int(t[0]) < -validate.T_LIMIT_US or int(t[-1]) > validate.T_LIMIT_US:
            raise EsuavError(f"timestamp outside +-2^53 us (t from {int(t[0])} to {int(t[-1])} us)")
        checked = {}
        for name, arr in labels.items():
            arr = np.asarray(arr)
            if arr.shape != (n,):
                raise EsuavError(f"label array {name!r} has shape {arr.shape}, expected ({n},)")
            checked[name] = _checked_label(name, arr, self.n)
        self._gap(t, gap, gap_at)
        start = self.n
        for name, arr in (("x", x), ("y", y), ("t", t), ("p", p)):
            self._put(name, arr, start)
        for name, arr in checked.items():
            self._put(name, arr, start)
        self._index(ms_t0, k, ms_end, start)
        self.n += n
        self._t_last = int(t[-1])

    def _gap_floor(self) -> int:
        """The step within a chunk that :meth:`_gap` can ignore: neither the largest yet nor over the limit."""
        floor = self.largest_gap[0] if self.largest_gap else -1
        if self.max_gap_us is not None:
            floor = min(floor, self.max_gap_us)
        return floor

    def _gap(self, t: np.ndarray, gap: int, gap_at: int) -> None:
        """Keeps the largest gap; ``gap`` is the largest within the chunk, first at ``t[gap_at - 1]``."""
        if self.t_first is None:
            self.t_first = int(t[0])
        best = self.largest_gap[0] if self.largest_gap else -1
        cand = []
        if self._t_last is not None:
            cand.append((int(t[0]) - self._t_last, self.n, self._t_last))
        if t.size > 1 and gap_at > 0:  # _scan_chunk places the largest gap only when it beats _gap_floor
            cand.append((int(gap), self.n + int(gap_at), int(t[gap_at - 1])))
        for gap, index, t_prev in cand:
            if gap > best:
                self.largest_gap, best = (gap, index, t_prev), gap
            if self.max_gap_us is not None and gap > self.max_gap_us:
                raise TimeGapError(describe_gap(gap, index, t_prev, self.t_first)
                                 + f", longer than the {self.max_gap_us / 1e6:g} s limit (a corrupt clock?)")

    def _put(self, name: str, arr: np.ndarray, start: int) -> None:
        col = self._cols.get(name)
        if col is not None:
            col.append(arr)
            return
        d = self._dsets[name]
        d.resize((start + arr.shape[0],))
        d[start:] = arr

    def _index(self, ms_t0: int, k: int, ms_end: int, start: int) -> None:
        """Keeps the ``k`` index entries :func:`_scan_chunk` found (milliseconds that start in this chunk,
        counted from ``ms_t0``); flushes every ``H5_CHUNK`` entries."""
        self._ms_t0 = ms_t0
        if k:
            self._ix_ms.append(self._ix_buf[0][:k].copy())
            self._ix_first.append(start + self._ix_buf[1][:k])
            self._ix_pending += k
        self._ms_last = int(ms_end)
        if self._ix_pending >= H5_CHUNK:
            self._flush_index()

    def _flush_index(self) -> None:
        if not self._ix_pending:
            return
        for d, parts in zip(self._ix_dsets, (self._ix_ms, self._ix_first)):
            arr = np.concatenate(parts)
            k = d.shape[0]
            d.resize((k + arr.size,))
            d[k:] = arr
            parts.clear()
        self._ix_pending = 0

    def add_table(self, name: str, columns: Mapping[str, np.ndarray], **attrs) -> None:
        """Stores a table (``/tracks/<name>/<column>``); columns are equal-length arrays."""
        lengths = {len(np.asarray(v)) for v in columns.values()}
        if len(lengths) > 1:
            raise EsuavError(f"table {name!r} has columns of different lengths {sorted(lengths)}")
        self._tables[name] = {k: np.asarray(v) for k, v in columns.items()}
        self._table_attrs[name] = attrs

    def _finish(self) -> None:
        h = self._h5
        for col in self._cols.values():
            col.finish()
        self._flush_index()
        h[INDEX_GROUP].attrs["ms_t0_us"] = np.int64(self._ms_t0 or 0)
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


@nb.njit(cache=True, nogil=True)
def _scan_chunk(x, y, t, p, ms_t0, ms_last, ix_ms, ix_first, gap_floor):
    """One pass over a chunk for the writer's checks and its time index.

    Returns ``(max x, max y, max p, first i with t[i] < t[i-1] or -1, largest t[i] - t[i-1], its first i,
    k, the chunk's last millisecond)``, the first i only when the largest step exceeds ``gap_floor`` (else 0:
    a second pass over t is made only for a step back or such a gap); the index entries (millisecond ``(t - ms_t0) // 1000`` and its first
    event, relative to the chunk) go to ``ix_ms[:k]``, ``ix_first[:k]``, the first event included when its
    millisecond is not ``ms_last`` (the one the previous chunk ended in; -1: none). A division only where a
    millisecond starts: the next boundary is compared, not computed, per event. Differences of unchecked
    timestamps may wrap; the caller refuses those chunks (range, order) before using them.
    """
    n = t.size
    mx = x[0]
    my = y[0]
    mp = p[0]
    for i in range(n):  # reductions in loops of their own vectorise
        mx = max(mx, x[i])
    for i in range(n):
        my = max(my, y[i])
    for i in range(n):
        mp = max(mp, p[i])
    down = False
    gap = np.int64(-1)
    for i in range(1, n):
        down |= t[i] < t[i - 1]  # compared, not differenced (a difference can wrap)
        gap = max(gap, t[i] - t[i - 1])
    back = -1
    gap_at = 0
    want_at = gap > gap_floor  # where the largest gap lies matters only when it beats gap_floor
    if down or want_at:
        for i in range(1, n):
            if down and back < 0 and t[i] < t[i - 1]:
                back = i
            if want_at and gap_at == 0 and t[i] - t[i - 1] == gap:
                gap_at = i  # the first largest gap
            if (gap_at > 0 or not want_at) and (not down or back >= 0):
                break
    cur = (t[0] - ms_t0) // 1000
    k = 0
    if cur != ms_last:
        ix_ms[0] = cur
        ix_first[0] = 0
        k = 1
    nxt = ms_t0 + 1000 * (cur + 1)
    for i in range(1, n):
        if t[i] >= nxt:
            cur = (t[i] - ms_t0) // 1000
            ix_ms[k] = cur
            ix_first[k] = i
            k += 1
            nxt = ms_t0 + 1000 * (cur + 1)
    return int(mx), int(my), int(mp), back, gap, gap_at, k, cur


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


def _checked_label(name: str, arr: np.ndarray, row0: int) -> np.ndarray:
    """A label array in its contract dtype, after checking it fits (label 0/1, target >= 0, finite score)."""
    field = f"labels/{name}"
    if name == "label":
        if arr.dtype == np.uint8 or arr.dtype == np.bool_:
            if arr.size and int(arr.max()) > 1:
                i = int(np.argmax(arr > 1))
                raise EsuavError(f"{field} row {row0 + i}: {int(arr[i])} is not 0 or 1")
            return arr.astype(np.uint8, copy=False)
        return validate.label_column(arr, field=field, row0=row0)
    if name == "target":
        if arr.dtype == np.int32:
            if arr.size and int(arr.min()) < 0:
                i = int(np.argmax(arr < 0))
                raise EsuavError(f"{field} row {row0 + i}: {int(arr[i])} is below 0 (0 is background)")
            return arr
        return validate.target_column(arr, field=field, row0=row0)
    return validate.finite_column(arr, field=field, row0=row0)


class EventFile:
    """Reads an event file (also a DSEC-style ``events/{x,y,t,p}`` + ``ms_to_idx`` HDF5).

    Everything read from the file is checked before it is trusted: a dataset must store the rows it claims
    (no unallocated chunks read back as fill values, no external or virtual storage), HDF5 chunks are at most
    :data:`MAX_H5_CHUNK_BYTES`, the time index must be consistent with the events, and event arrays of other
    dtypes than the contract's (DSEC's ``uint32`` t, ``int8`` p, ...) are checked value by value when read.
    Any problem is one :class:`EsuavError` line.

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
        try:
            self._open()
        except EsuavError:
            self._h5.close()
            raise
        except H5_ERRORS as e:
            self._h5.close()
            raise EsuavError(f"unreadable event file ({_short(e)})", path=self.path) from None

    def _open(self) -> None:
        h = self._h5
        ev = h.get("events")
        if not isinstance(ev, h5py.Group) or not all(isinstance(ev.get(k), h5py.Dataset) for k in "xytp"):
            raise EsuavError("HDF5 file has no events/{x,y,t,p} arrays", path=self.path)
        self._x, self._y, self._t, self._p = ev["x"], ev["y"], ev["t"], ev["p"]
        for k in "xytp":
            _check_stored(ev[k], f"events/{k}", self.path)
        n = self._t.shape[0]
        if not (self._x.shape[0] == self._y.shape[0] == self._p.shape[0] == n):
            raise EsuavError("events/x, y, t, p have different lengths", path=self.path)
        contract = {"x": X_DTYPE, "y": Y_DTYPE, "t": T_DTYPE, "p": P_DTYPE}
        self._check_values = any(ev[k].dtype != np.dtype(dt) for k, dt in contract.items())
        if "t_offset" in h:
            off = h["t_offset"]
            if not isinstance(off, h5py.Dataset) or off.size != 1:
                raise EsuavError("t_offset is not one number", path=self.path)
            off = np.asarray(off).reshape(-1)[0]
        else:
            off = h.attrs.get("t_offset", 0)
        self.t_offset = int(validate.time_column(np.asarray([off]).reshape(-1)[:1], field="t_offset",
                                                 path=self.path)[0])
        self.n_events = int(n)
        labels = h.get("labels")
        self.label_names = tuple(k for k in LABEL_DTYPES
                                 if isinstance(labels, h5py.Group) and isinstance(labels.get(k), h5py.Dataset))
        for k in self.label_names:
            d = labels[k]
            rows = d.shape[0] if d.ndim == 1 else None
            if rows != n:
                raise EsuavError(f"labels/{k} has shape {d.shape} for {n} events", path=self.path)
            _check_stored(d, f"labels/{k}", self.path)
        self._open_index()
        width = h.attrs.get("width", h.attrs.get("sensor_width"))
        height = h.attrs.get("height", h.attrs.get("sensor_height"))
        if width is None or height is None:
            width, height = self._infer_geometry()
        else:
            width, height = _whole(width, "width", self.path), _whole(height, "height", self.path)
        if not (0 < width <= 65536 and 0 < height <= 65536):
            raise EsuavError(f"impossible sensor geometry {width}x{height}", path=self.path)
        t_start = int(self.read(0, 1).t[0]) if n else None
        t_end = int(self.read(n - 1, n).t[0]) if n else None
        fmt = str(_plain(h.attrs.get("format", "hdf5-dsec")))
        self.info = RecordingInfo(int(width), int(height), "esuav-h5" if fmt == FORMAT_NAME else "hdf5",
                                  self.path, n_events=self.n_events, t_start_us=t_start, t_end_us=t_end,
                                  extra={k: _plain(v) for k, v in h.attrs.items()})

    def _open_index(self) -> None:
        """Finds the time index: sparse ``/time_index`` (version 2), dense ``/ms_to_idx`` (version 1, DSEC)."""
        h, n = self._h5, self.n_events
        self._ix_kind = None
        self._ms_t0 = 0
        g = h.get(INDEX_GROUP)
        if isinstance(g, h5py.Group) and isinstance(g.get("ms"), h5py.Dataset) and isinstance(g.get("first"), h5py.Dataset):
            ms, first = g["ms"], g["first"]
            if ms.ndim != 1 or ms.shape != first.shape or ms.shape[0] > n or (n and ms.shape[0] == 0):
                raise EsuavError(f"corrupt time index ({INDEX_GROUP}/ms and first have shapes {ms.shape}, "
                                 f"{first.shape} for {n} events)", path=self.path)
            _check_stored(ms, f"{INDEX_GROUP}/ms", self.path)
            _check_stored(first, f"{INDEX_GROUP}/first", self.path)
            self._ms_t0 = int(validate.time_column(np.asarray([g.attrs.get("ms_t0_us", 0)]).reshape(-1)[:1],
                                                   field=f"{INDEX_GROUP} ms_t0_us", path=self.path)[0])
            self._ix_kind = "sparse"
            self._ix_k = int(ms.shape[0])
            if self._ix_k <= INDEX_IN_MEMORY:
                self._ix_ms = np.asarray(ms, dtype=np.int64)
                self._ix_first = np.asarray(first, dtype=np.int64)
                if self._ix_k and (int(self._ix_first[0]) != 0 or int(self._ix_first[-1]) >= n
                                   or np.any(self._ix_ms[1:] <= self._ix_ms[:-1])
                                   or np.any(self._ix_first[1:] <= self._ix_first[:-1])):
                    raise EsuavError("corrupt time index (entries not increasing or outside the events)",
                                     path=self.path)
            else:  # bisected on disk
                self._ix_ms, self._ix_first = ms, first
        elif isinstance(h.get("ms_to_idx"), h5py.Dataset) and h["ms_to_idx"].ndim == 1 and h["ms_to_idx"].shape[0] >= 2:
            d = h["ms_to_idx"]
            _check_stored(d, "ms_to_idx", self.path)
            t0 = d.attrs.get("ms_t0_us", 0)
            self._ms_t0 = int(validate.time_column(np.asarray([t0]).reshape(-1)[:1], field="ms_to_idx ms_t0_us",
                                                   path=self.path)[0])
            self._ix_kind = "dense"
            if d.shape[0] <= INDEX_IN_MEMORY:
                ms = np.asarray(d)
                if ms.dtype.kind not in "iu" or int(ms.min()) < 0 or int(ms.max()) > n or np.any(ms[1:] < ms[:-1]):
                    raise EsuavError("corrupt ms_to_idx (entries not non-decreasing within the events)",
                                     path=self.path)
                self._ix_dense = ms.astype(np.int64)
            else:
                self._ix_dense = d

    def _infer_geometry(self) -> tuple[int, int]:
        mx = my = 0
        for s in range(0, self.n_events, DEFAULT_CHUNK):
            ev = self.read(s, s + DEFAULT_CHUNK)
            mx = max(mx, int(np.max(ev.x)))
            my = max(my, int(np.max(ev.y)))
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
        try:
            x, y, t, p = (d[start:stop] for d in (self._x, self._y, self._t, self._p))
        except H5_ERRORS as e:
            raise EsuavError(f"cannot read events {start}..{stop} ({_short(e)}): a corrupt HDF5 chunk?",
                             path=self.path) from None
        if self._check_values:
            x = validate.int_column(x, field="events/x", lo=0, hi=65535, row0=start, path=self.path)
            y = validate.int_column(y, field="events/y", lo=0, hi=65535, row0=start, path=self.path)
            t = validate.time_column(t, field="events/t", row0=start, path=self.path)
            p = validate.polarity_column(p, field="events/p", row0=start, path=self.path)
        t = np.asarray(t, dtype=np.int64)
        if self.t_offset:
            t = t + self.t_offset
        return Events.from_arrays(x, y, t, p)

    def read_labels(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        if name not in self.label_names:
            raise EsuavError(f"no labels/{name} array", path=self.path)
        stop = self.n_events if stop is None else min(stop, self.n_events)
        try:
            return np.asarray(self._h5["labels"][name][start:stop])
        except H5_ERRORS as e:
            raise EsuavError(f"cannot read labels/{name} rows {start}..{stop} ({_short(e)}): a corrupt HDF5 "
                             "chunk?", path=self.path) from None

    def chunks(self, chunk_size: int = DEFAULT_CHUNK, start: int = 0, stop: int | None = None) -> Iterator[Events]:
        stop = self.n_events if stop is None else min(stop, self.n_events)
        for s in range(start, stop, chunk_size):
            yield self.read(s, min(s + chunk_size, stop))

    def chunks_with_labels(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[tuple[Events, dict]]:
        """Yields ``(events, {name: array})`` with every label array present (as ``esuav convert`` needs)."""
        for s in range(0, self.n_events, chunk_size):
            e = min(s + chunk_size, self.n_events)
            yield self.read(s, e), {k: self.read_labels(k, s, e) for k in self.label_names}

    def index_range(self, t0_us: int, t1_us: int) -> tuple[int, int]:
        """Index range ``[i0, i1)`` of the events with ``t0_us <= t < t1_us``."""
        return self._first_at_or_after(t0_us), self._first_at_or_after(t1_us)

    def window(self, t0_us: int, t1_us: int) -> Events:
        """Events with ``t0_us <= t < t1_us`` (time independent of file length when indexed)."""
        i0, i1 = self.index_range(t0_us, t1_us)
        return self.read(i0, i1)

    def _first_at_or_after(self, t_us: int) -> int:
        """First event with ``t >= t_us``: the index gives the millisecond, its timestamps the microsecond."""
        n = self.n_events
        t_rel = int(t_us) - self.t_offset
        if self._ix_kind is None:
            return _bisect_dataset(self._t, t_rel, 0, n)
        k = (t_rel - self._ms_t0) // 1000
        if k < 0:
            return 0
        if self._ix_kind == "sparse":
            ms, first, size = self._ix_ms, self._ix_first, self._ix_k
            if isinstance(ms, np.ndarray):
                j = int(np.searchsorted(ms, k, side="left"))
            else:
                j = _bisect_dataset(ms, k, 0, size)
            if j >= size:
                return n
            lo = int(first[j])
            if int(ms[j]) != k:  # millisecond k holds no events: the next one's first event
                return lo
            hi = int(first[j + 1]) if j + 1 < size else n
        else:
            d = self._ix_dense
            size = d.shape[0]
            if k >= size:
                return n
            lo = int(d[k])
            hi = int(d[k + 1]) if k + 1 < size else n
        lo, hi = min(max(lo, 0), n), min(max(hi, 0), n)
        if lo >= hi:
            return lo
        seg = np.asarray(self._t[lo:hi])
        return lo + int(np.searchsorted(seg, t_rel, side="left"))

    def ms_counts(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Events per millisecond from the time index, without reading events: ``(start_us, count)`` of each
        millisecond that holds events (absolute us, ``int64``), or None when the file has no index in memory."""
        n = self.n_events
        if self._ix_kind == "sparse" and isinstance(self._ix_ms, np.ndarray):
            start = self._ms_t0 + self.t_offset + 1000 * self._ix_ms
            return start, np.diff(np.append(self._ix_first, n))
        if self._ix_kind == "dense" and isinstance(self._ix_dense, np.ndarray):
            counts = np.diff(np.append(self._ix_dense, n))
            counts[-1] = max(counts[-1], 0)
            occupied = np.flatnonzero(counts > 0)
            return self._ms_t0 + self.t_offset + 1000 * occupied.astype(np.int64), counts[occupied]
        return None

    def largest_gap(self) -> tuple[int, int, int] | None:
        """The longest time gap between consecutive events, found through the time index (reading only the
        timestamps beside the largest jumps between occupied milliseconds): ``(gap us, index of the event
        after it, t before it)``, or None (all events in one millisecond, or no index in memory)."""
        occ = self.ms_counts()
        if occ is None or self.n_events < 2:
            return None
        start_us, counts = occ
        if start_us.size < 2:  # all events in one millisecond
            return None
        jumps = np.diff(start_us)
        first = np.cumsum(counts)[:-1]  # index of the first event of each occupied ms but the first
        best = None
        for j in np.argsort(jumps)[::-1][:8]:
            i = int(first[j])
            t = self.read(i - 1, i + 1).t
            g = (int(t[1] - t[0]), i, int(t[0]))
            if best is None or g[0] > best[0]:
                best = g
        return best

    @property
    def tables(self) -> dict[str, dict[str, np.ndarray]]:
        """Track tables: ``{name: {column: array}}``."""
        g = self._h5.get("tracks")
        if not isinstance(g, h5py.Group):
            return {}
        out = {}
        try:
            for name, tg in g.items():
                if not isinstance(tg, h5py.Group):
                    continue
                cols = {}
                for c, d in tg.items():
                    if isinstance(d, h5py.Dataset):
                        _check_stored(d, f"tracks/{name}/{c}", self.path)
                        cols[c] = np.asarray(d)
                out[name] = cols
        except H5_ERRORS as e:
            raise EsuavError(f"cannot read the track tables ({_short(e)})", path=self.path) from None
        return out


def _short(e: BaseException) -> str:
    text = str(e).splitlines()[0] if str(e) else ""
    return f"{e.__class__.__name__}: {text}"[:200] if text else e.__class__.__name__


def _whole(v, name: str, path: str) -> int:
    a = np.asarray(v).reshape(-1)
    if a.size != 1:
        raise EsuavError(f"attribute {name} is not one number", path=path)
    return int(validate.int_column(a, field=f"attribute {name}", lo=1, hi=65536, path=path)[0])


def _check_stored(d: h5py.Dataset, name: str, path: str) -> None:
    """Refuses a dataset that does not store the rows it claims or whose storage a read could not bound.

    HDF5 returns the fill value for chunks that were never written, so a few bytes can claim 10^12 events;
    external and virtual datasets would read other files; one chunk is decompressed whole on any read.
    """
    plist = d.id.get_create_plist()
    layout = plist.get_layout()
    if layout == h5py.h5d.VIRTUAL or plist.get_external_count():
        raise EsuavError(f"{name} is stored in other files (external or virtual dataset); not supported", path=path)
    nbytes = int(np.prod(d.shape, dtype=np.float64) * d.dtype.itemsize) if d.shape else d.dtype.itemsize
    if layout == h5py.h5d.CHUNKED:
        chunk_bytes = int(np.prod(d.chunks)) * d.dtype.itemsize
        if chunk_bytes > MAX_H5_CHUNK_BYTES:
            raise EsuavError(f"{name} has HDF5 chunks of {chunk_bytes / 2**20:.0f} MiB (limit "
                             f"{MAX_H5_CHUNK_BYTES >> 20} MiB)", path=path)
        need = int(np.prod([-(-s // c) for s, c in zip(d.shape, d.chunks)], dtype=np.float64))
        have = d.id.get_num_chunks()
        if have < need:
            raise EsuavError(f"{name} claims {d.shape[0]} rows but stores only {have} of its {need} chunks "
                             "(truncated or crafted file)", path=path)
    elif layout == h5py.h5d.CONTIGUOUS and nbytes and d.id.get_storage_size() < nbytes:
        raise EsuavError(f"{name} claims {d.shape[0]} rows but stores only {d.id.get_storage_size()} of its "
                         f"{nbytes} bytes (truncated or crafted file)", path=path)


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
