"""``crossloco export``: what a user takes away from a trained run (policies, USD trajectories, previews, HTML players, MJCF)."""

from __future__ import annotations

import click

from .export_html import html
from .export_mjcf import mjcf
from .export_policy import policy
from .export_slim import slim
from .export_usd import usd
from .export_video import video


@click.group()
def export():
    """Export a trained policy: deployable ONNX/TorchScript, slim policy files, animated USD trajectories, preview videos, HTML players, MJCF for other simulators."""


export.add_command(policy)
export.add_command(slim)
export.add_command(usd)
export.add_command(video)
export.add_command(html)
export.add_command(mjcf)
