"""Predictions of any detector, aligned with the ground truth's events chunk by chunk.

Accepted inputs (``load_prediction`` sniffs them):

* **event file** (``.h5``, :mod:`dataset.eventfile`): ``labels/score`` (positive when ``>= threshold``, 0.9) or, without
  scores, ``labels/label``; optional ``labels/target`` (track ids) and ``/tracks/uav_tracks``. Its events must
  be the ground truth's, row for row: same count, and ``x, y, t`` equal chunk by chunk (``check="full"``,
  default; stored HDF5 chunks that are identical bytes in both files are accepted without decompressing
  them, anything else is decompressed and compared value by value) or only the count (``check="count"``).
* **per-event arrays**, row-aligned with the ground truth's events: ``.npy`` (1-D; float = scores, integer or
  bool = 0/1 labels; memory-mapped), ``.npz`` (array ``score``/``scores``/``pred``/``preds``/``prediction`` or
  ``label``/``labels``, optional ``target``) or an HDF5 file without ``events/`` holding such a dataset at its
  root. Only the count can be checked.
* **per-frame boxes**, projected onto the events they contain:
  MOT text (``frame, id, left, top, width, height[, conf, ...]``, frames from 1) and FRED ``coordinates.txt``
  (``t_s: x1, y1, x2, y2`` or ``interpolated_coordinates.txt``'s ``t_s: x1, y1, x2, y2, id``).
  Frame ``f`` (from 1) covers ``t0 + (f-1) P <= t < t0 + f P`` with ``P = 1e6 / frame_hz`` us (33.33 ms) and
  ``t0`` the ground truth's first event time unless ``box_t0_us`` is given; a FRED time ``t_s`` is the end of
  its frame, i.e. frame ``round(t_s * frame_hz)`` (FRED's first line, 0.033333 s, is frame 1). An event
  ``(x, y)`` is inside a box ``[x1, x2) x [y1, y2)`` when its pixel centre ``(x + 0.5, y + 0.5)`` is (so an
  integer box of width w covers w pixel columns); it gets label 1 and the id of the first box that holds it.

Every value is checked where it is read (:mod:`dataset.validate`): scores finite, labels 0 / 1, ids whole
numbers 0..2^31-1, box corners finite, frame numbers whole and with a start time within 2^53 us; the
boxes are indexed by the frames that hold them, so memory follows the boxes, not the largest frame number.
Archive members and HDF5 datasets are read a block at a time and must store the rows they claim.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass

import h5py
import numpy as np
from numba import njit

from dataset import validate
from dataset.errors import EsuavError
from dataset.eventfile import H5_ERRORS, EventFile, _check_stored, _short
from dataset.events import Events
from dataset.readers.npz import npy_member_header
from eval.detection import DEFAULT_THRESHOLD

SCORE_KEYS = ("score", "scores", "pred", "preds", "prediction", "predictions")
LABEL_KEYS = ("label", "labels")
US = 1_000_000
MAX_FRAME = 1 << 40  # box frame numbers above this are refused (a frame's start time must stay within 2^53 us)


@dataclass
class Block:
    """One chunk of a prediction: ``values`` (scores or 0/1 labels), the threshold that binarises them, and
    the per-event track ids when the prediction has them (``None`` otherwise)."""

    values: np.ndarray
    threshold: float
    target: np.ndarray | None


class Prediction:
    """Base: a prediction that yields :class:`Block` for the ground truth's events ``[i0, i1)``."""

    source: str = ""
    kind: str = ""  # "scores", "labels" or "boxes"
    n_events: int | None = None
    has_target: bool = False
    tracks: dict | None = None  # a uav_tracks-like table {t_us, target, cx, cy[, x0, y0, x1, y1]}
    tracks_source: str | None = None

    def block(self, i0: int, i1: int, gt_events: Events) -> Block:  # pragma: no cover - interface
        raise NotImplementedError

    def check_length(self, n_gt: int, gt_path: str) -> None:
        if self.n_events is not None and self.n_events != n_gt:
            raise EsuavError(f"prediction has {self.n_events} events/rows but the ground truth {gt_path} has "
                             f"{n_gt}; predictions must be row-aligned with the ground-truth events", path=self.source)

    def close(self) -> None:
        pass


