"""HDF5 readers: the toolkit's event file and DSEC-style ``events/{x,y,t,p}`` files (registered by
:mod:`dataset.readers`, which imports this module only for a file with the HDF5 signature)."""

from __future__ import annotations

from dataset.eventfile import EventFile
from dataset.readers import HDF5_MAGIC


def is_hdf5(head: bytes, path: str) -> bool:
    return head.startswith(HDF5_MAGIC)


def open_hdf5(path: str, **_options) -> EventFile:
    try:  # registers blosc / zstd / lz4 filters that DSEC-style files often use, when installed
        import hdf5plugin  # type: ignore  # noqa: F401
    except ImportError:
        pass
    return EventFile(path)

