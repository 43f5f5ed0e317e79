"""``crossloco export html``: a self-contained player page per rollout (:mod:`crossloco.export.html_player`), and
the page writing ``crossloco view`` shares.

The policy rolls out like ``export usd`` (:mod:`crossloco.cli.rollouts`) and the page is written from that
Recording.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from . import rollouts
from crossloco.core.words import count

from .options import positive_float, quiet_option, stochastic_option
from .rollouts import DEVICE, MOTIONS, POLICY, ROBOT, clip_names, describe, export_jobs

SECONDS = click.option("--seconds", type=positive_float, default=None,
                        help="Record at most this long [s]. Default: until the clip ends (or the robot falls).")
HUMAN_OFFSET = click.option("--human-offset", type=float, nargs=3, default=(0.0, 1.0, 0.0), show_default=True,
                             metavar="X Y Z", help="Where the human skeleton stands relative to the robot [m].")


def playback_options(command):
    """The options ``export html`` and ``view`` share after their own: where the human stands, the device, the
    robot check, sampled actions, progress."""
    for option in reversed((HUMAN_OFFSET, DEVICE, ROBOT, stochastic_option, quiet_option)):
        command = option(command)
    return command


def write_page(trained, policy_path: Path, clip: str, seconds, stochastic: bool, quiet: bool, out: Path,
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


def page_summary(rec, metrics) -> str:
    acr, rtr = metrics["ACR"], metrics["RTR"]
    return f"{describe(rec)}; ACR {acr:.3f}, RTR {rtr:.3f}" if acr is not None and rtr is not None else describe(rec)


@click.command()
@POLICY
@click.option("--clip", default=None, help="Clip to play (its file name without .bvh). Required without --batch.")
@MOTIONS
@SECONDS
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="Output .html file; with --batch, the folder for one page per clip and index.html.")
@click.option("--batch", is_flag=True, help="A page for every clip of the motion set, and an index.html, in --out.")
@playback_options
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
      crossloco export html runs/2026-12-16_14-25-01_crossloco_aliengo --batch --out pages/
    """
    from crossloco.core.progress import progress
    from crossloco.export.html_player import write_index

    def check_page(path: Path) -> None:
        if path.suffix.lower() not in (".html", ".htm"):
            raise click.BadParameter(f"{path}: an HTML page must end in .html or .htm", param_hint="--out")

    jobs = export_jobs(clip, batch, out, clip_names(motions), (".html", ".htm"), ".html", check_page)

    t0 = time.time()
    trained = rollouts.built(policy_path, motions, device, quiet, robot)
    if batch:
        click.echo(f"policy {policy_path}: {count(len(jobs), 'clip')} -> {out}/, env built in {time.time() - t0:.1f} s")
    entries = []
    bar = progress(len(jobs), desc="clips", unit="clip", quiet=quiet or not batch)
    for k, (name, path) in enumerate(jobs, 1):
        t1 = time.time()
        rec, metrics = write_page(trained, policy_path, name, seconds, stochastic, quiet, path, human_offset,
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
        bar.write(f"{prefix}wrote {path} ({path.stat().st_size / 1024:.0f} KiB): {name}, {page_summary(rec, metrics)}; "
                  f"{time.time() - t1:.1f} s")
    bar.close()
    if batch:
        index = write_index(entries, out / "index.html", policy=str(policy_path))
        click.echo(f"wrote {index}: {sum('href' in e for e in entries)} of {count(len(jobs), 'clip')}, {time.time() - t0:.1f} s")