class EventFilePrediction(Prediction):
    def __init__(self, path: str, *, threshold: float | None, field: str, check: str) -> None:
        self.ef = EventFile(path)
        self.source = self.ef.path
        self.n_events = self.ef.n_events
        names = self.ef.label_names
        if field == "auto":
            field = "score" if "score" in names else "label"
        if field not in names:
            self.ef.close()
            have = ", ".join(names) or "none"
            raise EsuavError(f"prediction has no labels/{field} array (label arrays: {have})", path=path)
        self.field = field
        self.kind = "scores" if field == "score" else "labels"
        self.threshold = (DEFAULT_THRESHOLD if threshold is None else float(threshold)) if field == "score" else 1.0
        self.has_target = "target" in names
        self.check = check
        tables = self.ef.tables
        if "uav_tracks" in tables:
            self.tracks, self.tracks_source = tables["uav_tracks"], "prediction /tracks/uav_tracks"

    def attach_gt(self, gt_path: str, gt_t_offset: int) -> None:
        """Lets ``check="full"`` compare stored chunks byte for byte first (no decompression when equal)."""
        self._gt_h5 = h5py.File(gt_path, "r")
        self._same_offset = int(gt_t_offset) == int(self.ef.t_offset)

    def _raw_equal(self, i0: int, i1: int) -> bool:
        """True when the HDF5 chunks holding events ``[i0, i1)`` of x, y, t are identical bytes in both files."""
        gh = getattr(self, "_gt_h5", None)
        if gh is None or not self._same_offset:
            return False
        ph = self.ef._h5
        for name in ("x", "y", "t"):
            g, p = gh["events"][name], ph["events"][name]
            if g.chunks is None or g.chunks != p.chunks or g.dtype != p.dtype or g.compression != p.compression:
                return False
            c = g.chunks[0]
            if i0 % c:
                return False
            for off in range(i0, i1, c):
                try:
                    fg, bg = g.id.read_direct_chunk((off,))
                    fp, bp = p.id.read_direct_chunk((off,))
                except H5_ERRORS:  # a damaged chunk index: the value comparison reports it
                    return False
                if fg != fp or bg != bp:
                    return False
        return True

    def block(self, i0, i1, gt_events):
        if self.check == "full" and not self._raw_equal(i0, i1):
            ev = self.ef.read(i0, i1)
            if not (np.array_equal(ev.t, gt_events.t) and np.array_equal(ev.x, gt_events.x)
                    and np.array_equal(ev.y, gt_events.y)):
                bad = i0 + int(np.flatnonzero((ev.t != gt_events.t) | (ev.x != gt_events.x)
                                              | (ev.y != gt_events.y))[0])
                raise EsuavError(f"prediction's event {bad} differs from the ground truth's (x, y, t); "
                                 "predictions must be row-aligned with the ground-truth events", path=self.source)
        values = _values(self.ef.read_labels(self.field, i0, i1), "scores" if self.field == "score" else "labels",
                         f"labels/{self.field}", i0, self.source)
        target = (validate.target_column(self.ef.read_labels("target", i0, i1), field="labels/target", row0=i0,
                                         path=self.source) if self.has_target else None)
        return Block(values, self.threshold, target)

    def close(self):
        self.ef.close()
        if getattr(self, "_gt_h5", None) is not None:
            self._gt_h5.close()


