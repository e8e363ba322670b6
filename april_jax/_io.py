"""Atomic, durable writes: the one home of "temporary file beside it, fsync, rename".

Every result, table, figure, checkpoint and cache file the project writes goes
through here, so a reader (or a crash) sees the old file or the new one, never a
part. The log of a session is appended, not replaced: :func:`append_line` writes
one line and fsyncs it before returning.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator

import numpy as np

__all__ = ["append_line", "atomic_path", "save_npz_atomic", "write_bytes_atomic",
           "write_text_atomic"]


def _fsync_dir(folder: str) -> None:
    """fsync a directory so that a rename in it survives a crash (best effort:
    some filesystems refuse to open a directory)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str) -> Iterator[str]:
    """A temporary path beside ``path`` for a writer that wants a file name
    (``savefig``, an animation writer); on a clean exit it is fsynced and renamed
    onto ``path``, on an error removed.

    The file gets the permissions a plain ``open`` would give (the umask's), not
    ``mkstemp``'s 0600.

    Args:
      path: the destination; its folder is created if missing.

    Yields:
      The temporary path, with ``path``'s extension (writers choose the format by it).
    """
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    _fsync_dir(folder)


def write_bytes_atomic(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename, fsync the folder)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def write_text_atomic(path: str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (temporary file, fsync, rename)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def save_npz_atomic(path: str, **arrays) -> None:
    """``np.savez`` to ``path`` atomically; read it back with ``np.load(path)``
    (no pickle: every array must have a plain dtype)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def append_line(path: str, line: str) -> None:
    """Append ``line`` (a newline is added) to ``path`` in one write, then fsync,
    so that the line is durable when this returns. The file must exist."""
    data = (line + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
