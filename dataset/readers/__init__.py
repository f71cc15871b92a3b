"""Readers: ``open_recording(path)`` sniffs the content (never trusts the extension) and returns a Recording.

Each reader module registers a sniffer with :func:`register`. A sniffer takes the first bytes of the file and the
path and returns True when it recognises the format.
"""

from __future__ import annotations

import os
from typing import Callable

from dataset.errors import EsuavError
from dataset.recording import Recording

Sniffer = Callable[[bytes, str], bool]
Opener = Callable[..., Recording]
_REGISTRY: list[tuple[str, Sniffer, Opener]] = []
SNIFF_BYTES = 4096


def register(name: str, sniffer: Sniffer, opener: Opener) -> None:
    """Adds a format; sniffers are tried in registration order."""
    _REGISTRY.append((name, sniffer, opener))


def formats() -> list[str]:
    _load_builtin()
    return [name for name, _, _ in _REGISTRY]


def open_recording(path: str | os.PathLike, *, format: str | None = None, **options) -> Recording:
    """Opens any supported recording.

    Args:
        path: the file.
        format: force a format by name (see :func:`formats`); None sniffs the content.
        options: reader options, e.g. ``width=``, ``height=`` (px) when a RAW header has no geometry.

    Raises:
        EsuavError: missing path, empty file, unknown or unreadable format.
    """
    _load_builtin()
    path = os.fspath(path)
    if not os.path.exists(path):
        raise EsuavError("no such file", path=path)
    if os.path.isdir(path):
        raise EsuavError("is a folder, not a recording", path=path)
    if os.path.getsize(path) == 0:
        raise EsuavError("empty file", path=path)
    with open(path, "rb") as f:
        head = f.read(SNIFF_BYTES)
    if format is not None:
        for name, _, opener in _REGISTRY:
            if name == format:
                return opener(path, **options)
        raise EsuavError(f"unknown format {format!r} (known: {', '.join(formats())})")
    for name, sniffer, opener in _REGISTRY:
        if sniffer(head, path):
            _check_extension(name, path)
            return opener(path, **options)
    raise EsuavError(f"unrecognised recording format (supported: {', '.join(formats())})", path=path)


# file extensions and the sniffed formats they may hold; a known extension over other content is an error
EXTENSION_FORMATS = {
    ".raw": ("raw",), ".dat": ("dat",), ".h5": ("hdf5", "metavision-hdf5"), ".hdf5": ("hdf5", "metavision-hdf5"),
    ".hdf": ("hdf5", "metavision-hdf5"), ".npz": ("npz",), ".aedat4": ("aedat4",), ".csv": ("csv",),
    ".txt": ("csv",),
}


def _check_extension(name: str, path: str) -> None:
    ext = os.path.splitext(path)[1].lower()
    allowed = EXTENSION_FORMATS.get(ext)
    if allowed is not None and name not in allowed:
        raise EsuavError(f"the extension says {ext} but the content is {name}; rename the file or pass "
                         f"--format {name}", path=path)


_loaded = False
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
# readers whose modules import h5py: registered here, their module imported only for a file that starts with
# the HDF5 signature (``esuav info`` of a RAW file never loads h5py); module: (format, sniffer, opener)
HDF5_READERS = {"metavision_h5": ("metavision-hdf5", "is_metavision", "open_metavision"),
                "hdf5": ("hdf5", "is_hdf5", "open_hdf5")}


def _hdf5_reader(module: str, sniffer: str, opener: str) -> tuple[Sniffer, Opener]:
    import importlib

    def sniff(head: bytes, path: str) -> bool:
        if not head.startswith(HDF5_MAGIC):
            return False
        return getattr(importlib.import_module(f"dataset.readers.{module}"), sniffer)(head, path)

    def open_(path: str, **options) -> Recording:
        return getattr(importlib.import_module(f"dataset.readers.{module}"), opener)(path, **options)

    return sniff, open_


def _load_builtin() -> None:
    """Registers the built-in readers once: a module registers itself when imported, an HDF5 one
    (:data:`HDF5_READERS`) is registered here and imported on first use."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    import importlib

    for mod in ("metavision_h5", "hdf5", "npz", "aedat4", "dat", "prophesee_raw", "text"):  # in sniffing order
        if mod in HDF5_READERS:
            name, sniffer, opener = HDF5_READERS[mod]
            register(name, *_hdf5_reader(mod, sniffer, opener))
        else:
            importlib.import_module(f"dataset.readers.{mod}")