class ArrayPrediction(Prediction):
    def __init__(self, path: str, values, target, *, threshold: float | None, name: str) -> None:
        self.source = path
        values = values if isinstance(values, (np.ndarray, h5py.Dataset, _ZipColumn)) else np.asarray(values)
        if len(values.shape) != 1:
            raise EsuavError(f"prediction array {name!r} has shape {values.shape}; expected one value per event",
                             path=path)
        kind = values.dtype.kind
        if kind == "f":
            self.kind, self.threshold = "scores", DEFAULT_THRESHOLD if threshold is None else float(threshold)
        elif kind in "biu":
            self.kind, self.threshold = "labels", 1.0
        else:
            raise EsuavError(f"prediction array {name!r} has dtype {values.dtype}; expected scores or labels",
                             path=path)
        self.values = values
        self.name = name
        self.target = target
        self.has_target = target is not None
        self.n_events = int(values.shape[0])
        if target is not None and int(target.shape[0]) != self.n_events:
            raise EsuavError(f"prediction's target array has {target.shape[0]} rows for {self.n_events} values",
                             path=path)
        self._h5 = None

    def block(self, i0, i1, gt_events):
        try:
            v = np.asarray(self.values[i0:i1])
            tg = None if self.target is None else np.asarray(self.target[i0:i1])
        except H5_ERRORS + (EOFError, zlib.error, zipfile.BadZipFile) as e:
            raise EsuavError(f"cannot read prediction rows {i0}..{i1} ({_short(e)})", path=self.source) from None
        v = _values(v, self.kind, self.name, i0, self.source)
        if tg is not None:
            tg = validate.target_column(tg, field="target", row0=i0, path=self.source)
        return Block(np.ascontiguousarray(v), self.threshold, tg)

    def close(self):
        if self._h5 is not None:
            self._h5.close()


def _values(v: np.ndarray, kind: str, field: str, row0: int, path: str) -> np.ndarray:
    """Scores checked finite (float32), or labels checked 0 / 1 (uint8)."""
    if kind == "scores":
        return validate.finite_column(v, field=field, row0=row0, path=path)
    return validate.label_column(v, field=field, row0=row0, path=path)


class _ZipColumn:
    """A 1-D ``.npy`` member of an ``.npz``, read a block at a time in increasing row order (what the
    evaluation does); memory is one block whatever the shape the member claims."""

    def __init__(self, path: str, member: str) -> None:
        self.path, self.member = path, member
        with zipfile.ZipFile(path) as zf, zf.open(member) as fh:
            self.shape, _, self.dtype, self._data_at = npy_member_header(zf, member, fh, path=path)
        if len(self.shape) != 1:
            raise EsuavError(f"npz member {member!r} has shape {self.shape} and dtype {self.dtype}; expected one "
                             "number per event", path=path)
        self._zf = self._fh = None
        self._pos = 0

    def __getitem__(self, sl: slice) -> np.ndarray:
        start, stop = max(0, sl.start or 0), min(self.shape[0], sl.stop if sl.stop is not None else self.shape[0])
        if stop <= start:
            return np.empty(0, self.dtype)
        if self._fh is None or start < self._pos:
            self.close()
            self._zf = zipfile.ZipFile(self.path)
            self._fh = self._zf.open(self.member)
            self._fh.read(self._data_at)
            self._pos = 0
        skip = (start - self._pos) * self.dtype.itemsize
        while skip > 0:
            skip -= len(self._fh.read(min(skip, 1 << 22))) or skip
        want = (stop - start) * self.dtype.itemsize
        b = self._fh.read(want)
        if len(b) != want:
            raise EsuavError(f"npz member {self.member!r} is truncated", path=self.path)
        self._pos = stop
        return np.frombuffer(b, dtype=self.dtype)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._zf.close()
        self._fh = self._zf = None


# -- boxes -----------------------------------------------------------------------------------------------

@dataclass
class Boxes:
    """Per-frame boxes: ``frame`` (0-based, on the 1/frame_hz grid from ``t0``), ``id``, corners px."""

    frame: np.ndarray
    id: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray

    def sorted(self) -> "Boxes":
        o = np.argsort(self.frame, kind="stable")
        return Boxes(*(np.ascontiguousarray(a[o]) for a in (self.frame, self.id, self.x0, self.y0, self.x1, self.y1)))


def _numbers(line: str) -> list[float]:
    return [float(v) for v in line.replace(",", " ").split()]


