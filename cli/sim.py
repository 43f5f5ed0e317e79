"""``crossloco sim bench``: environment throughput on the CPU or a GPU."""

from __future__ import annotations

import click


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


@sim.command()
@click.option("--num-envs", default="16,64", show_default=True, callback=_int_list, help="Comma-separated env counts.")
@click.option("--device", default="cpu", show_default=True, help="Warp device: cpu or cuda:0.")
@click.option("--steps", default=100, show_default=True, help="Timed policy steps per measurement.")
@click.option("--warmup", default=10, show_default=True, help="Untimed steps first (compilation, graph capture).")
@click.option("--iterations", default=None, type=int, help="Solver iterations (default 10).")
@click.option("--ls-iterations", default=None, type=int, help="Line-search iterations (default 10).")
@click.option("--nconmax", default=None, type=int, help="Contact capacity per world.")
@click.option("--njmax", default=None, type=int, help="Constraint-row capacity per world.")
@click.option("--out", type=click.Path(), default=None, help="Also write the table (Markdown) to this file.")
def bench(num_envs, device, steps, warmup, iterations, ls_iterations, nconmax, njmax, out):
    """Policy env-steps/s of the full env step (zero and random actions) beside the bare physics rate."""
    import warp as wp

    wp.config.quiet = True
    from crossloco.bench import HEADER, bench as run_bench
    from crossloco.config import EnvConfig, override

    changes = {f"solver__{k}": v for k, v in
               dict(iterations=iterations, ls_iterations=ls_iterations, nconmax=nconmax, njmax=njmax).items() if v is not None}
    cfg = override(EnvConfig(), **changes)
    s = cfg.solver
    head = (f"device {wp.get_device(device).name} ({device}); solver {s.solver}, {s.iterations} it, {s.ls_iterations} ls it, "
            f"nconmax {s.nconmax}, njmax {s.njmax}; {cfg.decimation} x {cfg.sim_dt * 1e3:g} ms substeps; {steps} timed steps")
    click.echo(head)
    click.echo(HEADER)
    lines = []
    run_bench(num_envs, device, steps, warmup, cfg, log=lambda line: (click.echo(line), lines.append(line)))
    if out:
        from crossloco.io import write_text_atomic

        write_text_atomic(out, "\n".join([head, "", HEADER, *lines]) + "\n")
        click.echo(f"wrote {out}")
