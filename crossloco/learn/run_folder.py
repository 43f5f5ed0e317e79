"""A run folder: its default name, the lock one run holds on it, and the files that say a run was there.

One run writes one folder. Two runs writing the same one would interleave their metrics.csv rows and overwrite
each other's checkpoints, so a run holds an exclusive ``fcntl.flock`` on ``RUN/run.lock`` for its whole life (the
kernel drops it when the process ends, however it ends; the file stays, holding the last holder's pid). A folder
that holds an earlier run's files is refused for a new run unless it is resumed or explicitly overwritten
(:func:`clear_run`).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import time
from pathlib import Path

__all__ = ["LOCK_FILE", "RUN_FILES", "RunFolderBusy", "RunLock", "default_run_dir", "earlier_run_files", "clear_run"]

LOCK_FILE = "run.lock"
# what a run writes into its folder (Runner, RunLogger, plot_training, the preview pages); anything else is the user's
RUN_FILES = ("config.json", "metrics.csv", "checkpoints", "tensorboard", "wandb", "previews", "training.png")


class RunFolderBusy(RuntimeError):
    """Another process holds the run folder's lock."""


_held: dict[Path, list] = {}  # folder -> [open lock file, depth]: the lock is re-entrant within one process


class RunLock:
    """``with RunLock(folder):`` holds ``folder/run.lock`` exclusively (the folder is made if need be), or raises
    :class:`RunFolderBusy` at once, naming the folder and the holder's pid. Re-entrant within a process (the CLI
    takes it before checking the folder; the runner takes it again for its training loop)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def __enter__(self) -> "RunLock":
        key = self.folder.resolve()
        if key in _held:
            _held[key][1] += 1
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        f = open(self.folder / LOCK_FILE, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "unknown"
            f.close()
            raise RunFolderBusy(f"{self.folder} is in use by another run (pid {holder}); wait for it to end or choose "
                                "another --out") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        _held[key] = [f, 1]
        return self

    def __exit__(self, *exc) -> None:
        key = self.folder.resolve()
        entry = _held[key]
        entry[1] -= 1
        if entry[1] == 0:
            del _held[key]
            # the file stays: removing it would let a process that opened it before the unlink lock a dead inode
            fcntl.flock(entry[0], fcntl.LOCK_UN)
            entry[0].close()


def earlier_run_files(folder: str | Path) -> list[str]:
    """The names in ``folder`` that an earlier run wrote (:data:`RUN_FILES`), sorted; empty for a new folder."""
    folder = Path(folder)
    return sorted(name for name in RUN_FILES if (folder / name).exists())


def clear_run(folder: str | Path) -> list[str]:
    """Remove the earlier run's files of ``folder`` (only those, :data:`RUN_FILES`; the user's own files and the
    lock stay). Returns what was removed. Call it holding the folder's :class:`RunLock`."""
    folder = Path(folder)
    removed = earlier_run_files(folder)
    for name in removed:
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    return removed


def default_run_dir(preset: str, robot: str, root: str | Path = "runs", now: float | None = None) -> Path:
    """``runs/<date>_<time>_<preset>_<robot>`` (Isaac Lab's order: sorts by start time, names what ran);
    ``robot`` a shipped name or a description file (its stem)."""
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S", time.localtime(now))
    return Path(root) / f"{stamp}_{preset}_{Path(robot).stem}"
