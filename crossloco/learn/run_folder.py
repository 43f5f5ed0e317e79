"""A run folder: its default name, the lock one run holds on it, and the files that say a run was there.

One run writes one folder. Two runs writing the same one would interleave their metrics.csv rows and overwrite
each other's checkpoints, so a run holds an exclusive ``fcntl.flock`` on ``RUN/run.lock`` for its whole life (the
kernel drops it when the process ends, however it ends; the file stays, holding the last holder's pid). A folder
that holds an earlier run's files is refused for a new run unless it is resumed or explicitly overwritten
(:func:`clear_run`).

Every file a run writes there is first recorded in the folder's manifest (:data:`MANIFEST`, by
:func:`record_written`), and ``--overwrite`` removes only recorded files: a user's file that sits where a run writes
(``checkpoints/my_model.pt``), or a folder no run recorded, is refused, not deleted.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import stat
import time
from pathlib import Path

from crossloco.core.io import write_text_atomic, writing

__all__ = ["LOCK_FILE", "MANIFEST", "RUN_FILES", "RunFolderError", "RunFolderBusy", "RunLock", "default_run_dir",
           "earlier_run_files", "record_written", "files_under", "check_clearable", "clear_run"]

LOCK_FILE = "run.lock"
MANIFEST = ".crossloco-manifest.json"  # the files crossloco wrote into this folder: {"files": ["metrics.csv", ...]}
# what a run writes into its folder (Runner, RunLogger, plot_training, the preview pages); anything else is the user's
RUN_FILES = ("config.json", "metrics.csv", "checkpoints", "tensorboard", "wandb", "previews", "training.png")


class RunFolderError(RuntimeError):
    """A run folder that cannot be used as it is; ``str()`` is one line naming the folder or file."""


class RunFolderBusy(RunFolderError):
    """Another process holds the run folder's lock."""


_held: dict[Path, list] = {}  # folder -> [open lock file, depth, folders the lock made]: re-entrant within a process


class RunLock:
    """``with RunLock(folder):`` holds ``folder/run.lock`` exclusively (the folder is made if need be), or raises
    :class:`RunFolderBusy` at once, naming the folder and the holder's pid. Re-entrant within a process (the CLI
    takes it before checking the folder; the runner takes it again for its training loop). A folder the lock made
    that holds nothing but the lock when it is released (a run refused before it wrote anything: a bad
    ``--init-from``, robot or URDF) is removed again, with the parents the lock made for it."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def __enter__(self) -> "RunLock":
        key = self.folder.resolve()
        if key in _held:
            _held[key][1] += 1
            return self
        # what this lock makes (the lock file, the folder, its missing parents: deepest first), removed again if unused
        made = [d for d in (self.folder / LOCK_FILE, self.folder, *self.folder.parents) if not os.path.lexists(d)]
        f = _open_lock(self.folder)
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = f.read(64).decode(errors="replace").strip() or "unknown"
            f.close()
            raise RunFolderBusy(f"{self.folder} is in use by another run (pid {holder}); wait for it to end or choose "
                                "another --out") from None
        held = f.read(64).strip()
        if held and not held.isdigit():  # a lock file only ever holds a pid: this one is not ours to overwrite
            f.close()
            raise RunFolderError(f"{self.folder / LOCK_FILE} holds something other than a run's pid; move it away "
                                 "or choose another --out")
        with writing(self.folder / LOCK_FILE):  # only now, holding the lock on a file of ours, is it rewritten
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()}\n".encode())
            f.flush()
        _held[key] = [f, 1, made]
        return self

    def __exit__(self, *exc) -> None:
        key = self.folder.resolve()
        entry = _held[key]
        entry[1] -= 1
        if entry[1] == 0:
            del _held[key]
            # the file stays in a folder of use: removing it would let a process that opened it before the unlink
            # lock a dead inode. A folder this lock made and nothing else wrote into goes, unlinked while still held.
            if entry[2] and _only_the_lock(self.folder):
                _remove_made(entry[2])
            fcntl.flock(entry[0], fcntl.LOCK_UN)
            entry[0].close()


def _only_the_lock(folder: Path) -> bool:
    try:
        return sorted(os.listdir(folder)) == [LOCK_FILE] and not (folder / LOCK_FILE).is_symlink()
    except OSError:
        return False


def _remove_made(made: list[Path]) -> None:
    """Remove what the lock made: its lock file, then the folders, deepest first; a folder that is no longer
    empty (another process wrote there meanwhile) stays, and so do those above it."""
    try:
        for path in made:
            os.unlink(path) if path.name == LOCK_FILE else os.rmdir(path)
    except OSError:
        pass


def _open_lock(folder: Path):
    """``folder/run.lock`` opened for reading and writing, made if need be, never truncated here (the holder's pid
    in it is read before anything is written). A symbolic link, hard link or anything but a plain file in its place
    is refused: the lock must never write through to a file that is not its own."""
    path = folder / LOCK_FILE
    with writing(folder):
        folder.mkdir(parents=True, exist_ok=True)
    with writing(path):
        try:
            # O_NOFOLLOW: a link is refused, not followed; O_NONBLOCK: a FIFO in its place cannot hang the open
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            if exc.errno in (errno.ELOOP, errno.EISDIR):
                raise RunFolderError(f"{path} is a {'symbolic link' if exc.errno == errno.ELOOP else 'folder'}, "
                                     "not a lock file; move it away or choose another --out") from None
            raise
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        os.close(fd)
        what = "not a plain file" if not stat.S_ISREG(info.st_mode) else "a hard link to another file"
        raise RunFolderError(f"{path} is {what}, not a lock file; move it away or choose another --out")
    return os.fdopen(fd, "r+b")


def earlier_run_files(folder: str | Path) -> list[str]:
    """The names in ``folder`` that an earlier run wrote (:data:`RUN_FILES`), sorted; empty for a new folder."""
    folder = Path(folder)
    return sorted(name for name in RUN_FILES if os.path.lexists(folder / name))


def _recorded(folder: Path) -> set[str]:
    """The paths (relative, ``/``-separated) in the folder's manifest; none if it is missing or unreadable."""
    path = folder / MANIFEST
    try:
        if path.is_symlink() or path.stat().st_size > 2**24:  # a manifest is a plain file of crossloco's, a few kB
            return set()
        files = json.loads(path.read_text())["files"]
    except (OSError, ValueError, TypeError, KeyError, RecursionError):
        return set()
    return {f for f in files if isinstance(f, str)} if isinstance(files, list) else set()