def read_mot(path: str) -> Boxes:
    """MOT text: ``frame, id, left, top, width, height, ...`` (frames from 1)."""
    rows = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                v = _numbers(line)
            except ValueError:
                raise EsuavError(f"line {n} is not numeric MOT text: {line[:60]!r}", path=path) from None
            if len(v) < 6:
                raise EsuavError(f"line {n} has {len(v)} fields; MOT text needs frame, id, left, top, w, h",
                                 path=path)
            rows.append(v[:6])
    a = np.array(rows, np.float64).reshape(-1, 6)
    frame = validate.int_column(a[:, 0], field="MOT frame, data", lo=1, hi=MAX_FRAME, path=path) - 1
    ids = validate.int_column(a[:, 1], field="MOT id, data", lo=0, hi=validate.INT32_MAX, path=path)
    for j, name in ((2, "left"), (3, "top"), (4, "width"), (5, "height")):
        validate.finite_column(a[:, j], field=f"MOT {name}, data", path=path)
    if a.size and (np.any(a[:, 4] < 0) or np.any(a[:, 5] < 0)):
        raise EsuavError(f"data row {int(np.argmax((a[:, 4] < 0) | (a[:, 5] < 0)))}: negative box width or height",
                         path=path)
    return Boxes(frame, ids, a[:, 2], a[:, 3], a[:, 2] + a[:, 4], a[:, 3] + a[:, 5])


def read_fred(path: str, *, frame_hz: float) -> Boxes:
    """FRED ``coordinates.txt`` (``t_s: x1, y1, x2, y2``) or ``interpolated_coordinates.txt`` (``..., id``)."""
    rows = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            head, sep, rest = line.partition(":")
            try:
                ts = float(head)
                v = _numbers(rest)
            except ValueError:
                raise EsuavError(f"line {n} is not 't_s: x1, y1, x2, y2': {line[:60]!r}", path=path) from None
            if not sep or len(v) not in (4, 5):
                raise EsuavError(f"line {n} is not 't_s: x1, y1, x2, y2[, id]': {line[:60]!r}", path=path)
            rows.append([ts, *v[:4], v[4] if len(v) == 5 else 1.0])
    a = np.array(rows, np.float64).reshape(-1, 6)
    for j, name in ((1, "x1"), (2, "y1"), (3, "x2"), (4, "y2")):
        validate.finite_column(a[:, j], field=f"FRED {name}, data", path=path)
    ts = validate.finite_column(a[:, 0], field="FRED t_s, data", path=path).astype(np.float64)
    if ts.size and (ts.min() <= 0 or ts.max() * 1e6 > validate.T_LIMIT_US):
        i = int(np.argmax((ts <= 0) | (ts * 1e6 > validate.T_LIMIT_US)))
        raise EsuavError(f"FRED t_s, data row {i}: {a[i, 0]!r} is not a time in (0, 2^53 us] (a line's time is "
                         "the end of its frame)", path=path)
    frame = np.round(a[:, 0] * frame_hz).astype(np.int64) - 1  # the line's time is the end of its frame
    if frame.size and frame.min() < 0:
        raise EsuavError("FRED times must be positive (a line's time is the end of its frame)", path=path)
    ids = validate.int_column(a[:, 5], field="FRED id, data", lo=0, hi=validate.INT32_MAX, path=path)
    x0, x1 = np.minimum(a[:, 1], a[:, 3]), np.maximum(a[:, 1], a[:, 3])
    y0, y1 = np.minimum(a[:, 2], a[:, 4]), np.maximum(a[:, 2], a[:, 4])
    return Boxes(frame, ids, x0, y0, x1, y1)


def sniff_boxes(path: str) -> str:
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                return "fred" if ":" in line else "mot"
    raise EsuavError("box file is empty", path=path)


def frame_of(t: np.ndarray, t0: int, frame_hz: float) -> np.ndarray:
    """0-based frame index ``floor((t - t0) * frame_hz / 1e6)`` (exact integer arithmetic for integer rates)."""
    d = np.asarray(t, np.int64) - np.int64(t0)
    if float(frame_hz).is_integer():
        return (d * np.int64(frame_hz)) // US
    return np.floor(d * (float(frame_hz) / US)).astype(np.int64)


