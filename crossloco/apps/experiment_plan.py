"""An experiment's plan: each method at each seed as one run with its own folder, what that folder already holds
(a cut run resumes, a finished one is left alone), and the ``crossloco`` command lines that train and evaluate it.
Every run is a ``crossloco`` process of its own (crossloco/apps/processes.py), so the plan is argument lists."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .experiment import Experiment, RunSpec, run_config

__all__ = ["Progress", "PlannedRun", "plan", "read_progress", "compare_arguments", "robustness_compare_arguments",
           "gpu_seconds", "duration"]


@dataclass(frozen=True)
class Progress:
    """What a run folder holds: its newest intact checkpoint's iteration and env steps (0 without one)."""

    iteration: int = 0
    env_steps: int = 0
    wall_s: float = 0.0
    checkpoint: bool = False
    earlier_files: bool = False  # an earlier run's files (config.json, metrics.csv, ...) but no checkpoint


def read_progress(folder: Path) -> Progress:
    """The folder's :class:`Progress`, from the checkpoint ``crossloco train --resume`` would continue from."""
    from crossloco.learn.run_folder import earlier_run_files

    if not (folder / "checkpoints").is_dir():  # no checkpoint to read: torch stays unloaded (a fresh plan)
        return Progress(earlier_files=folder.is_dir() and bool(earlier_run_files(folder)))
    from crossloco.learn.checkpoint import CheckpointError, load_latest

    try:
        _, state, _ = load_latest(folder)
    except FileNotFoundError:
        return Progress(earlier_files=bool(earlier_run_files(folder)))
    except CheckpointError:  # none intact: train --resume says so in its own log
        return Progress(checkpoint=True)
    return Progress(state["iteration"], state.get("env_steps", 0), state.get("wall_s", 0.0), checkpoint=True)


@dataclass
class PlannedRun:
    """One seed of one method: its folder, its budget and the commands that train and evaluate it."""

    spec: RunSpec
    seed: int
    folder: Path
    device: str
    steps_per_iteration: int  # num_envs x ppo.num_steps_per_env
    new_run: list[str]  # the `crossloco train` arguments that start it
    progress: Progress

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def iterations(self) -> int:
        return self.spec.iterations

    @property
    def finished(self) -> bool:
        return self.progress.iteration >= self.iterations

    @property
    def env_steps(self) -> int:
        return self.iterations * self.steps_per_iteration

    @property
    def remaining_env_steps(self) -> int:
        return max(0, self.iterations - self.progress.iteration) * self.steps_per_iteration

    @property
    def state(self) -> str:
        if self.finished:
            return f"finished ({self.progress.iteration} iterations)"
        if self.progress.checkpoint:
            return f"resume at iteration {self.progress.iteration} of {self.iterations}"
        if self.progress.earlier_files:
            return "new (the folder holds an earlier start without a checkpoint: --overwrite)"
        return "new"

    def train_arguments(self) -> list[str] | None:
        """``crossloco train``'s arguments for what is left of the run (None: nothing). A resumed run keeps its
        checkpoint's config, as ``crossloco train --resume`` does; only its budget comes from the file."""
        if self.finished:
            return None
        if self.progress.checkpoint:
            return ["train", "--resume", "--out", str(self.folder), "--iterations", str(self.iterations),
                    "--device", self.device, "--quiet"]
        return self.new_run + (["--overwrite"] if self.progress.earlier_files else [])

    def eval_arguments(self, exp: Experiment) -> list[str]:
        """``crossloco eval`` on every clip of the motions, the training and held-out ones side by side."""
        ev = exp.evaluation
        return ["eval", str(self.folder), *_motions(exp), "--episodes", str(ev.episodes), *_seconds(exp),
                "--device", self.device, "--out", str(self.eval_folder), "--quiet"]

    def robustness_arguments(self, exp: Experiment) -> list[str] | None:
        """``crossloco robustness`` under the file's conditions besides "nominal" (None: it names none); its C MuJoCo
        row where mujoco and onnxruntime are installed, as by default."""
        ev = exp.evaluation
        conditions = [c for c in ev.conditions if c != "nominal"]
        if not conditions:
            return None
        return ["robustness", str(self.folder), *_motions(exp), "--episodes", str(ev.episodes), *_seconds(exp),
                *[a for c in conditions for a in ("--condition", c)], "--push-draws", str(ev.push_draws),
                "--device", self.device, "--out", str(self.robustness_folder), "--quiet"]

    @property
    def eval_folder(self) -> Path:
        return self.folder / "eval"

    @property
    def robustness_folder(self) -> Path:
        return self.folder / "robustness"

    def evaluated(self, report: Path) -> bool:
        """Whether ``report`` (eval/metrics.json, robustness/robustness.json) is of the run's last checkpoint."""
        last = self.folder / "checkpoints" / "last.pt"
        return report.is_file() and last.is_file() and report.stat().st_mtime >= last.stat().st_mtime


