"""``crossloco`` commands side by side on this machine: each its own process (a crash ends that one alone), at most
N at a time, console output appended to a log file, one line per start and end; and CUDA MPS around them, so that
the processes sharing one GPU run their kernels side by side instead of taking turns.

What the GPU scripts measured and did (benchmarks/RESULTS.md): MPS was the fastest layout for 3, 6 and 15 runs on
one card; the first run starts alone until its first iteration (it compiles the Warp kernels into the shared
cache the others then read); each process gets its share of the CPU threads.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Job", "run_jobs", "cuda_mps", "crossloco_command"]

STAGGER_S = 120.0  # the longest the first job runs alone (a first compilation of every kernel takes about a minute)
POLL_S = 0.2


@dataclass
class Job:
    """One ``crossloco`` command: ``args`` after ``crossloco``, its console output appended to ``log``."""

    label: str  # how the progress lines name it
    args: list[str]
    log: Path
    # a file whose change says the process is past its start-up (a run's metrics.csv: its first iteration is done)
    started_file: Path | None = None
    # append --max-minutes with what is left of the launcher's time when the job starts (a training run)
    timed: bool = False


def crossloco_command(args: list[str]) -> list[str]:
    """The command line of ``crossloco ARGS`` in this interpreter (the venv that runs the launcher)."""
    return [sys.executable, "-m", "crossloco.cli.main", *args]


def run_jobs(jobs: list[Job], parallel: int, env: dict | None = None, echo=print, stagger: bool = False,
             deadline: float | None = None) -> dict[str, int | None]:
    """Run ``jobs`` in order, at most ``parallel`` at a time, and wait for all; ``{label: exit status}``, None for a
    job not started because ``deadline`` (``time.monotonic()``) had passed. ``stagger``: the first job runs alone
    until its ``started_file`` changes (or it ends). Ctrl-C reaches the jobs too (one process group): they stop as
    they do on their own (a training run with a checkpoint), and this waits for them before it re-raises."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // max(1, min(parallel, len(jobs) or 1)))))
    pending, running, codes = list(jobs), {}, {}
    first = None  # (process, file, its mtime at the start, start time) while the first job runs alone
    total, started, done = len(jobs), 0, 0
    try:
        while pending or running:
            alone = first is not None and _alone(*first)
            while pending and len(running) < parallel and not alone:
                job = pending.pop(0)
                left = None if deadline is None else deadline - time.monotonic()
                if job.timed and left is not None and left <= 0:
                    codes[job.label] = None
                    echo(f"{_now()} not started {job.label}: the time given (--max-minutes) is up")
                    continue
                mtime = _mtime(job.started_file) if job.started_file is not None else None
                process = _start(job, env, left if job.timed else None)
                running[process] = (job, time.monotonic())
                started += 1
                echo(f"{_now()} start {job.label} [{started}/{total}] (log {job.log})")
                if stagger and parallel > 1 and len(jobs) > 1 and job.started_file is not None:
                    stagger, alone = False, True  # the first job started, alone for a while
                    first = (process, job.started_file, mtime, time.monotonic())
            for process in [p for p in running if p.poll() is not None]:
                job, since = running.pop(process)
                codes[job.label] = process.returncode
                done += 1
                how = "done" if process.returncode == 0 else f"FAILED (exit status {process.returncode}; see {job.log})"
                echo(f"{_now()} {how} {job.label} [{done}/{total}] after {_elapsed(time.monotonic() - since)}")
            if first is not None and not _alone(*first):
                first = None
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        for process in running:
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:  # a signal sent to the launcher alone: end the job too
                process.terminate()
        raise
    return codes


def _start(job: Job, env: dict, left_s: float | None) -> subprocess.Popen:
    args = job.args + (["--max-minutes", f"{max(left_s, 1.0) / 60:.3f}"] if left_s is not None else [])
    job.log.parent.mkdir(parents=True, exist_ok=True)
    with open(job.log, "ab") as log:  # the child holds its own copy of the descriptor
        log.write(f"\n$ crossloco {shlex.join(args)}\n".encode())
        log.flush()
        return subprocess.Popen(crossloco_command(args), stdout=log, stderr=subprocess.STDOUT, env=env)


def _alone(process: subprocess.Popen, path: Path, mtime_at_start, since: float) -> bool:
    """Whether the first job still runs alone: it has not ended, ``path`` has not changed, the wait is not over."""
    return process.poll() is None and _mtime(path) == mtime_at_start and time.monotonic() - since < STAGGER_S


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def _now() -> str:
    return time.strftime("%H:%M:%S")


def _elapsed(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


@contextmanager
def cuda_mps(echo=print):
    """CUDA MPS for the processes started inside: the environment they need (``{}`` without MPS). Starts the control
    daemon where ``nvidia-cuda-mps-control`` exists and stops it at the end; a daemon that was already running
    there is used and left running."""
    control = shutil.which("nvidia-cuda-mps-control")
    if control is None:
        echo("no nvidia-cuda-mps-control on this machine: the runs share the GPU without MPS")
        yield {}
        return
    # the folders benchmarks/gpu_mps.sh used, so that a daemon either started is found by the other
    env = {"CUDA_MPS_PIPE_DIRECTORY": "/tmp/mps-pipe", "CUDA_MPS_LOG_DIRECTORY": "/tmp/mps-log"}
    for folder in env.values():
        Path(folder).mkdir(parents=True, exist_ok=True)
    full = {**os.environ, **env}
    started = subprocess.run([control, "-d"], env=full, capture_output=True, text=True).returncode == 0
    echo("CUDA MPS on" if started else "CUDA MPS: a control daemon already runs here; the runs use it")
    try:
        yield env
    finally:
        if started:
            subprocess.run([control], input="quit\n", env=full, capture_output=True, text=True)
