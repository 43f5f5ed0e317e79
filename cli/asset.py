"""``crossloco asset build``: a robot description (its URDF, merged) -> a UsdPhysics articulation."""

from __future__ import annotations

from pathlib import Path

import click

from .options import non_negative_float, positive_float, robot_option


@click.group()
def asset():
    """Robot assets."""


@asset.command()
@robot_option(default="aliengo")
@click.option("--urdf", "urdf_path", type=click.Path(path_type=Path), default=None,
              help="Read this URDF instead of the one the description names (which is looked up beside the .toml, "
                   "in $CROSSLOCO_ROBOT_PATH, in the shipped assets/urdf, then in ../shared/assets).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output stage (.usda text or .usdc binary); default assets/<robot>.usda. Written atomically.")
@click.option("--stiffness", type=positive_float, default=None, help="PD drive kp [N*m/rad]; default: the description's kp.")
@click.option("--damping", type=non_negative_float, default=None, help="PD drive kd [N*m*s/rad]; default: the description's kd.")
def build(robot: str, urdf_path: Path | None, out: Path | None, stiffness: float | None, damping: float | None):
    """Convert a robot's URDF into a USD articulation: 13 bodies (fixed links merged, masses and inertias
    combined), primitive colliders, 12 revolute joints in the description's order (FR, FL, RR, RL x hip,
    thigh, calf) with limits, effort/velocity limits and a PD drive. Numbers only: no meshes."""
    from crossloco.robot.asset import build_robot_asset
    from crossloco.robot.description import load_robot

    try:
        desc = load_robot(robot)
        out = out if out is not None else Path("assets") / f"{desc.name}.usda"
        _, model = build_robot_asset(desc, out, urdf=urdf_path, stiffness=stiffness, damping=damping)
    except (ValueError, OSError) as exc:  # URDFError, RobotError: one line naming the file
        raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {out}: {desc.name}, {len(model.bodies)} bodies, {len(model.joints)} joints, {model.total_mass:.3f} kg")
