"""``crossloco sim bench``: environment throughput on the CPU or a GPU."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from .options import DeferredHelp, device_option, non_negative_int, positive_int, quiet_option, robot_option


def _int_list(ctx, param, value: str) -> list[int]:
    try:
        out = [int(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a comma-separated list of integers") from None
    if not out or min(out) < 1:
        raise click.BadParameter("give one or more positive env counts, e.g. 1024,4096")
    return out


@click.group()
def sim():
    """The simulated environment."""


@functools.cache
def _solver():
    """The defaults the help text quotes: the ones the command runs with."""
    from crossloco.config import SolverConfig

    return SolverConfig()


@sim.command()
@click.option("--num-envs", default="16,64", show_default=True, callback=_int_list, help="Comma-separated env counts.")
@robot_option()
@device_option(help="Warp device: auto (CUDA where present, else the CPU), cpu, cuda or cuda:N; checked before any work starts.")
@click.option("--steps", type=positive_int, default=100, show_default=True, help="Timed policy steps per measurement.")
@click.option("--warmup", type=non_negative_int, default=10, show_default=True,
              help="Untimed steps first (compilation, graph capture).")
@click.option("--iterations", default=None, type=positive_int, cls=DeferredHelp,
              help=lambda: f"Solver iterations (default {_solver().iterations}).")
@click.option("--ls-iterations", default=None, type=positive_int, cls=DeferredHelp,
              help=lambda: f"Line-search iterations (default {_solver().ls_iterations}).")
@click.option("--nconmax", default=None, type=positive_int, cls=DeferredHelp,
              help=lambda: "Contact capacity per world (default: the robot's worst case).")
@click.option("--njmax", default=None, type=positive_int, cls=DeferredHelp,
              help=lambda: "Constraint-row capacity per world (default: the robot's worst case).")
@click.option("--out", type=click.Path(), default=None, help="Also write the table (Markdown) to this file.")
@quiet_option
def bench(num_envs, robot, device, steps, warmup, iterations, ls_iterations, nconmax, njmax, out, quiet):
    """Policy env-steps/s of the full env step (zero and random actions) beside the bare physics rate."""
    import warp as wp

    from crossloco.config import EnvConfig, override
    from crossloco.core.progress import progress
    from crossloco.sim.bench import HEADER, bench as run_bench

    changes = {f"solver__{k}": v for k, v in
               dict(iterations=iterations, ls_iterations=ls_iterations, nconmax=nconmax, njmax=njmax).items() if v is not None}
    cfg = override(EnvConfig(), **changes, **({"robot": robot} if robot is not None else {}))
    s = cfg.solver
    head = (f"robot {Path(cfg.robot).stem}; device {wp.get_device(device).name} ({device}); solver {s.solver}, {s.iterations} it, {s.ls_iterations} ls it, "
            f"nconmax {s.nconmax or 'worst case'}, njmax {s.njmax or 'worst case'}; {cfg.decimation} x {cfg.sim_dt * 1e3:g} ms substeps; {steps} timed steps")
    click.echo(head)
    click.echo(HEADER)
    lines = []
    # one bar tick per env count (each builds an env, compiles or loads its kernels, then times it)
    with progress(len(num_envs), desc="env counts", unit="size", quiet=quiet) as bar:
        def log(line):
            bar.write(line)  # above the bar, on stdout
            lines.append(line)
            bar.update()

        run_bench(num_envs, device, steps, warmup, cfg, log=log)
    if out:
        from crossloco.core.io import write_text_atomic

        write_text_atomic(out, "\n".join([head, "", HEADER, *lines]) + "\n")
        click.echo(f"wrote {out}")
