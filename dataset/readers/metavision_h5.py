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

from dataset.errors import EsuavError
from dataset.events import Events
from dataset.readers import register
from dataset.recording import DEFAULT_CHUNK, RecordingInfo

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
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
        d = self._h5["CD/events"]
        names = d.dtype.names or ()
        if not all(k in names for k in "xytp"):
            raise EsuavError(f"/CD/events has fields {names}, expected x, y, p, t", path=self.path)
        if ECF_FILTER_ID in _filters(d) and not h5py.h5z.filter_avail(ECF_FILTER_ID):
            self._h5.close()
            raise EsuavError(f"events are compressed with Prophesee ECF (HDF5 filter {ECF_FILTER_ID}), which "
                             f"is not available: {ECF_HINT}", path=self.path)
        self._d = d
        n = int(d.shape[0])
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in self._h5.attrs.items()}
        geo = None
        g = str(attrs.get("geometry", ""))
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", g)
        if m:
            geo = (int(m.group(1)), int(m.group(2)), "geometry attribute")
        elif "width" in attrs and "height" in attrs:
            geo = (int(attrs["width"]), int(attrs["height"]), "attributes")
        elif width is not None and height is not None:
            geo = (int(width), int(height), "user")
        else:
            mx = my = -1
            for c in self.chunks(DEFAULT_CHUNK, _check=False):
                if c.size:
                    mx, my = max(mx, int(c.x.max())), max(my, int(c.y.max()))
            geo = (max(mx + 1, 1), max(my + 1, 1), "data")
        t0 = int(d[0]["t"]) if n else None
        t1 = int(d[n - 1]["t"]) if n else None
        self.info = RecordingInfo(geo[0], geo[1], "metavision-hdf5", self.path, n_events=n, t_start_us=t0,
                                  t_end_us=t1, extra={"geometry_from": geo[2], **{k: str(v) for k, v in attrs.items()}})

    def chunks(self, chunk_size: int = DEFAULT_CHUNK, *, _check: bool = True) -> Iterator[Events]:
        d = self._d
        n = int(d.shape[0])
        for s in range(0, n, max(1, int(chunk_size))):
            try:
                a = d[s:s + chunk_size]
            except OSError as e:
                raise EsuavError(f"cannot read /CD/events ({str(e).splitlines()[0]}); if it is ECF-compressed, "
                                 f"{ECF_HINT}", path=self.path) from None
            ev = Events.from_arrays(a["x"], a["y"], a["t"], a["p"] > 0)
            if _check and ev.size and (int(ev.x.max()) >= self.info.width or int(ev.y.max()) >= self.info.height):
                raise EsuavError(f"event coordinates outside the {self.info.width}x{self.info.height} sensor",
                                 path=self.path)
            yield ev


def _is_metavision(head: bytes, path: str) -> bool:
    if not head.startswith(HDF5_MAGIC):
        return False
    try:
        with h5py.File(path, "r") as h:
            return "CD" in h and "events" in h["CD"]
    except OSError:
        return False


register("metavision-hdf5", _is_metavision, lambda path, **o: MetavisionH5Recording(path, **o))
