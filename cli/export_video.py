"""``crossloco export video``: the human clip and the robot's rollout side by side, a headless GIF or MP4
(:mod:`crossloco.cli.rollouts`)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from . import rollouts
from crossloco.core.words import count

from .options import positive_float, positive_int, quiet_option, stochastic_option
from .rollouts import DEVICE, MOTIONS, POLICY, ROBOT, check_clip, check_writable, clip_names, rewards

@click.command()
@POLICY
@click.option("--clip", required=True, help="Clip to play (its file name without .bvh).")
@MOTIONS
@click.option("--seconds", type=positive_float, default=6.0, show_default=True,
              help="Render at most this long [s] (less if the clip ends or the robot falls).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output .gif or .mp4 (mp4 needs ffmpeg).")
@click.option("--fps", "out_fps", type=positive_float, default=25.0, show_default=True,
              help="Frames per second of the video (at most the rollout's 50 Hz).")
@click.option("--panel-px", type=positive_int, default=400, show_default=True,
              help="Width and height of each panel [px], at least 64.")
@DEVICE
@ROBOT
@stochastic_option
@quiet_option
def video(policy_path, clip, motions, seconds, out, out_fps, panel_px, device, robot, stochastic, quiet):
    """Render the human and the robot side by side (headless, GIF or MP4).

    Left: the human clip, anchored like the robot's reference (starts at the origin facing +x).
    Right: the robot as a stick figure of its body frames (trunk, hips, thighs, calves, feet).

    \b
    Example:
      crossloco export video data/checkpoints/crossloco_aliengo.pt --clip walk --seconds 4 --out walk.gif
    """
    from crossloco.export.render import Skeleton, check_format, frame_indices, render
    from crossloco.export.rollout import record, robot_skeleton
    from crossloco.export.usd import set_default_mode
    from crossloco.learn.networks import action_noise

    try:  # a wrong suffix, or .mp4 without ffmpeg, now rather than after the rollout
        check_format(out)
    except ValueError as exc:
        raise click.BadParameter(f"{out}: {exc}", param_hint="--out") from None
    except RuntimeError as exc:
        raise click.ClickException(f"{out}: {exc}") from None
    if panel_px < 64:
        raise click.BadParameter("must be at least 64", param_hint="--panel-px")
    names = clip_names(motions)
    check_clip(clip, names)
    if out.is_dir():
        raise click.ClickException(f"cannot write {out}: it is a folder")
    check_writable(out.parent if str(out.parent) else Path("."), out)

    t0 = time.time()
    trained = rollouts.built(policy_path, motions, device, quiet, robot)
    t1 = time.time()
    rec = record(trained.task, trained.policy, trained.mappers, clip, seconds, action_noise(stochastic, trained.task.device),
                 quiet=quiet)
    t2 = time.time()
    if rec.num_frames == 0:
        raise click.ClickException(f"{clip}: the robot terminated ({rec.termination}) on the first step, nothing to render")
    pos, parents, bnames = robot_skeleton(rec)
    feet = [k for k, n in enumerate(bnames) if n.endswith("_foot")]
    human = Skeleton(rec.human_pos, rec.human_parents, label="human", color="tab:blue", root=0,
                     markers=rec.human_markers)
    robot = Skeleton(pos, parents, label="robot (policy)", color="tab:orange", root=0, markers=feet,
                     line_width=3.5, joint_size=4.0)
    title = f"{rec.clip}: human reference | {trained.task.env.robot.description.title} policy"
    try:
        render([human, robot], out, fps=rec.fps, layout="side_by_side", title=title, out_fps=out_fps,
               size_px=(2 * panel_px, panel_px + 40), quiet=quiet)
    except (ValueError, RuntimeError, OSError) as exc:
        raise click.ClickException(f"cannot write {out}: {exc}") from None
    t3 = time.time()
    set_default_mode(out)
    size = os.path.getsize(out)
    # the video's own frames (render shows every fps/out_fps-th policy step), not the rollout's steps
    frames, shown_fps = len(frame_indices(rec.num_frames, rec.fps, out_fps)), min(out_fps, rec.fps)
    click.echo(f"wrote {out} ({size / 1024:.0f} KiB, {count(frames, 'frame')} at {shown_fps:g} fps, {frames / shown_fps:.2f} s): "
               f"{clip}, {count(rec.num_frames, 'policy step')}, ended by {rec.termination}; {rewards(rec)}; "
               f"env {t1 - t0:.1f} s, rollout {t2 - t1:.1f} s, render {t3 - t2:.1f} s")