def plan(exp: Experiment, out: Path, device: str) -> list[PlannedRun]:
    """Every run of ``exp`` (methods in file order, then seeds) in ``out``/NAME_sSEED on ``device``."""
    planned = []
    for spec in exp.runs:
        cfg = run_config(exp, spec)
        for seed in spec.seeds:
            folder = out / f"{spec.name}_s{seed}"
            planned.append(PlannedRun(spec, seed, folder, device, spec.num_envs * cfg.ppo.num_steps_per_env,
                                      _new_run(exp, spec, seed, folder, device), read_progress(folder)))
    return planned


def _new_run(exp: Experiment, spec: RunSpec, seed: int, folder: Path, device: str) -> list[str]:
    split = exp.motions
    holdout = [a for clip in split.holdout_clips for a in ("--holdout", clip)]
    if split.holdout_fraction is not None:
        holdout = ["--holdout-fraction", f"{split.holdout_fraction:g}"]
    return ["train", "--preset", spec.preset, "--seed", str(seed), "--num-envs", str(spec.num_envs),
            "--iterations", str(spec.iterations), "--device", device, "--out", str(folder), *_motions(exp), *holdout,
            *[a for item in spec.set for a in ("--set", item)], "--quiet"]


def _motions(exp: Experiment) -> list[str]:
    return ["--motions", exp.motions.path] if exp.motions.path else []


def _seconds(exp: Experiment) -> list[str]:
    return ["--seconds", f"{exp.evaluation.seconds:g}"] if exp.evaluation.seconds else []


def compare_arguments(runs: list[PlannedRun], out: Path) -> list[str]:
    """``crossloco eval --compare`` over the runs' evaluations, the seeds of a method under its name."""
    return ["eval", "--compare", *[str(r.eval_folder) for r in runs], *[a for r in runs for a in ("--name", r.name)],
            "--out", str(out / "compare"), "--quiet"]


def robustness_compare_arguments(runs: list[PlannedRun], out: Path) -> list[str]:
    """``crossloco robustness --compare`` over the runs' robustness folders, as :func:`compare_arguments`."""
    return ["robustness", "--compare", *[str(r.robustness_folder) for r in runs],
            *[a for r in runs for a in ("--name", r.name)], "--out", str(out / "robustness_compare"), "--quiet"]


def gpu_seconds(runs: list[PlannedRun], steps_per_s: float) -> float:
    """The training left, at ``steps_per_s`` env steps per second summed over the runs sharing one card: an estimate
    (the measured sums are 1.0-1.3M on an H100 or H200 with 3-15 runs under MPS, benchmarks/RESULTS.md); the
    evaluations come on top."""
    return sum(r.remaining_env_steps for r in runs) / steps_per_s


def duration(seconds: float) -> str:
    """``3 h 05 min``, ``12 min``, ``40 s``."""
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"
