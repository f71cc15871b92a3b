"""EV-UAV ``.npz`` reader: events plus per-event ``label`` (1 = UAV) and ``id`` (instance, 0 = background).

Two layouts are accepted:

* one 2-D array (key ``events``, ``evs``, ``data``, ``arr_0`` or the only 2-D array) whose columns are
  ``x, y, t (us), p (+1/-1 or 1/0)[, label[, id]]`` (the EV-UAV column order);
* named 1-D arrays ``x``, ``y``, ``t`` (or ``ts`` / ``timestamp``), ``p`` (or ``polarity``), optional
  ``label`` and ``id``.

Members are streamed straight out of the zip archive, a chunk at a time (a Fortran-ordered matrix column by
column), so memory does not depend on the rows a member claims; a member that claims more rows than its
stored size holds is refused before anything is read. Every value is checked (:mod:`dataset.validate`):
coordinates whole numbers in 0..65535, t finite within +-2^53 us (rounded to the microsecond) and
non-decreasing, p one of -1/0/1, label 0/1, id a whole number 0..2^31-1; the error names the member, the
column and the row.
Geometry: ``width`` / ``height`` given, else ``width`` / ``height`` members, else 346x260 (EV-UAV's DAVIS346) when
the coordinates fit, else the largest coordinates plus one. ``id`` becomes the event file's ``target``.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from typing import Iterator

import numpy as np

from dataset import validate
from dataset.errors import EsuavError
from dataset.events import Events
from dataset.readers import register
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

ZIP_MAGIC = b"PK\x03\x04"
NAMES = {
    "x": ("x",), "y": ("y",), "t": ("t", "ts", "timestamp", "timestamps", "time", "t_us"),
    "p": ("p", "pol", "polarity", "polarities"), "label": ("label", "labels"), "id": ("id", "ids", "target", "instance"),
}
MATRIX_KEYS = ("events", "evs", "data", "arr_0")
EVUAV_GEOMETRY = (346, 260)
READ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError)


def npy_member_header(zf: zipfile.ZipFile, member: str, fh, *, path: str):
    """Reads the ``.npy`` header of ``member`` from its open handle ``fh`` and checks that the member stores
    every byte its shape claims. Returns ``(shape, fortran_order, dtype, data_offset)``; ``fh`` is left at the
    first data byte. Raises :class:`EsuavError` with a one-line message naming the member."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    except (ValueError, SyntaxError, TypeError, EOFError, zlib.error, zipfile.BadZipFile, OverflowError) as e:
        msg = str(e).splitlines()[0][:120] if str(e) else e.__class__.__name__
        raise EsuavError(f"npz member {member!r} is not a valid .npy array ({msg})", path=path) from None
    if dtype.hasobject:
        raise EsuavError(f"npz member {member!r} holds Python objects; not supported", path=path)
    data_at = fh.tell()
    claimed = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
    stored = zf.getinfo(member).file_size - data_at
    if claimed > stored:
        raise EsuavError(f"npz member {member!r} claims shape {shape} ({claimed} bytes) but holds {stored} bytes",
                         path=path)
    return shape, fortran, dtype, data_at


