"""Atomic file writes: a temp file in the target's folder, then ``os.replace``. Never half a file.

A write that fails (a full disk, a read-only folder) raises :class:`WriteError`, one line naming the file.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


class WriteError(OSError):
    """A file could not be written; ``str()`` is one line: ``cannot write PATH: No space left on device``."""

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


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
