"""HDF5 readers: the toolkit's event file and DSEC-style ``events/{x,y,t,p}`` files."""

from __future__ import annotations

from dataset.eventfile import EventFile
from dataset.readers import register

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(head: bytes, path: str) -> bool:
    return head.startswith(HDF5_MAGIC)


def _open(path: str, **_options) -> EventFile:
    try:  # registers blosc / zstd / lz4 filters that DSEC-style files often use, when installed
        import hdf5plugin  # type: ignore  # noqa: F401
    except ImportError:
        pass
    return EventFile(path)


register("hdf5", _is_hdf5, _open)
