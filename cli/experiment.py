"""``crossloco experiment run``: the runs of an experiment file trained side by side on this machine (each resumed
where it was cut), then evaluated, compared over methods and seeds, and recorded (experiments/README.md)."""

from __future__ import annotations

import re
import shlex
import time
from contextlib import nullcontext
from pathlib import Path

import click

from crossloco.core.words import count

from .options import check_device, positive_float


@click.group()
def experiment():
    """Experiments as data: a TOML file (experiments/*.toml) names the runs (preset, --set overrides, seeds, budget),
    the motions and the evaluation; `crossloco experiment run` does the rest."""


@experiment.command(name="run")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path), metavar="EXPERIMENT.toml")
@click.option("--dry-run", is_flag=True,
              help="Print the plan (each run's state and `crossloco train` command line) and the estimated GPU time; "
                   "run nothing.")
@click.option("--device", default="auto", show_default=True,
              help="auto (CUDA where present, else the CPU), cpu, cuda or cuda:N, for every run and evaluation. "
                   "--dry-run plans for a CUDA device this machine may lack.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="The experiment's folder: one folder per run (NAME_sSEED), compare/, record.json and record.md. "
                   "Default: runs/<experiment name>.")
@click.option("--parallel", type=click.IntRange(min=1), default=None,
              help="Processes at a time, training and evaluating. Default: 3 on CUDA (one card's best measured "
                   "layout, 3 runs of 16,384 envs under MPS, benchmarks/RESULTS.md), 1 on the CPU.")
@click.option("--steps-per-s", "steps_per_s", type=positive_float, default=1.0e6, show_default=True,
              help="For the estimated GPU time: env steps per second summed over the runs sharing one card (an "
                   "estimate; 1.0-1.3M measured on an H100 or H200, benchmarks/RESULTS.md).")
@click.option("--max-minutes", type=positive_float, default=None,
              help="Stop the training this many minutes after the start: a running run stops with a checkpoint, one "
                   "not started waits. The same command then resumes them; only finished runs are evaluated.")
@click.option("--mps/--no-mps", default=True, show_default=True,
              help="With several processes on CUDA, share the GPU through CUDA MPS where nvidia-cuda-mps-control exists.")
def run(file, dry_run, device, out, parallel, steps_per_s, max_minutes, mps):
    """Run the experiment in EXPERIMENT.toml: every method at every seed as its own `crossloco train` process
    (console output in RUN/train.log), at most --parallel at a time; a run whose folder holds a checkpoint
    resumes (--resume), a finished one is left as it is. Then every finished run is evaluated with `crossloco eval`
    on all clips, training and held-out side by side (and with `crossloco robustness` under the file's other
    conditions), `crossloco eval --compare` puts the methods side by side over their seeds, and OUT/record.json
    and record.md record the runs, the code's commit, the card, the date and each run's figures.

    \b
    Examples:
      crossloco experiment run experiments/table1.toml --dry-run --device cuda
      crossloco experiment run experiments/smoke.toml --device cpu
    """
    from crossloco.apps import experiment_plan as P
    from crossloco.apps.experiment import load_experiment
    from crossloco.config import ConfigError

    try:
        exp = load_experiment(file)
    except ConfigError as exc:
        raise click.ClickException(str(exc)) from None
    device = _device(device, dry_run)
    out = out or Path("runs") / exp.name
    planned = P.plan(exp, out, device)
    parallel = min(parallel or (3 if device.startswith("cuda") else 1), len(planned))
    left = P.gpu_seconds(planned, steps_per_s)
    click.echo(f"experiment {exp.name} ({file}): {count(len(exp.runs), 'method')}, {count(len(planned), 'run')} into "
               f"{out} on {device}, {parallel} at a time")
    for r in planned:
        click.echo(f"  {r.folder.name}: {r.state}; {count(r.iterations, 'iteration')} x {r.steps_per_iteration:,} = "
                   f"{_steps(r.env_steps)} env steps")
        if dry_run and r.train_arguments():
            click.echo(f"    crossloco {shlex.join(r.train_arguments())}")
    click.echo(f"training left: {_steps(sum(r.remaining_env_steps for r in planned))} env steps, estimated GPU time "
               f"{P.duration(left)} at {_steps(steps_per_s)} env steps/s summed on one card (--steps-per-s; an "
               "estimate, evaluation not included)")
    if dry_run:
        click.echo(f"then each finished run: crossloco {_as_run(planned[0].eval_arguments(exp), planned[0].folder)}")
        robust = planned[0].robustness_arguments(exp)
        if robust:
            click.echo(f"and: crossloco {_as_run(robust, planned[0].folder)}")
        if exp.evaluation.compare:
            click.echo(f"and the methods over seeds: crossloco {shlex.join(P.compare_arguments(planned, out))}")
        return
    if exp.motions.path and not Path(exp.motions.path).exists():
        raise click.ClickException(f"{file}: motions.path {exp.motions.path}: no such file or folder here (the runs "
                                   "read it from the current folder)")
    started = time.monotonic()
    deadline = started + max_minutes * 60 if max_minutes else None
    share = mps and device.startswith("cuda") and parallel > 1 and len(planned) > 1
    from crossloco.apps.processes import cuda_mps

    with (cuda_mps(click.echo) if share else nullcontext({})) as env:
        failed = _train(planned, parallel, env, deadline)
        planned = P.plan(exp, out, device)  # what the folders hold now
        failed += _evaluate(exp, planned, out, parallel, env)
    from crossloco.apps.experiment_record import build_record, write_record

    command = shlex.join(["crossloco", "experiment", "run", str(file), "--device", device, "--out", str(out),
                          "--parallel", str(parallel)])
    paths = write_record(build_record(exp, file, planned, out, command, device), out)
    click.echo(f"wrote {paths[0]} and {paths[1]} ({P.duration(time.monotonic() - started)})")
    cut = [r.folder.name for r in planned if not r.finished]
    if cut:
        click.echo(f"not finished: {', '.join(cut)}; the same command resumes {'it' if len(cut) == 1 else 'them'}")
    if failed:
        raise click.ClickException(f"{count(len(failed), 'command')} failed: {'; '.join(failed)}")


