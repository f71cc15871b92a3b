"""Atomic file output, the one implementation every writer uses: write beside the target, rename when complete.

A writer gets a temporary path in the target's own folder (same file system, so the final ``os.replace`` is
atomic), named ``.<name>.<pid>-<random><suffix>`` (hidden; ``suffix`` defaults to ``.part``, so every
temporary matches :data:`TEMP_GLOB`). When the writer's block succeeds the temporary is flushed to disk
(``fsync``), renamed onto the target in one step, and the folder entry is synced; when anything is raised
(any ``BaseException``: errors, ``KeyboardInterrupt``, ``SystemExit``) the temporary is deleted, the
exception goes on, and a target that existed before is left exactly as it was. Readers therefore see either
the old file or the complete new one, never a partial one. Only a hard kill (``SIGKILL``, power loss) can
leave a temporary behind; :func:`remove_stale_temporaries` clears those whose writer no longer runs (the
process id in the name is how it knows; every command that writes into a folder calls it first and says what
it removed), :func:`remove_temporaries` clears all of them.

The temporary gets the permissions a new file would get (``0o666`` less the umask), or the replaced
target's permissions when there is one. Writers whose library appends its own extension to a file name
(``np.savez`` adds ``.npz``) should write through an open file (:func:`atomic_open`); a ``suffix`` ending
in that extension also works, but such temporaries do not match :data:`TEMP_GLOB`, so
:func:`remove_temporaries` (and ``dataset.build.layout``) do not recognise them after a hard kill.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import secrets
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator

from dataset.errors import EsuavError, raise_if_terminated

TEMP_SUFFIX = ".part"
TEMP_GLOB = ".*" + TEMP_SUFFIX  # matches every temporary made with the default suffix
_TEMP_NAME = re.compile(r"^\..+\.(\d+)-[0-9a-f]{8}" + re.escape(TEMP_SUFFIX) + "$")  # .<name>.<pid>-<hex>.part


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
            raise_if_terminated()  # a terminated command commits nothing, even when the signal's raise was lost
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


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this machine (one that cannot be signalled still exists)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError as e:
        return e.errno != errno.ESRCH
    return True


def temporary_owner(name: str) -> int | None:
    """The process id in a temporary's name (``.<name>.<pid>-<hex>.part``), None for other names."""
    m = _TEMP_NAME.match(name)
    return int(m.group(1)) if m else None


def remove_stale_temporaries(folder: str | os.PathLike) -> list[tuple[str, int]]:
    """Deletes the temporaries in ``folder`` (not below it) whose writing process no longer runs.

    A temporary of a live process (this one included) is kept, so this is safe beside running writers on the
    same machine. Returns ``(path, bytes)`` of each file removed.
    """
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        pid = temporary_owner(name)
        if pid is None or pid == os.getpid() or pid_alive(pid):
            continue
        path = os.path.join(folder, name)
        try:
            st = os.lstat(path)
            if not stat.S_ISREG(st.st_mode):
                continue
            os.unlink(path)
        except OSError:
            continue
        removed.append((path, int(st.st_size)))
    return removed


def make_work_dir(folder: str | os.PathLike, prefix: str) -> str:
    """Creates a hidden scratch folder ``<folder>/<prefix><pid>-<hex>`` (the caller removes it when done;
    :func:`remove_stale_work_dirs` removes it once this process has ended, if a hard kill left it)."""
    while True:
        path = os.path.join(os.fspath(folder), f"{prefix}{os.getpid()}-{secrets.token_hex(4)}")
        try:
            os.mkdir(path, 0o700)
        except FileExistsError:
            continue
        return path


def remove_stale_work_dirs(folder: str | os.PathLike, prefix: str) -> list[tuple[str, int]]:
    """Deletes the :func:`make_work_dir` folders under ``folder`` whose process no longer runs; returns
    ``(path, bytes)`` of each folder removed."""
    import shutil

    pattern = re.compile("^" + re.escape(prefix) + r"(\d+)-[0-9a-f]{8}$")
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = pattern.match(name)
        if not m or int(m.group(1)) == os.getpid() or pid_alive(int(m.group(1))):
            continue
        path = os.path.join(os.fspath(folder), name)
        if not os.path.isdir(path) or os.path.islink(path):
            continue
        size = 0
        for root, _, files in os.walk(path):
            for f in files:
                try:
                    size += os.lstat(os.path.join(root, f)).st_size
                except OSError:
                    pass
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.exists(path):
            removed.append((path, size))
    return removed


def report_removed(command: str, removed: list[tuple[str, int]], stream=None) -> None:
    """One stderr line saying what :func:`remove_stale_temporaries` / :func:`remove_stale_work_dirs` removed."""
    import sys

    if not removed:
        return
    size = sum(b for _, b in removed)
    names = ", ".join(os.path.basename(p) for p, _ in removed[:3]) + (" ..." if len(removed) > 3 else "")
    print(f"esuav {command}: removed {len(removed)} leftover temporary file(s)/folder(s) ({size / 2**20:.1f} MiB) "
          f"of processes that no longer run: {names}", file=stream or sys.stderr)