@njit(cache=True, nogil=True)
def project_boxes(x, y, t, t0, hz_int, hz_f, frames, first, bx0, by0, bx1, by1, bid, out_label, out_target):
    """Marks each event inside a box of its frame: label 1 and that box's id (the first box that holds it).

    ``frames`` are the frames that hold boxes (increasing); ``first[j] .. first[j+1]`` are the boxes of frame
    ``frames[j]`` (sorted by frame). Events in other frames get label 0.
    """
    n_frames = frames.shape[0]
    for i in range(t.shape[0]):
        d = t[i] - t0
        if hz_int > 0:
            k = (d * hz_int) // 1000000
        else:
            k = np.int64(np.floor(d * hz_f / 1e6))
        out_label[i] = 0
        out_target[i] = 0
        j = np.searchsorted(frames, k)
        if j >= n_frames or frames[j] != k:
            continue
        cx = x[i] + 0.5
        cy = y[i] + 0.5
        for b in range(first[j], first[j + 1]):
            if bx0[b] <= cx < bx1[b] and by0[b] <= cy < by1[b]:
                out_label[i] = 1
                out_target[i] = bid[b]
                break


class BoxPrediction(Prediction):
    kind = "boxes"
    has_target = True

    def __init__(self, path: str, boxes: Boxes, *, frame_hz: float, box_t0_us: int | None, fmt: str) -> None:
        self.source = path
        self.boxes = boxes.sorted()
        self.frame_hz = float(frame_hz)
        self.box_t0_us = box_t0_us
        self.format = fmt
        b = self.boxes
        if b.frame.size and int(b.frame.max()) * (US / self.frame_hz) > validate.T_LIMIT_US:
            raise EsuavError(f"box frame {int(b.frame.max()) + 1} starts more than 2^53 us after frame 1 at "
                             f"{self.frame_hz:g} Hz", path=path)
        self.frames, starts = np.unique(b.frame, return_index=True)  # frames that hold boxes, sorted
        self.frames = np.ascontiguousarray(self.frames, np.int64)
        self.first = np.append(starts, b.frame.size).astype(np.int64)
        self.tracks_source = f"prediction boxes ({fmt})"
        self.t0: int | None = None

    def set_origin(self, gt_t0: int) -> None:
        self.t0 = int(gt_t0) if self.box_t0_us is None else int(self.box_t0_us)
        b = self.boxes
        period = US / self.frame_hz
        # track rows at each box's frame mid-time (the box centre is the object's centre)
        self.tracks = {"t_us": np.round(self.t0 + (b.frame + 0.5) * period).astype(np.int64),
                       "target": b.id, "cx": (b.x0 + b.x1) / 2, "cy": (b.y0 + b.y1) / 2,
                       "x0": b.x0, "y0": b.y0, "x1": b.x1, "y1": b.y1}

    def block(self, i0, i1, gt_events):
        if self.t0 is None:
            raise RuntimeError("BoxPrediction.set_origin must be called first")
        n = gt_events.size
        label = np.empty(n, np.uint8)
        target = np.empty(n, np.int32)
        hz_int = int(self.frame_hz) if self.frame_hz.is_integer() else 0
        b = self.boxes
        project_boxes(gt_events.x, gt_events.y, gt_events.t, np.int64(self.t0), np.int64(hz_int), self.frame_hz,
                      self.frames, self.first, b.x0, b.y0, b.x1, b.y1, b.id.astype(np.int32), label, target)
        return Block(label, 1.0, target)


