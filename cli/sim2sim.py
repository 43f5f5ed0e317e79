"""``crossloco sim2sim``: a trained policy in C MuJoCo, outside the simulator it trained in (docs/sim2sim.md)."""

from __future__ import annotations

from pathlib import Path

import click

from .options import positive_float, positive_int, quiet_option, robot_option


@click.command()
@click.argument("policy", metavar="POLICY", type=click.Path(exists=True, path_type=Path))
@click.option("--motions", default=None, metavar="PATH",
              help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips.")
@click.option("--clip", "clips", multiple=True, metavar="NAME",
              help="Play only this clip (repeatable). Default: every clip.")
@click.option("--episodes", type=positive_int, default=1, show_default=True,
              help="Episodes per clip: the first from the clip's start, the others from the later frames "
                   "`crossloco eval --episodes` starts at.")
@click.option("--seconds", type=positive_float, default=None,
              help="Cap each episode at this length (default: the run's episode length, 20 s).")
@click.option("--physics-dt", type=positive_float, default=0.002, show_default=True,
              help="MuJoCo's physics step [s]; it must divide the 20 ms policy step.")
@click.option("--solver", type=click.Choice(["newton", "cg"], case_sensitive=False), default="newton", show_default=True,
              help="MuJoCo's constraint solver.")
@click.option("--iterations", type=positive_int, default=None, help="Solver iterations (default: MuJoCo's, 100).")
@click.option("--mjcf", "mjcf_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Simulate this MJCF instead of the one built from the robot description (it needs the joints, one "
                   "actuator per joint and a `spawn` keyframe; `crossloco export mjcf` writes one).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder. Default: ./sim2sim/<policy name>.")
@robot_option(policy=True)
@quiet_option
def sim2sim(policy, motions, clips, episodes, seconds, physics_dt, solver, iterations, mjcf_path, out, robot, quiet):
    """Play POLICY in C MuJoCo (CPU) on every clip from its start (and --episodes later starts) and score it as
    `crossloco eval` does: upright, completion, RTR (and ACR with the run's mappers), speed against s̄_root, per
    episode. POLICY is a run folder, checkpoint or policy file (exported to ONNX first) or an .onnx file with its
    .onnx.json; the policy runs through onnxruntime, on the robot it was trained on; the observations are computed
    from MuJoCo's state in NumPy, at MuJoCo's own physics step and solver settings. Writes metrics.json, metrics.md,
    per_clip.csv, poses.npz (eval's format), sim2sim.json (the settings) and model.xml (the MJCF). Conventions and
    measurements: docs/sim2sim.md.

    \b
    crossloco sim2sim data/checkpoints/crossloco_aliengo.pt --seconds 8 --out sim2sim/
    crossloco sim2sim data/checkpoints/crossloco_go2.pt --motions clips/ --episodes 4
    crossloco sim2sim policy.onnx --clip walk --physics-dt 0.001 --solver cg
    """
    from crossloco.evaluation.report import summary_line

    out = out or Path("sim2sim") / policy.stem
    click.echo(f"sim2sim {policy}: MuJoCo at {physics_dt * 1000:g} ms, {solver} solver, policy through onnxruntime")
    summary, info = play_in_mujoco(policy, out, motions, episodes, seconds, robot, quiet, clips=clips,
                                   physics_dt=physics_dt, solver=solver.lower(), mjcf=mjcf_path, iterations=iterations)
    click.echo(summary_line(summary))
    if info["falls"]:
        click.echo("fell: " + ", ".join(f"{name} ({why})" for name, why in info["falls"].items()))
    click.echo(f"wrote {out}/metrics.json, metrics.md, per_clip.csv, falls.csv, poses.npz, sim2sim.json, model.xml")


def play_in_mujoco(policy: Path, out: Path, motions, episodes: int, seconds, robot, quiet: bool, **settings):
    """`crossloco sim2sim`'s work, for it and for `crossloco robustness`: the policy in C MuJoCo on every clip and
    start (``settings``: :func:`crossloco.export.sim2sim.sim2sim`'s clips and simulator options), its report written
    to ``out``; returns (the summary, the settings it ran with). A bad input is one line (click's error)."""
    from crossloco.core.progress import follow, progress
    from crossloco.export.policy import ExportError
    from crossloco.export.sim2sim import sim2sim, write_sim2sim_report
    from crossloco.learn.checkpoint import CheckpointError

    try:
        with progress(None, desc="sim2sim", unit="episode", quiet=quiet) as bar:
            ev, info = sim2sim(policy, motions, seconds=seconds, progress=follow(bar), robot=robot, episodes=episodes,
                               **settings)
    except (FileNotFoundError, CheckpointError, ExportError, ValueError) as exc:
        raise click.ClickException(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    return write_sim2sim_report(ev, info, out), info
