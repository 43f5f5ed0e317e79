"""``crossloco export html`` (a self-contained player page per rollout) and ``crossloco view`` (the same page,
opened in the default browser).

Both roll the trained policy out like ``export usd`` (:func:`crossloco.export.rollout.record`, mean action;
``--stochastic``: sampled) and write the page from that Recording (:mod:`crossloco.export.html_player`).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import webbrowser
from pathlib import Path

import click

from .export_usd import _DEVICE, _MOTIONS, _POLICY, _ROBOT, _built, _check_clip, _clip_names, _describe, _export_jobs
from .options import positive_float, quiet_option, stochastic_option

_SECONDS = click.option("--seconds", type=positive_float, default=None,
                        help="Record at most this long [s]. Default: until the clip ends (or the robot falls).")
_HUMAN_OFFSET = click.option("--human-offset", type=float, nargs=3, default=(0.0, 1.0, 0.0), show_default=True,
                             metavar="X Y Z", help="Where the human skeleton stands relative to the robot [m].")


def _playback_options(command):
    """The options ``export html`` and ``view`` share after their own: where the human stands, the device, the
    robot check, sampled actions, progress."""
    for option in reversed((_HUMAN_OFFSET, _DEVICE, _ROBOT, stochastic_option, quiet_option)):
        command = option(command)
    return command


def _page(trained, policy_path: Path, clip: str, seconds, stochastic: bool, quiet: bool, out: Path,
          human_offset, index_href: str | None = None):
    """Roll out ``clip`` and write its page at ``out``; returns the Recording and the page's metrics
    (``(rec, None)`` when the robot terminated on the first step: no page)."""
    from crossloco.core.io import write_text_atomic
    from crossloco.export.html_player import page_html, rollout_page
    from crossloco.learn.networks import action_noise

    rec, data = rollout_page(trained.task, trained.policy, trained.mappers, clip, seconds,
                             action_noise(stochastic, trained.task.device), str(policy_path), human_offset, index_href,
                             quiet=quiet)
    if data is None:
        return rec, None
    try:
        write_text_atomic(out, page_html(data))
    except OSError as exc:
        raise click.ClickException(f"cannot write {out}: {exc.strerror or exc}") from None
    return rec, data["metrics"]


def _summary(rec, metrics) -> str:
    acr, rtr = metrics["ACR"], metrics["RTR"]
    return f"{_describe(rec)}; ACR {acr:.3f}, RTR {rtr:.3f}" if acr is not None and rtr is not None else _describe(rec)


@click.command()
@_POLICY
@click.option("--clip", default=None, help="Clip to play (its file name without .bvh). Required without --batch.")
@_MOTIONS
@_SECONDS
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="Output .html file; with --batch, the folder for one page per clip and index.html.")
@click.option("--batch", is_flag=True, help="A page for every clip of the motion set, and an index.html, in --out.")
@_playback_options
def html(policy_path, clip, motions, seconds, out, batch, human_offset, device, robot, stochastic, quiet):
    """Roll a policy out on a clip and write a self-contained HTML player.

    \b
    One file, no network needed to view it (open it from disk in any current browser):
    the robot (drawn from the asset's colliders, one colour per leg) beside the human
    skeleton on a ground grid, s̄_root on the ground; play/pause, a time scrubber,
    playback speed, an orbit camera and a follow mode; per-step r_cpd, r_root and the
    robot's planar speed vs s̄_root's, and the episode's metrics (ACR, RTR, ...). A fall
    or the episode's end shows as a banner at its frame and a mark on the scrubber.

    \b
    Examples:
      crossloco export html data/checkpoints/crossloco_aliengo.pt --clip walk --out walk.html
      crossloco export html runs/walk --batch --out pages/
    """
    from crossloco.core.progress import progress
    from crossloco.export.html_player import write_index

    def check_page(path: Path) -> None:
        if path.suffix.lower() not in (".html", ".htm"):
            raise click.BadParameter(f"{path}: an HTML page must end in .html or .htm", param_hint="--out")

    jobs = _export_jobs(clip, batch, out, _clip_names(motions), (".html", ".htm"), ".html", check_page)

    t0 = time.time()
    trained = _built(policy_path, motions, device, quiet, robot)
    if batch:
        click.echo(f"policy {policy_path}: {len(jobs)} clips -> {out}/, env built in {time.time() - t0:.1f} s")
    entries = []
    bar = progress(len(jobs), desc="clips", unit="clip", quiet=quiet or not batch)
    for k, (name, path) in enumerate(jobs, 1):
        t1 = time.time()
        rec, metrics = _page(trained, policy_path, name, seconds, stochastic, quiet, path, human_offset,
                             index_href="index.html" if batch else None)
        bar.update()
        prefix = f"[{k}/{len(jobs)}] " if batch else ""
        if metrics is None:
            msg = f"{name}: the robot terminated ({rec.termination}) on the first step, nothing to show"
            if not batch:
                raise click.ClickException(msg)
            bar.write(f"{prefix}{msg}")
            entries.append({"clip": name, "error": msg})
            continue
        entries.append({"clip": name, "href": path.name, "metrics": metrics})
        bar.write(f"{prefix}wrote {path} ({path.stat().st_size / 1024:.0f} KiB): {name}, {_summary(rec, metrics)}; "
                  f"{time.time() - t1:.1f} s")
    bar.close()
    if batch:
        index = write_index(entries, out / "index.html", policy=str(policy_path))
        click.echo(f"wrote {index}: {sum('href' in e for e in entries)} of {len(jobs)} clips, {time.time() - t0:.1f} s")


def has_display() -> bool:
    """Whether a browser window can open here: on Linux and the BSDs an X or Wayland display must be set."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


@click.command()
@_POLICY
@click.option("--clip", required=True, help="Clip to play (its file name without .bvh).")
@_MOTIONS
@_SECONDS
@_playback_options
def view(policy_path, clip, motions, seconds, human_offset, device, robot, stochastic, quiet):
    """Roll a policy out on a clip and open the HTML player in the default browser.

    The page (as `crossloco export html` writes it) goes to a temporary folder; without a
    display (no $DISPLAY / $WAYLAND_DISPLAY) or a browser, its path is printed instead.

    \b
    Example:
      crossloco view data/checkpoints/crossloco_aliengo.pt --clip walk --seconds 6
    """
    names = _clip_names(motions)
    _check_clip(clip, names)
    trained = _built(policy_path, motions, device, quiet, robot)
    out = Path(tempfile.mkdtemp(prefix="crossloco-view-")) / f"{clip}.html"
    rec, metrics = _page(trained, policy_path, clip, seconds, stochastic, quiet, out, human_offset)
    if metrics is None:
        raise click.ClickException(f"{clip}: the robot terminated ({rec.termination}) on the first step, "
                                   "nothing to show")
    click.echo(f"wrote {out}: {clip}, {_summary(rec, metrics)}")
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
