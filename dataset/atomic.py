"""Atomic file output, the one implementation every writer uses: write beside the target, rename when complete.

A writer gets a temporary path in the target's own folder (same file system, so the final ``os.replace`` is
atomic), named ``.<name>.<pid>-<random><suffix>`` (hidden; ``suffix`` defaults to ``.part``, so every
temporary matches :data:`TEMP_GLOB`). When the writer's block succeeds the temporary is flushed to disk
(``fsync``), renamed onto the target in one step, and the folder entry is synced; when anything is raised
(any ``BaseException``: errors, ``KeyboardInterrupt``, ``SystemExit``) the temporary is deleted, the
exception goes on, and a target that existed before is left exactly as it was. Readers therefore see either
the old file or the complete new one, never a partial one. Only a hard kill (``SIGKILL``, power loss) can
leave a temporary behind; :func:`remove_temporaries` clears those.

The temporary gets the permissions a new file would get (``0o666`` less the umask), or the replaced
target's permissions when there is one. Writers whose library appends its own extension to a file name
(``np.savez`` adds ``.npz``) should write through an open file (:func:`atomic_open`); a ``suffix`` ending
in that extension also works, but such temporaries do not match :data:`TEMP_GLOB`, so
:func:`remove_temporaries` (and ``dataset.build.layout``) do not recognise them after a hard kill.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator

from dataset.errors import EsuavError

TEMP_SUFFIX = ".part"
TEMP_GLOB = ".*" + TEMP_SUFFIX  # matches every temporary made with the default suffix


class PendingFile:
    """A temporary file beside ``path`` that becomes ``path`` on :meth:`commit` or vanishes on :meth:`discard`.

    For writers whose lifetime is not one ``with`` block (``__enter__`` / ``__exit__`` of a writer class);
    everything else should use :func:`atomic_path`. The temporary exists (empty) once the constructor returns.

    Args:
        path: the target file.
        suffix: end of the temporary's name (default ``.part``).
        fsync: flush the data and the folder entry to disk on commit.

    Raises:
        EsuavError: the target's folder does not exist.
    """

    def __init__(self, path: str | os.PathLike, *, suffix: str = TEMP_SUFFIX, fsync: bool = True) -> None:
        self.path = os.fspath(path)
        self.fsync = bool(fsync)
        directory = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(directory):
            raise EsuavError("output folder does not exist", path=directory)
        self.directory = directory
        base = os.path.basename(self.path)
        try:
            mode = stat.S_IMODE(os.stat(self.path).st_mode)
        except OSError:
            mode = None
        self.committed = False
        self.discarded = False
        while True:
            tmp = os.path.join(directory, f".{base}.{os.getpid()}-{secrets.token_hex(4)}{suffix}")
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                continue
            break
        try:
            self.tmp = tmp
            os.close(fd)
            if mode is not None:
                os.chmod(tmp, mode)
        except BaseException:
            self.tmp = tmp
            self.discard()
            raise

    def commit(self) -> None:
        """Syncs the temporary and renames it onto the target (replacing it); deletes it if that fails."""
        if self.committed or self.discarded:
            raise RuntimeError(f"{self.path}: temporary already committed or discarded")
        try:
            if self.fsync:
                _fsync_path(self.tmp)
            os.replace(self.tmp, self.path)
        except BaseException:
            self.discard()
            raise
        self.committed = True
        if self.fsync:
            _fsync_dir(self.directory)

    def discard(self) -> None:
        """Deletes the temporary (no-op when already gone or committed)."""
        if self.committed:
            return
        self.discarded = True
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass


def _fsync_path(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(directory: str) -> None:
    """Best effort: makes the rename durable where the platform allows opening a folder."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str = TEMP_SUFFIX, fsync: bool = True) -> Iterator[str]:
    """Yields a temporary path beside ``path``; renames it onto ``path`` when the block succeeds.

    The temporary exists (empty) when the block starts; the block may overwrite or truncate it (h5py, numpy,
    matplotlib all can). On any exception the temporary is removed and ``path`` is left as it was.

    Raises:
        EsuavError: the target's folder does not exist.
    """
    pending = PendingFile(path, suffix=suffix, fsync=fsync)
    try:
        yield pending.tmp
        pending.commit()
    except BaseException:
        pending.discard()
        raise


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", *, encoding: str | None = None,
                fsync: bool = True) -> Iterator[IO]:
    """Opens a temporary beside ``path`` for writing (``mode`` ``"wb"`` or ``"w"``); renames it when complete.

    Text mode defaults to UTF-8. The file is closed before the rename.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb', not {mode!r}")
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with atomic_path(path, fsync=fsync) as tmp:
        with open(tmp, mode, encoding=encoding) as f:
            yield f


def write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = True) -> None:
    """Writes ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb", fsync=fsync) as f:
        f.write(data)


def write_text(path: str | os.PathLike, text: str, *, fsync: bool = True) -> None:
    """Writes ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w", fsync=fsync) as f:
        f.write(text)


def json_clean(obj):
    """``obj`` with NaN / inf floats replaced by None and numpy scalars / arrays made plain (JSON-safe)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: str | os.PathLike, obj, *, fsync: bool = True) -> None:
    """Writes ``obj`` as indented JSON atomically (NaN / inf become null; keys kept in insertion order).

    The text is made in full before the temporary is created, so an unserialisable ``obj`` leaves nothing.
    """
    text = json.dumps(json_clean(obj), indent=2, allow_nan=False) + "\n"
    write_text(path, text, fsync=fsync)


def is_temporary(name: str) -> bool:
    """Whether a file name is one of this module's temporaries made with the default suffix."""
    return name.startswith(".") and name.endswith(TEMP_SUFFIX)


def remove_temporaries(folder: str | os.PathLike, *, recursive: bool = True) -> int:
    """Deletes the temporaries (:data:`TEMP_GLOB`) a killed writer left under ``folder``; returns how many.

    Only for folders no live writer is using (a temporary being written would be deleted too).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    n = 0
    for p in (folder.rglob(TEMP_GLOB) if recursive else folder.glob(TEMP_GLOB)):
        try:
            if p.is_file():
                p.unlink()
                n += 1
        except OSError:
            pass
    return n
