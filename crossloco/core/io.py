"""Atomic file writes: a temp file in the target's folder, then ``os.replace``. Never half a file. Bounded reads.

A write that fails (a full disk, a read-only folder) raises :class:`WriteError`, one line naming the file; a read
of an input that is not a regular file or is larger than its kind may be (:func:`read_bounded`), :class:`ReadError`.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path


class WriteError(OSError):
    """A file could not be written; ``str()`` is one line: ``cannot write PATH: No space left on device``."""

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


class ReadError(OSError):
    """An input refused before it is read whole; ``str()`` is one line: ``PATH: not a regular file ...``."""

    def __str__(self) -> str:
        return f"{self.filename}: {self.strerror}"


def read_bounded(path: str | Path, max_bytes: int, what: str) -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``max_bytes`` (``what`` names its kind in the
    error: "a BVH file"). A device, a FIFO or a file that keeps growing would otherwise be read until memory runs
    out (``--motions /dev/zero``); :class:`ReadError` refuses them, other failures are the usual OSError."""
    # O_NONBLOCK: opening a FIFO with no writer must not hang before fstat can refuse it
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with os.fdopen(fd, "rb") as f:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ReadError(errno.EINVAL, f"not a regular file, so not read as {what}", str(path))
        data = b"" if info.st_size > max_bytes else f.read(max_bytes + 1)  # +1: a file that grew past the size
        if info.st_size > max_bytes or len(data) > max_bytes:
            raise ReadError(errno.EFBIG, f"larger than {_size(max_bytes)}, the most {what} may be", str(path))
    return data


def _size(n: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:g} {unit}"
    return f"{n} bytes"


@contextmanager
def writing(path: str | Path):
    """Run a block that writes ``path``: an OSError in it comes out as :class:`WriteError` naming ``path`` (a
    failed ``write()`` names no file, and a failed temp file names the temp, not what the user asked for)."""
    try:
        yield
    except WriteError:
        raise
    except OSError as exc:
        if exc.errno is None:  # not a system error (a library's own message): leave it as it is
            raise
        raise WriteError(exc.errno, exc.strerror, str(path)) from exc


@contextmanager
def atomic_output(path: str | Path):
    """Yield a temp path beside ``path``; on success it is renamed over ``path``, on error removed.

    For writers that want a file name (USD's ``Export``, ``torch.save``) rather than a stream.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; the result should have the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode())
