"""``crossloco asset build``: the Aliengo URDF -> a UsdPhysics articulation."""

from __future__ import annotations

from pathlib import Path

import click

from .options import non_negative_float, positive_float


@click.group()
def asset():
    """Robot assets."""


@asset.command()
@click.option("--urdf", "urdf_path", type=click.Path(path_type=Path), required=True,
              help="Unitree's aliengo.urdf (e.g. ../shared/assets/aliengo/unitree_ros/robots/aliengo_description/urdf/aliengo.urdf).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("assets/aliengo.usda"), show_default=True,
              help="Output stage (.usda text or .usdc binary); written atomically.")
@click.option("--stiffness", type=positive_float, default=40.0, show_default=True, help="PD drive kp [N*m/rad] (CrossLoco's Aliengo gain).")
@click.option("--damping", type=non_negative_float, default=2.0, show_default=True, help="PD drive kd [N*m*s/rad].")
def build(urdf_path: Path, out: Path, stiffness: float, damping: float):
    """Convert the Aliengo URDF into a USD articulation: 13 bodies (fixed links merged, masses and
    inertias combined), primitive colliders, 12 revolute joints (FR, FL, RR, RL x hip, thigh, calf)
    with limits, effort/velocity limits and a PD drive."""
    from crossloco.asset import build_usd
    from crossloco.urdf import URDFError, load_aliengo

    try:
        desc = load_aliengo(urdf_path)
        build_usd(desc, out, stiffness=stiffness, damping=damping)
    except (URDFError, ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {out}: {len(desc.bodies)} bodies, {len(desc.joints)} joints, {desc.total_mass:.3f} kg")
