"""Metavision HDF5 reader (``/CD/events`` compound ``x u16, y u16, p i16, t i64``), usually ECF-compressed.

Prophesee's ECF codec is HDF5 filter 36559 (0x8ECF), shipped as the ``hdf5_ecf`` plugin; h5py finds it through
``HDF5_PLUGIN_PATH``. When the data needs ECF and the filter is not registered, opening fails with a one-line
error that says what to install. Geometry from the ``geometry`` / ``width`` / ``height`` attributes, else the
user's, else the largest coordinates plus one.
"""

from __future__ import annotations

import os
import re
from typing import Iterator

import h5py
import numpy as np

from dataset import validate
from dataset.errors import EsuavError
from dataset.eventfile import H5_ERRORS, _check_stored, _short
from dataset.events import Events
from dataset.readers import HDF5_MAGIC
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

ECF_FILTER_ID = 36559
ECF_HINT = ("install Prophesee's hdf5_ecf plugin (github.com/prophesee-ai/hdf5_ecf, or the Metavision "
            "'hdf5-plugin-ecf' package) and set HDF5_PLUGIN_PATH to the folder holding libhdf5_ecf_codec")


def _filters(dset) -> list[int]:
    plist = dset.id.get_create_plist()
    return [plist.get_filter(i)[0] for i in range(plist.get_nfilters())]


class MetavisionH5Recording:
    """A Metavision ``.hdf5`` event file as a :class:`~dataset.recording.Recording`."""

    def __init__(self, path: str | os.PathLike, *, width: int | None = None, height: int | None = None,
                 **_ignored) -> None:
        self.path = os.fspath(path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as e:
            raise EsuavError(f"not a readable HDF5 file ({e.__class__.__name__})", path=self.path) from None
        try:
            self._open(width, height)
        except EsuavError:
            self._h5.close()
            raise
        except H5_ERRORS as e:
            self._h5.close()
            raise EsuavError(f"unreadable Metavision HDF5 file ({_short(e)})", path=self.path) from None

    def _open(self, width, height) -> None:
        d = self._h5.get("CD/events")
        if not isinstance(d, h5py.Dataset) or d.ndim != 1:
            raise EsuavError("/CD/events is not a 1-D dataset", path=self.path)
        names = d.dtype.names or ()
        if not all(k in names for k in "xytp"):
            raise EsuavError(f"/CD/events has fields {names}, expected x, y, p, t", path=self.path)
        if ECF_FILTER_ID in _filters(d) and not h5py.h5z.filter_avail(ECF_FILTER_ID):
            self._h5.close()
            raise EsuavError(f"events are compressed with Prophesee ECF (HDF5 filter {ECF_FILTER_ID}), which "
                             f"is not available: {ECF_HINT}", path=self.path)
        _check_stored(d, "/CD/events", self.path)
        self._d = d
        n = int(d.shape[0])
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in self._h5.attrs.items()}
        geo = None
        g = str(attrs.get("geometry", ""))
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", g)
        if m:
            geo = (int(m.group(1)), int(m.group(2)), "geometry attribute")
        elif "width" in attrs and "height" in attrs:
            try:
                geo = (int(attrs["width"]), int(attrs["height"]), "attributes")
            except (TypeError, ValueError):
                raise EsuavError(f"bad width / height attributes {attrs['width']!r}, {attrs['height']!r}",
                                 path=self.path) from None
        elif width is not None and height is not None:
            geo = (int(width), int(height), "user")
        else:
            mx = my = -1
            for c in self.chunks(DEFAULT_CHUNK, _check=False):
                if c.size:
                    mx, my = max(mx, int(c.x.max())), max(my, int(c.y.max()))
            geo = (max(mx + 1, 1), max(my + 1, 1), "data")
        if not (0 < geo[0] <= 65536 and 0 < geo[1] <= 65536):
            raise EsuavError(f"impossible sensor geometry {geo[0]}x{geo[1]} ({geo[2]})", path=self.path)
        t0 = int(validate.time_column(d[0:1]["t"], field="/CD/events t", path=self.path)[0]) if n else None
        t1 = int(validate.time_column(d[n - 1:n]["t"], field="/CD/events t", row0=n - 1, path=self.path)[0]) if n else None
        self.info = RecordingInfo(geo[0], geo[1], "metavision-hdf5", self.path, n_events=n, t_start_us=t0,
                                  t_end_us=t1, extra={"geometry_from": geo[2], **{k: str(v) for k, v in attrs.items()}})

    def chunks(self, chunk_size: int = DEFAULT_CHUNK, *, _check: bool = True) -> Iterator[Events]:
        d = self._d
        n = int(d.shape[0])
        path = self.path
        t_prev = None
        for s in range(0, n, max(1, int(chunk_size))):
            try:
                a = d[s:s + chunk_size]
            except H5_ERRORS as e:
                raise EsuavError(f"cannot read /CD/events ({_short(e)}); if it is ECF-compressed, "
                                 f"{ECF_HINT}", path=path) from None
            x = validate.int_column(a["x"], field="/CD/events x", lo=0, hi=65535, row0=s, path=path)
            y = validate.int_column(a["y"], field="/CD/events y", lo=0, hi=65535, row0=s, path=path)
            t = validate.time_column(a["t"], field="/CD/events t", row0=s, path=path)
            validate.non_decreasing(t, prev=t_prev, field="/CD/events t", row0=s, path=path)
            if t.size:
                t_prev = int(t[-1])
            ev = Events.from_arrays(x, y, t, validate.polarity_column(a["p"], field="/CD/events p", row0=s,
                                                                       path=path))
            if _check and ev.size and (int(ev.x.max()) >= self.info.width or int(ev.y.max()) >= self.info.height):
                raise EsuavError(f"event coordinates outside the {self.info.width}x{self.info.height} sensor",
                                 path=self.path)
            yield ev


def is_metavision(head: bytes, path: str) -> bool:
    if not head.startswith(HDF5_MAGIC):
        return False
    try:
        with h5py.File(path, "r") as h:
            g = h.get("CD")
            return isinstance(g, h5py.Group) and "events" in g
    except Exception:  # a sniffer only answers yes or no; the reader reports what is wrong
        return False


def open_metavision(path: str, **options) -> MetavisionH5Recording:
    return MetavisionH5Recording(path, **options)