class NpzRecording:
    """An EV-UAV style ``.npz`` as a :class:`~dataset.recording.Recording` with labels.

    Attributes:
        label_names: ``("label", "target")``, the subset present.
    """

    def __init__(self, path: str | os.PathLike, *, width: int | None = None, height: int | None = None,
                 **_ignored) -> None:
        self.path = os.fspath(path)
        try:
            with zipfile.ZipFile(self.path) as zf:
                members = {os.path.splitext(n)[0]: n for n in zf.namelist() if n.endswith(".npy")}
                headers = {}
                for key, member in members.items():
                    with zf.open(member) as fh:
                        headers[key] = npy_member_header(zf, member, fh, path=self.path)[:3]
                scalars = {}
                for key in ("width", "height"):
                    if key in members and headers[key][0] in ((), (1,)):
                        v = np.load(zf.open(members[key]), allow_pickle=False).reshape(-1)
                        scalars[key] = int(validate.int_column(v[:1], field=f"npz member {key!r}", lo=1,
                                                               hi=65536, path=self.path)[0])
        except zipfile.BadZipFile:
            raise EsuavError("not a readable .npz (zip) archive", path=self.path) from None
        except READ_ERRORS as e:
            raise EsuavError(f"unreadable .npz archive ({_short(e)})", path=self.path) from None
        self._members, self._headers = members, headers
        self._layout = self._find_layout()
        n = self._n
        extra = {"layout": "matrix" if self._layout[0] == "matrix" else "columns"}
        geo = None
        if width is not None and height is not None:
            geo = (int(width), int(height), "user")
            if not (0 < geo[0] <= 65536 and 0 < geo[1] <= 65536):
                raise EsuavError(f"impossible sensor geometry {geo[0]}x{geo[1]}")
        elif "width" in scalars and "height" in scalars:
            geo = (scalars["width"], scalars["height"], "npz")
        self._check_geo = geo is not None
        if geo is None:
            mx = my = -1
            for ev, _ in self._iter(DEFAULT_CHUNK):
                if ev.size:
                    mx, my = max(mx, int(ev.x.max())), max(my, int(ev.y.max()))
            if mx < EVUAV_GEOMETRY[0] and my < EVUAV_GEOMETRY[1]:
                geo = (*EVUAV_GEOMETRY, "EV-UAV default (DAVIS346)")
            else:
                geo = (mx + 1, my + 1, "data")
        extra["geometry_from"] = geo[2]
        self.info = RecordingInfo(geo[0], geo[1], "npz", self.path, n_events=n, extra=extra)

    def _find_layout(self):
        h = self._headers

        def pick(role):
            for k in NAMES[role]:
                if k in h and len(h[k][0]) == 1:
                    return k
            return None

        cols = {role: pick(role) for role in NAMES}
        if all(cols[r] for r in "xytp"):
            lengths = {h[cols[r]][0][0] for r in cols if cols[r]}
            if len(lengths) != 1:
                raise EsuavError(f"npz columns have different lengths {sorted(lengths)}", path=self.path)
            self._n = lengths.pop()
            return ("columns", {r: c for r, c in cols.items() if c})
        if "evs_norm" in h or "ev_loc" in h:
            raise EsuavError("this EV-UAV npz holds only normalised features (evs_norm / ev_loc), not pixel "
                             "coordinates and microsecond times", path=self.path)
        mats = [k for k in MATRIX_KEYS if k in h and len(h[k][0]) == 2]
        if not mats:
            mats = [k for k in h if len(h[k][0]) == 2]
        if len(mats) != 1 and not any(k in MATRIX_KEYS for k in mats):
            raise EsuavError("npz holds neither x/y/t/p arrays nor one N x (4..6) event matrix "
                             f"(members: {', '.join(sorted(h)) or 'none'})", path=self.path)
        key = mats[0]
        shape = h[key][0]
        if shape[1] < 4:
            raise EsuavError(f"npz event matrix {key!r} has {shape[1]} columns; need x, y, t, p", path=self.path)
        self._n = shape[0]
        return ("matrix", key)

    @property
    def label_names(self) -> tuple[str, ...]:
        if self._layout[0] == "columns":
            cols = self._layout[1]
            return tuple(name for role, name in (("label", "label"), ("id", "target")) if role in cols)
        k = self._headers[self._layout[1]][0][1]
        return ("label", "target")[: max(0, min(2, k - 4))]

    def _iter(self, chunk_size: int) -> Iterator[tuple[Events, dict]]:
        try:
            yield from self._iter_checked(max(1, int(chunk_size)))
        except READ_ERRORS as e:  # a corrupt deflate stream, a CRC mismatch, a cut archive
            raise EsuavError(f"unreadable .npz member ({_short(e)})", path=self.path) from None

    def _iter_checked(self, chunk_size: int) -> Iterator[tuple[Events, dict]]:
        self._t_prev = None
        with zipfile.ZipFile(self.path) as zf:
            if self._layout[0] == "matrix":
                key = self._layout[1]
                shape, fortran, dtype = self._headers[key]
                roles = ("x", "y", "t", "p", "label", "id")[:min(6, shape[1])]
                if fortran:  # column-major: one stream per column, each skipped to its column's start
                    handles = {}
                    try:
                        for j, role in enumerate(roles):
                            fh = zf.open(self._members[key])
                            npy_member_header(zf, self._members[key], fh, path=self.path)
                            _skip(fh, j * shape[0] * dtype.itemsize)
                            handles[role] = (fh, dtype, f"{key}[:, {j}] ({role})")
                        yield from self._stream(handles, shape[0], chunk_size)
                    finally:
                        for fh, _, _ in handles.values():
                            fh.close()
                    return
                row = shape[1] * dtype.itemsize
                with zf.open(self._members[key]) as fh:
                    npy_member_header(zf, self._members[key], fh, path=self.path)
                    left = shape[0]
                    row0 = 0
                    while left > 0:
                        m = min(left, chunk_size)
                        b = fh.read(m * row)
                        if len(b) != m * row:
                            raise EsuavError(f"npz member {key!r} is truncated", path=self.path)
                        mat = np.frombuffer(b, dtype=dtype).reshape(m, shape[1])
                        arrs = {role: (mat[:, j], f"{key}[:, {j}] ({role})") for j, role in enumerate(roles)}
                        yield self._events(arrs, row0)
                        left -= m
                        row0 += m
                return
            cols = self._layout[1]
            handles = {}
            try:
                for role, key in cols.items():
                    fh = zf.open(self._members[key])
                    npy_member_header(zf, self._members[key], fh, path=self.path)
                    handles[role] = (fh, self._headers[key][2], key)
                yield from self._stream(handles, self._n, chunk_size)
            finally:
                for fh, _, _ in handles.values():
                    fh.close()

    def _stream(self, handles: dict, n: int, chunk_size: int):
        left, row0 = n, 0
        while left > 0:
            m = min(left, chunk_size)
            arrs = {}
            for role, (fh, dtype, name) in handles.items():
                b = fh.read(m * dtype.itemsize)
                if len(b) != m * dtype.itemsize:
                    raise EsuavError(f"npz member {name!r} is truncated", path=self.path)
                arrs[role] = (np.frombuffer(b, dtype=dtype), name)
            yield self._events(arrs, row0)
            left -= m
            row0 += m

    def _events(self, a: dict, row0: int):
        """Checked contract arrays from ``{role: (values, field name)}`` of rows ``row0 ..``."""
        path = self.path
        x = validate.int_column(a["x"][0], field=a["x"][1], lo=0, hi=65535, row0=row0, path=path)
        y = validate.int_column(a["y"][0], field=a["y"][1], lo=0, hi=65535, row0=row0, path=path)
        t = validate.time_column(a["t"][0], field=a["t"][1], row0=row0, path=path)
        validate.non_decreasing(t, prev=self._t_prev, field=a["t"][1], row0=row0, path=path)
        if t.size:
            self._t_prev = int(t[-1])
        p = validate.polarity_column(a["p"][0], field=a["p"][1], row0=row0, path=path)
        ev = Events.from_arrays(x, y, t, p)
        if self._check_geo and ev.size and (int(ev.x.max()) >= self.info.width or int(ev.y.max()) >= self.info.height):
            bad = int(np.argmax((ev.x >= self.info.width) | (ev.y >= self.info.height)))
            raise EsuavError(f"row {row0 + bad}: event at x={int(ev.x[bad])}, y={int(ev.y[bad])} lies outside the "
                             f"{self.info.width}x{self.info.height} sensor", path=path)
        labels = {}
        if "label" in a:
            labels["label"] = validate.label_column(a["label"][0], field=a["label"][1], row0=row0, path=path)
        if "id" in a:
            labels["target"] = validate.target_column(a["id"][0], field=a["id"][1], row0=row0, path=path)
        return ev, labels

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[Events]:
        for ev, _ in self._iter(chunk_size):
            yield ev

    def chunks_with_labels(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[tuple[Events, dict]]:
        """Yields ``(events, {"label": uint8[N], "target": int32[N]})`` (the label arrays present)."""
        return self._iter(chunk_size)


def _skip(fh, nbytes: int) -> None:
    while nbytes > 0:
        b = fh.read(min(nbytes, 1 << 22))
        if not b:
            raise EOFError("member ends early")
        nbytes -= len(b)


def _short(e: BaseException) -> str:
    text = str(e).splitlines()[0][:120] if str(e) else ""
    return f"{e.__class__.__name__}: {text}" if text else e.__class__.__name__


def _is_npz(head: bytes, path: str) -> bool:
    return head.startswith(ZIP_MAGIC)


register("npz", _is_npz, lambda path, **o: NpzRecording(path, **o))
