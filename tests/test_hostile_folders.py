"""Run folders that could lose a user's data: a lock path that points elsewhere, user files where a run writes
(--overwrite removes only what a run recorded in its manifest), a full disk and a read-only folder (one line, the
last good checkpoint kept)."""

import builtins
import errno
import io
import json
import os
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.core.io import WriteError, write_text_atomic
from crossloco.learn.checkpoint import load, save
from crossloco.learn.logger import RunLogger
from crossloco.learn.run_folder import (MANIFEST, RunFolderError, RunLock, check_clearable, clear_run,
                                        record_written)

TINY = ["--num-envs", "4", "--quiet", "--device", "cpu", "--set", "network.actor_hidden=[32,32]",
        "--set", "network.critic_hidden=[32,32]", "--set", "network.mapper_hidden=[32,32]"]
NO_SPACE = os.strerror(errno.ENOSPC)


def _train(*args):
    return CliRunner().invoke(cli, ["train", *TINY, *args])


def _one_line_error(r, line: str) -> None:
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    errors = [s for s in r.output.splitlines() if s.startswith("Error")]  # the progress lines may come after it
    assert errors == [f"Error: {line}"], r.output


# ------------------------------------------------------------------ the lock
def test_a_lock_that_is_a_symbolic_link_is_refused_and_its_target_untouched(tmp_path):
    run, precious = tmp_path / "R", tmp_path / "V"
    run.mkdir()
    (run / "config.json").write_text("{}\n")
    precious.write_text("precious\n")
    (run / "run.lock").symlink_to(precious)
    r = _train("--iterations", "2", "--out", str(run))
    _one_line_error(r, f"{run / 'run.lock'} is a symbolic link, not a lock file; move it away or choose another --out")
    assert precious.read_text() == "precious\n"
    (run / "run.lock").unlink()
    (run / "run.lock").symlink_to(tmp_path / "nowhere")  # a dangling link: not created through either
    with pytest.raises(RunFolderError, match="is a symbolic link"):
        with RunLock(run):
            pass
    assert not (tmp_path / "nowhere").exists()


def test_a_lock_path_that_is_not_a_plain_file_of_its_own_is_refused(tmp_path):
    precious = tmp_path / "V"
    precious.write_text("precious\n")
    cases = {"hard link": lambda p: os.link(precious, p), "fifo": os.mkfifo, "folder": os.mkdir,
             "other content": lambda p: p.write_text("my notes\n")}
    for name, make in cases.items():
        run = tmp_path / name
        run.mkdir()
        make(run / "run.lock")
        with pytest.raises(RunFolderError, match=rf"{run / 'run.lock'} (is|holds) "):
            with RunLock(run):
                pass
    assert precious.read_text() == "precious\n"
    run = tmp_path / "earlier"
    run.mkdir()
    (run / "run.lock").write_text("12345\n")  # an earlier run's pid: taken over
    with RunLock(run):
        assert (run / "run.lock").read_text() == f"{os.getpid()}\n"


# ------------------------------------------------------------------ --overwrite and the manifest
def test_overwrite_refuses_user_files_where_a_run_writes_and_deletes_nothing(tmp_path):
    run = tmp_path / "R"
    (run / "checkpoints").mkdir(parents=True)
    (run / "tensorboard" / "other").mkdir(parents=True)
    (run / "checkpoints" / "my_model.pt").write_text("mine")
    (run / "tensorboard" / "other" / "ev").write_text("mine")
    (run / "config.json").write_text('{"app":1}\n')
    r = _train("--iterations", "2", "--out", str(run), "--overwrite")
    _one_line_error(r, f"--overwrite removes only the files a crossloco run recorded in {run / MANIFEST} (there is "
                       f"none), and {run / 'config.json'} (and 2 more files) is not one of them; "
                       "nothing was removed: move your files elsewhere or choose another --out")
    assert (run / "checkpoints" / "my_model.pt").read_text() == "mine"
    assert (run / "tensorboard" / "other" / "ev").read_text() == "mine"
    assert (run / "config.json").read_text() == '{"app":1}\n'


def _earlier_run(run: Path) -> None:
    """The files a run writes, each recorded as a run records them."""
    for name in ("config.json", "metrics.csv", "checkpoints/last.pt", "tensorboard/events.out.tfevents.1.host.2"):
        record_written(run, run / name)
        write_text_atomic(run / name, "x\n")


def test_clear_run_removes_only_recorded_files(tmp_path):
    run = tmp_path / "R"
    _earlier_run(run)
    (run / "notes.txt").write_text("mine\n")  # not where a run writes: stays, and does not refuse
    (run / "checkpoints" / "mine.pt").write_text("mine\n")
    with pytest.raises(RunFolderError, match=rf"{run / 'checkpoints' / 'mine.pt'} is not one of them"):
        clear_run(run)
    assert (run / "metrics.csv").exists() and (run / "checkpoints" / "mine.pt").exists()  # nothing removed
    (run / "checkpoints" / "mine.pt").unlink()
    (run / "checkpoints" / ".last.k2j3h4.pt").write_text("half")  # a run killed mid-write left its temp file
    assert clear_run(run) == ["checkpoints", "config.json", "metrics.csv", "tensorboard"]
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]  # the emptied folders and the manifest too


