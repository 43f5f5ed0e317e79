"""Click options shared by several commands."""

from __future__ import annotations

import click

stochastic_option = click.option(
    "--stochastic", is_flag=True,
    help="Sample the actions from the policy's Gaussian as in training (seed 0) instead of taking its mean. "
         "A policy that leans on its exploration noise falls more often without it.")
