"""``crossloco view``: the page ``crossloco export html`` writes, in a temporary folder, opened in the default browser."""

from __future__ import annotations

import os
import sys
import tempfile
import webbrowser
from pathlib import Path

import click

from . import rollouts
from .export_html import SECONDS, page_summary, playback_options, write_page
from .rollouts import MOTIONS, POLICY, check_clip, clip_names


def has_display() -> bool:
    """Whether a browser window can open here: on Linux and the BSDs an X or Wayland display must be set."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


@click.command()
@POLICY
@click.option("--clip", required=True, help="Clip to play (its file name without .bvh).")
@MOTIONS
@SECONDS
@playback_options
def view(policy_path, clip, motions, seconds, human_offset, device, robot, stochastic, quiet):
    """Roll a policy out on a clip and open the HTML player in the default browser.

    The page (as `crossloco export html` writes it) goes to a temporary folder; without a
    display (no $DISPLAY / $WAYLAND_DISPLAY) or a browser, its path is printed instead.

    \b
    Example:
      crossloco view data/checkpoints/crossloco_aliengo.pt --clip walk --seconds 6
    """
    names = clip_names(motions)
    check_clip(clip, names)
    trained = rollouts.built(policy_path, motions, device, quiet, robot)
    out = Path(tempfile.mkdtemp(prefix="crossloco-view-")) / f"{clip}.html"
    rec, metrics = write_page(trained, policy_path, clip, seconds, stochastic, quiet, out, human_offset)
    if metrics is None:
        raise click.ClickException(f"{clip}: the robot terminated ({rec.termination}) on the first step, "
                                   "nothing to show")
    click.echo(f"wrote {out}: {clip}, {page_summary(rec, metrics)}")
    opened = False
    if has_display():
        try:
            opened = webbrowser.open(out.resolve().as_uri())
        except webbrowser.Error:
            opened = False
    if opened:
        click.echo("opened it in the default browser")
    else:
        click.echo(f"no display or browser here: open {out} in a browser")
