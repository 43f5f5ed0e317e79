"""``crossloco export``: what a user takes away from a trained run (policies, USD trajectories, previews)."""

from __future__ import annotations

import click

from .export_policy import policy
from .export_usd import usd, video


@click.group()
def export():
    """Export a trained policy: deployable ONNX/TorchScript, animated USD trajectories, preview videos."""


export.add_command(policy)
export.add_command(usd)
export.add_command(video)