def test_clear_run_never_follows_a_link_out_of_the_folder(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "x").write_text("precious\n")
    run = tmp_path / "R"
    _earlier_run(run)
    (run / "previews").symlink_to(outside)
    # a manifest that lists what is behind the link and outside the folder, as a hostile folder could hold
    data = json.loads((run / MANIFEST).read_text())
    data["files"] += ["previews/x", "../outside/x"]
    (run / MANIFEST).write_text(json.dumps(data))
    with pytest.raises(RunFolderError, match=rf"{run / 'previews'} is not one of them"):
        check_clearable(run)
    data["files"].append("previews")  # the link itself recorded: removing it leaves what it points to
    (run / MANIFEST).write_text(json.dumps(data))
    clear_run(run)
    assert not os.path.lexists(run / "previews") and (outside / "x").read_text() == "precious\n"


def test_a_run_records_every_file_it_writes_and_overwrite_replaces_it(tmp_path):
    run = tmp_path / "R"
    r = _train("--iterations", "2", "--save-interval", "1", "--out", str(run))
    assert r.exit_code == 0, r.output
    written = {p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()} - {"run.lock", MANIFEST}
    assert written >= {"config.json", "metrics.csv", "training.png", "checkpoints/last.pt",
                       "checkpoints/ckpt_000002.pt"}
    assert any(f.startswith("tensorboard/events.out.tfevents.") for f in written)
    assert written == set(json.loads((run / MANIFEST).read_text())["files"])
    (run / "notes.txt").write_text("mine\n")
    r = _train("--iterations", "1", "--out", str(run), "--overwrite")
    assert r.exit_code == 0, r.output
    assert "removed the earlier run's checkpoints, config.json, metrics.csv, tensorboard, training.png" in r.output
    assert load(run)["iteration"] == 1 and not (run / "checkpoints" / "ckpt_000002.pt").exists()
    assert (run / "notes.txt").read_text() == "mine\n"


# ------------------------------------------------------------------ a full disk, a read-only folder
class _FullDisk(io.RawIOBase):
    """The file ``f`` on a disk that fills after ``room`` bytes: from then on every write fails as the kernel's does."""

    def __init__(self, f, room: int = 10_000):
        self.f, self.room = f, room

    def writable(self):
        return True

    def write(self, data):
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, NO_SPACE)
        self.room -= len(data)
        return self.f.write(data)


def _save_on_a_full_disk(real_save):
    """torch.save onto a disk that fills: through a buffer, as onto an open file (torch then raises its own
    RuntimeError over the write's OSError)."""
    return lambda obj, f, *args, **kwargs: real_save(obj, io.BufferedWriter(_FullDisk(f)), *args, **kwargs)


def test_a_full_disk_at_a_checkpoint_is_one_line_and_the_last_good_one_stays(tmp_path, monkeypatch):
    real_save, calls = torch.save, []
    full = _save_on_a_full_disk(real_save)

    def save_until_full(obj, f, *args, **kwargs):  # the first checkpoint (ckpt_1, last.pt) fits, the second not
        calls.append(f)
        return (real_save if len(calls) <= 2 else full)(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save_until_full)
    run = tmp_path / "R"
    r = _train("--iterations", "2", "--save-interval", "1", "--out", str(run))
    _one_line_error(r, f"cannot write {run / 'checkpoints' / 'ckpt_000002.pt'}: {NO_SPACE}")
    assert load(run)["iteration"] == 1  # last.pt: the last good checkpoint, whole
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ckpt_000001.pt", "last.pt"]  # no temp file


def test_save_keeps_the_earlier_file_when_the_disk_fills(tmp_path, monkeypatch):
    path = save({"iteration": 1}, tmp_path / "last.pt")
    monkeypatch.setattr(torch, "save", _save_on_a_full_disk(torch.save))
    with pytest.raises(WriteError) as caught:
        save({"iteration": 2, "weights": torch.zeros(10_000)}, path)  # 40 kB: more than the disk's room
    assert str(caught.value) == f"cannot write {path}: {NO_SPACE}"
    assert torch.load(path)["iteration"] == 1 and [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_a_full_disk_in_the_logs_is_one_error_naming_the_file(tmp_path, monkeypatch):
    real_open = builtins.open

    def full_for_metrics(file, mode="r", *args, **kwargs):
        if str(file).endswith("metrics.csv") and "a" in mode:
            raise OSError(errno.ENOSPC, NO_SPACE)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", full_for_metrics)
    with pytest.raises(WriteError, match=rf"^cannot write {tmp_path / 'metrics.csv'}: {NO_SPACE}$"):
        with RunLogger(tmp_path, log=lambda s: None) as logger:
            logger.write({"iteration": 1})
    (events,) = (tmp_path / "tensorboard").glob("events.out.tfevents.*")
    assert events.stat().st_size > 0  # opened, flushed and closed despite the error


def _read_only(folder: Path, monkeypatch) -> None:
    """``folder`` read-only: chmod, or as root (whom chmod does not stop) every open for writing in it refused."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return
    inside = str(folder.resolve())
    real_os_open, real_open = os.open, builtins.open

    def refuse(path):
        if os.path.abspath(path).startswith(inside):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))

    def os_open(path, flags, *args, **kwargs):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            refuse(path)
        return real_os_open(path, flags, *args, **kwargs)

    def open_(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and set(mode) & set("wax+"):
            refuse(file)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(os, "open", os_open)
    monkeypatch.setattr(builtins, "open", open_)


def test_a_read_only_run_folder_is_one_line(tmp_path, monkeypatch):
    run = tmp_path / "R"
    run.mkdir()
    _read_only(run, monkeypatch)
    try:
        r = _train("--iterations", "1", "--out", str(run))
    finally:
        run.chmod(0o755)
    _one_line_error(r, f"cannot write {run / 'run.lock'}: {os.strerror(errno.EACCES)}")
    assert list(run.iterdir()) == []
