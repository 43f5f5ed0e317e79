"""``crossloco export usd``: a rollout of a trained policy as an animated USD stage (:mod:`crossloco.cli.rollouts`)."""

from __future__ import annotations

import time
from pathlib import Path

import click

from crossloco.core.words import count

from . import rollouts
from .options import positive_float, quiet_option, stochastic_option
from .rollouts import DEVICE, MOTIONS, POLICY, ROBOT, clip_names, describe, export_jobs


@click.command()
@POLICY
@click.option("--clip", default=None, help="Clip to play (its file name without .bvh). Required without --batch.")
@MOTIONS
@click.option("--seconds", type=positive_float, default=None,
              help="Record at most this long [s]. Default: until the clip ends (or the robot falls).")
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="Output .usda/.usdc/.usd file; with --batch, the folder for one file per clip.")
@click.option("--format", "fmt", type=click.Choice(["usda", "usdc"]), default=None,
              help="USD encoding. Default: from --out's suffix (.usd: usdc); with --batch: usda.")
@click.option("--batch", is_flag=True, help="Export every clip of the motion set into the --out folder.")
@click.option("--human-offset", type=float, nargs=3, default=(0.0, 1.0, 0.0), show_default=True,
              metavar="X Y Z", help="Where the human skeleton stands relative to the robot [m].")
@click.option("--absolute-asset", is_flag=True,
              help="Reference the robot asset by its absolute path (default: relative to the output file).")
@DEVICE
@ROBOT
@stochastic_option
@quiet_option
def usd(policy_path, clip, motions, seconds, out, fmt, batch, human_offset, absolute_asset, device, robot, stochastic,
        quiet):
    """Roll a policy out on a clip and write an animated USD stage.

    \b
    The stage (Z up, metres, 50 time codes per second, one per policy step) holds
      /World/Robot   the robot's asset (referenced), each body's pose time-sampled,
                     joint angles, actions and reward terms as crossloco:* attributes
      /World/Human   the human skeleton (spheres + bone curves), offset by --human-offset
    and a sidecar <out>.npz with every recorded array (crossloco.export.rollout.Recording.load_npz).

    \b
    Examples:
      crossloco export usd runs/2026-12-16_14-25-01_crossloco_aliengo --clip walk --out walk.usda
      crossloco export usd data/checkpoints/crossloco_aliengo.pt --batch --out usd/ --format usdc
    """
    from crossloco.export.rollout import record
    from crossloco.export.usd import stage_format, write_usd
    from crossloco.learn.networks import action_noise

    def checked_format(path: Path) -> str:
        try:
            return stage_format(path, fmt)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--out/--format") from None

    batch_fmt = fmt or "usda"
    jobs = export_jobs(clip, batch, out, clip_names(motions), (".usda", ".usdc", ".usd"), f".{batch_fmt}", checked_format)
    fmt = batch_fmt if batch else checked_format(out)

    from crossloco.core.progress import progress

    t0 = time.time()
    trained = rollouts.built(policy_path, motions, device, quiet, robot)
    if batch:
        click.echo(f"policy {policy_path}: {count(len(jobs), 'clip')} -> {out}/ ({fmt}), env built in {time.time() - t0:.1f} s")
    clips_bar = progress(len(jobs), desc="clips", unit="clip", quiet=quiet or not batch)
    for k, (name, path) in enumerate(jobs, 1):
        t1 = time.time()
        rec = record(trained.task, trained.policy, trained.mappers, name, seconds, action_noise(stochastic, trained.task.device),
                     quiet=quiet)
        clips_bar.update()
        if rec.num_frames == 0:
            msg = f"{name}: the robot terminated ({rec.termination}) on the first step, nothing to export"
            if not batch:
                raise click.ClickException(msg)
            clips_bar.write(f"[{k}/{len(jobs)}] {msg}")
            continue
        t2 = time.time()
        try:
            write_usd(rec, path, trained.task.env.robot.asset(), human_offset=human_offset, fmt=fmt,
                      relative_asset=not absolute_asset)
        except (OSError, ValueError) as exc:
            raise click.ClickException(f"cannot write {path}: {exc}") from None
        t3 = time.time()
        prefix = f"[{k}/{len(jobs)}] " if batch else ""
        clips_bar.write(f"{prefix}wrote {path} (+ {path.with_suffix('.npz').name}): {name}, {describe(rec)}; "
                        f"rollout {t2 - t1:.1f} s, USD {t3 - t2:.2f} s")
    clips_bar.close()
    if batch:
        click.echo(f"done: {count(len(jobs), 'clip')} in {time.time() - t0:.1f} s")