def record_written(folder: str | Path, *paths: str | Path) -> None:
    """Record ``paths`` (files in the run folder ``folder``) in its manifest, as written by crossloco, so that
    ``--overwrite`` may remove them. Call it before writing a file: a run killed in between then leaves a record
    without a file, which is harmless, never a file without its record. One process records (rank 0)."""
    folder = Path(folder)
    recorded = _recorded(folder)
    new = {Path(p).relative_to(folder).as_posix() for p in paths} - recorded
    if new:
        write_text_atomic(folder / MANIFEST, json.dumps({"files": sorted(recorded | new)}, indent=1) + "\n")


def files_under(folder: str | Path, name: str) -> list[str]:
    """Every file at or below ``folder/name``, relative to ``folder``, sorted. Links are not followed: a link is a
    file of its own (removing it leaves what it points to)."""
    folder, top = Path(folder), Path(folder) / name
    if top.is_symlink() or not top.is_dir():
        return [name] if os.path.lexists(top) else []
    found = []
    for root, dirs, files in os.walk(top):
        links = [d for d in dirs if os.path.islink(os.path.join(root, d))]  # walk lists them as folders
        found += [Path(root, f).relative_to(folder).as_posix() for f in files + links]
    return sorted(found)


def _temp_of(f: str, recorded: set[str]) -> bool:
    """Whether ``f`` is the temp file that an atomic write of a recorded file leaves when its run is killed
    mid-write (:func:`crossloco.core.io.atomic_output`'s ``.<stem>.<random><suffix>``, e.g.
    ``checkpoints/.last.x1y2.pt``)."""
    p = Path(f)
    return any(p.parent == Path(r).parent and p.name.startswith(f".{Path(r).stem}.") and p.name.endswith(Path(r).suffix)
               for r in recorded)


def _unrecorded(folder: Path) -> list[str]:
    """The files where a run writes (:data:`RUN_FILES`) that no run recorded (a recorded file's temp counts as it)."""
    recorded = _recorded(folder)
    return [f for name in RUN_FILES for f in files_under(folder, name)
            if f not in recorded and not _temp_of(f, recorded)]


def check_clearable(folder: str | Path) -> None:
    """Raise :class:`RunFolderError` (one line naming the folder and a file) unless every file where a run writes
    in ``folder`` is recorded in its manifest, i.e. :func:`clear_run` would remove crossloco's files only."""
    folder = Path(folder)
    unknown = _unrecorded(folder)
    if unknown:
        none = "" if os.path.lexists(folder / MANIFEST) else " (there is none)"
        more = f" (and {len(unknown) - 1} more files)" if len(unknown) > 1 else ""
        raise RunFolderError(f"--overwrite removes only the files a crossloco run recorded in {folder / MANIFEST}"
                             f"{none}, and {folder / unknown[0]}{more} is not one of them; nothing was removed: move "
                             "your files elsewhere or choose another --out")


def clear_run(folder: str | Path) -> list[str]:
    """Remove the earlier run's files of ``folder``: the ones its manifest records (see :func:`check_clearable`,
    which refuses a folder holding any other file where a run writes), then the folders this leaves empty and the
    manifest. The user's own files elsewhere in the folder and the lock stay. Returns the names of
    :data:`RUN_FILES` it removed from. Call it holding the folder's :class:`RunLock`."""
    folder = Path(folder)
    check_clearable(folder)
    removed = earlier_run_files(folder)
    for name in removed:
        for f in files_under(folder, name):
            (folder / f).unlink()
        top = folder / name
        if top.is_dir() and not top.is_symlink():
            for root, _, _ in os.walk(top, topdown=False):  # deepest first: each is empty when its turn comes
                os.rmdir(root)
    (folder / MANIFEST).unlink(missing_ok=True)
    return removed


def default_run_dir(preset: str, robot: str, root: str | Path = "runs", now: float | None = None) -> Path:
    """``runs/<date>_<time>_<preset>_<robot>`` (Isaac Lab's order: sorts by start time, names what ran);
    ``robot`` a shipped name or a description file (its stem)."""
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S", time.localtime(now))
    return Path(root) / f"{stamp}_{preset}_{Path(robot).stem}"