def load_prediction(path: str | os.PathLike, *, threshold: float | None = None, field: str = "auto",
                    check: str = "full", frame_hz: float = 30.0, box_t0_us: int | None = None,
                    box_format: str = "auto") -> Prediction:
    """Opens a prediction file (see the module doc for the formats).

    Args:
        threshold: score threshold (None: 0.9); ignored for labels and boxes.
        field: ``"auto"`` (scores when present, else labels), ``"score"`` or ``"label"`` (event files).
        check: ``"full"`` compares the prediction's x, y, t with the ground truth's; ``"count"`` only the count.
        frame_hz: frame rate of box files, Hz. box_t0_us: their time origin, us (None: first gt event).
        box_format: ``"auto"``, ``"mot"`` or ``"fred"``.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise EsuavError("no such prediction file", path=path)
    if field not in ("auto", "score", "label"):
        raise EsuavError(f"unknown prediction field {field!r} (auto, score, label)")
    if check not in ("full", "count"):
        raise EsuavError(f"unknown check {check!r} (full, count)")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npy":
        try:
            arr = np.load(path, mmap_mode="r")
        except ValueError as e:
            raise EsuavError(f"not a readable .npy array ({e})", path=path) from None
        return ArrayPrediction(path, arr, None, threshold=threshold, name="npy")
    if ext == ".npz":
        try:
            with zipfile.ZipFile(path) as zf:
                members = {os.path.splitext(n)[0]: n for n in zf.namelist() if n.endswith(".npy")}
        except (zipfile.BadZipFile, OSError, ValueError) as e:
            raise EsuavError(f"not a readable .npz archive ({_short(e)})", path=path) from None
        keys = set(members)
        name = _pick(keys, field)
        if name is None:
            raise EsuavError(f"no score or label array in the archive (arrays: {', '.join(sorted(keys))})",
                             path=path)
        try:
            values = _ZipColumn(path, members[name])
            target = _ZipColumn(path, members["target"]) if "target" in keys else None
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, zlib.error) as e:
            raise EsuavError(f"not a readable .npz archive ({_short(e)})", path=path) from None
        return ArrayPrediction(path, values, target, threshold=threshold, name=name)
    if ext in (".txt", ".csv"):
        validate_rate = float(frame_hz)
        if not (np.isfinite(validate_rate) and validate_rate > 0):
            raise EsuavError(f"frame rate must be a positive number, got {frame_hz} Hz")
        try:
            fmt = sniff_boxes(path) if box_format == "auto" else box_format
            if fmt == "mot":
                boxes = read_mot(path)
            elif fmt == "fred":
                boxes = read_fred(path, frame_hz=frame_hz)
            else:
                raise EsuavError(f"unknown box format {box_format!r} (auto, mot, fred)")
        except UnicodeDecodeError:
            raise EsuavError("box file is not text (MOT or FRED .txt expected)", path=path) from None
        return BoxPrediction(path, boxes, frame_hz=frame_hz, box_t0_us=box_t0_us, fmt=fmt)
    try:
        h = h5py.File(path, "r")
    except OSError:
        raise EsuavError("not a prediction file (.h5, .npy, .npz, MOT or FRED .txt)", path=path) from None
    try:
        has_events = "events" in h
    except H5_ERRORS as e:
        h.close()
        raise EsuavError(f"unreadable HDF5 prediction ({_short(e)})", path=path) from None
    if has_events:
        h.close()
        return EventFilePrediction(path, threshold=threshold, field=field, check=check)
    try:
        keys = {k for k in h if isinstance(h.get(k), h5py.Dataset)}
        name = _pick(keys, field)
        if name is None:
            raise EsuavError("HDF5 prediction has neither events/ nor a root score/label dataset", path=path)
        for k in (name, "target"):
            if k in keys:
                if h[k].ndim != 1:
                    raise EsuavError(f"prediction dataset {k!r} has shape {h[k].shape}; expected one value per "
                                     "event", path=path)
                _check_stored(h[k], k, path)
    except EsuavError:
        h.close()
        raise
    except H5_ERRORS as e:
        h.close()
        raise EsuavError(f"unreadable HDF5 prediction ({_short(e)})", path=path) from None
    p = ArrayPrediction(path, h[name], h["target"] if "target" in keys else None, threshold=threshold, name=name)
    p._h5 = h
    return p


def _pick(keys: set[str], field: str) -> str | None:
    order = {"auto": SCORE_KEYS + LABEL_KEYS, "score": SCORE_KEYS, "label": LABEL_KEYS}[field]
    for k in order:
        if k in keys:
            return k
    return None