def _device(value: str, dry_run: bool) -> str:
    """``--device`` checked as every command checks it; a plan may name a CUDA device this machine lacks."""
    if dry_run and re.fullmatch(r"cuda(:\d+)?", value.strip()):
        return value.strip()
    return check_device(value)


def _train(planned, parallel: int, env: dict, deadline) -> list[str]:
    """Train (or resume) every unfinished run; the failed ones as "label (see LOG)"."""
    from crossloco.apps.processes import Job, run_jobs

    jobs = [Job(f"train {r.folder.name}", r.train_arguments(), r.folder / "train.log", r.folder / "metrics.csv",
                timed=True) for r in planned if not r.finished]
    codes = run_jobs(jobs, parallel, env, click.echo, stagger=True, deadline=deadline)
    return [f"{j.label} (see {j.log})" for j in jobs if codes.get(j.label) not in (0, None)]


def _evaluate(exp, planned, out: Path, parallel: int, env: dict) -> list[str]:
    """Evaluate every finished run not evaluated since its last checkpoint, then compare the methods over seeds;
    the failed commands as "label (see LOG)"."""
    from crossloco.apps import experiment_plan as P
    from crossloco.apps.processes import Job, run_jobs

    finished = [r for r in planned if r.finished]
    jobs = []
    for r in finished:
        if not r.evaluated(r.eval_folder / "metrics.json"):
            jobs.append(Job(f"eval {r.folder.name}", r.eval_arguments(exp), r.folder / "eval.log"))
        robust = r.robustness_arguments(exp)
        if robust and not r.evaluated(r.robustness_folder / "robustness.json"):
            jobs.append(Job(f"robustness {r.folder.name}", robust, r.folder / "robustness.log"))
    codes = run_jobs(jobs, parallel, env, click.echo)
    failed = [f"{j.label} (see {j.log})" for j in jobs if codes.get(j.label) != 0]
    compare = []
    if not exp.evaluation.compare:
        return failed
    evaluated = [r for r in finished if r.evaluated(r.eval_folder / "metrics.json")]
    if evaluated and (jobs or not (out / "compare" / "compare.md").is_file()):
        compare.append(Job("compare", P.compare_arguments(evaluated, out), out / "compare.log"))
    robust = [r for r in finished if r.evaluated(r.robustness_folder / "robustness.json")]
    if robust and (jobs or not (out / "robustness_compare" / "robustness_compare.md").is_file()):
        compare.append(Job("robustness compare", P.robustness_compare_arguments(robust, out), out / "robustness_compare.log"))
    codes = run_jobs(compare, 1, env, click.echo)
    return failed + [f"{j.label} (see {j.log})" for j in compare if codes.get(j.label) != 0]


def _as_run(args: list[str], folder: Path) -> str:
    """A command line with the run's folder written RUN: what every run's command is."""
    name = str(folder)
    return " ".join("RUN" + a[len(name):] if a.startswith(name) else shlex.quote(a) for a in args)


def _steps(n: float) -> str:
    """2.25G, 150.2M, 96k."""
    for unit, size in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if n >= size:
            return f"{n / size:.{2 if unit == 'G' else 1}f}{unit}"
    return f"{n:.0f}"
