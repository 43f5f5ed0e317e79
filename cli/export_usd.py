"""``crossloco export usd`` and ``crossloco export video`` (being written)."""

import click


@click.command()
def usd():
    """Roll a policy out on a clip and write an animated USD stage. Not built yet (issue 6)."""
    raise click.ClickException("`crossloco export usd` is not built yet (issue 6).")


@click.command()
def video():
    """Render the human and the robot side by side. Not built yet (issue 6)."""
    raise click.ClickException("`crossloco export video` is not built yet (issue 6).")
