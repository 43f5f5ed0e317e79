"""``crossloco export mjcf``: the robot as MuJoCo XML (crossloco/robot/mjcf.py), the model ``crossloco sim2sim`` runs."""

from __future__ import annotations

from pathlib import Path

import click

from .options import positive_float, robot_option


@click.command()
@robot_option(default="aliengo")
@click.option("--out", "-o", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="MJCF file to write (.xml).")
@click.option("--urdf", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Read this URDF instead of the one the description names.")
@click.option("--physics-dt", type=positive_float, default=0.002, show_default=True, help="<option timestep> [s].")
def mjcf(robot, out, urdf, physics_dt):
    """Write the robot as an MJCF model for MuJoCo: the merged bodies (masses, COM, full inertia tensors), primitive
    colliders, joint limits, free base, PD position actuators (kp, kv = kd, forcerange = the effort limits), a ground
    plane with the training friction and contact softness, and a `spawn` keyframe (default pose at the spawn
    height). The same source as the USD asset (`crossloco asset build`); mapping: crossloco/robot/mjcf.py.

    \b
    crossloco export mjcf --out aliengo.xml
    python -m mujoco.viewer --mjcf aliengo.xml
    """
    from crossloco.robot.description import RobotError, load_robot
    from crossloco.robot.mjcf import build_robot_mjcf
    from crossloco.robot.urdf import URDFError

    try:
        path, model = build_robot_mjcf(load_robot(robot), out, urdf=urdf, timestep=physics_dt)
    except (RobotError, URDFError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    except OSError as exc:
        raise click.ClickException(f"cannot write {out}: {exc.strerror or exc}") from None
    click.echo(f"wrote {path} ({len(model.bodies)} bodies, {len(model.joints)} actuated joints, "
               f"{sum(len(b.colliders) for b in model.bodies)} colliders, {model.total_mass:.3f} kg)")
