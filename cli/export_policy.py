"""``crossloco export policy`` (being written)."""

import click


@click.command()
def policy():
    """Export the actor as ONNX or TorchScript. Not built yet (issue 6)."""
    raise click.ClickException("`crossloco export policy` is not built yet (issue 6).")
