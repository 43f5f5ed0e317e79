"""``crossloco export usd`` (animated USD stages) and ``crossloco export video`` (side-by-side previews).

Both roll the trained policy out deterministically (mean action; ``--stochastic``: sampled as in training) in
one CPU env on a clip from its first frame (:func:`crossloco.export.rollout.record`), until the clip ends,
``--seconds`` pass or the robot falls.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import click

from .options import device_option, positive_float, positive_int, quiet_option, robot_option, stochastic_option

_POLICY = click.argument("policy_path", metavar="RUN_OR_CHECKPOINT", type=click.Path(path_type=Path))
_MOTIONS = click.option("--motions", type=click.Path(path_type=Path), default=None,
                        help="BVH or HumanML3D .npy file, folder or .txt list the clip comes from. Default: the shipped synthetic clips.")
_DEVICE = device_option(help="Warp/torch device of the rollout: cpu, cuda or cuda:N (checked before any work starts).")
_ROBOT = robot_option(policy=True)


def _clip_names(motions: Path | None) -> list[str]:
    """Clip names of a motion set without building the env (:func:`crossloco.motion.clips.clip_names`)."""
    from crossloco.motion.clips import clip_names, default_motions

    try:
        return clip_names(motions or default_motions())
    except FileNotFoundError as exc:
        raise click.ClickException(str(exc)) from None


def _check_clip(clip: str, names: list[str]) -> None:
    if clip not in names:
        raise click.ClickException(f"unknown clip {clip!r}; available: {', '.join(names)}")


def _export_jobs(clip: str | None, batch: bool, out: Path, names: list[str], suffixes: tuple[str, ...], batch_suffix: str,
                 check_file=None) -> list[tuple[str, Path]]:
    """The (clip, output path) pairs of an export, checked before any work: with ``batch`` every clip into the folder
    ``out`` (``<clip><batch_suffix>``); else ``clip`` into the file ``out`` (``check_file(out)`` raises on a bad
    name). ``suffixes``: the file endings that make ``out`` a file, not a folder."""
    if batch:
        if clip is not None:
            raise click.UsageError("--clip and --batch exclude each other")
        if out.suffix.lower() in suffixes:
            raise click.UsageError(f"with --batch, --out is a folder (got {out})")
        _check_writable(out, out)
        from crossloco.motion.clips import clip_file_stem

        return [(c, out / f"{clip_file_stem(c)}{batch_suffix}") for c in names]
    if clip is None:
        raise click.UsageError("give --clip NAME (or --batch for every clip)")
    _check_clip(clip, names)
    if check_file is not None:
        check_file(out)
    if out.is_dir():
        raise click.ClickException(f"cannot write {out}: it is a folder")
    _check_writable(out.parent if str(out.parent) else Path("."), out)
    return [(clip, out)]


def _check_writable(folder: Path, what: Path) -> None:
    """Fail now, before the rollout, when ``folder`` cannot take a new file (made if missing)."""
    for parent in (folder, *folder.parents):
        if parent.exists():
            if not parent.is_dir():
                raise click.ClickException(f"cannot write {what}: {parent} is not a folder")
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise click.ClickException(f"cannot write {what}: {reason} ({folder})") from None


def _trained(policy_path: Path, motions: Path | None, device: str, robot: str | None = None):
    from crossloco.learn.checkpoint import CheckpointError
    from crossloco.learn.trained import load_trained

    if not policy_path.exists():
        raise click.ClickException(f"{policy_path}: no such run folder, checkpoint or policy file")
    try:
        return load_trained(policy_path, num_envs=1, device=device, motions=motions, robot=robot)
    except (CheckpointError, FileNotFoundError, ValueError, KeyError, RuntimeError) as exc:
        msg = str(exc)  # most name the file already ("RUN was trained on go2, not aliengo")
        raise click.ClickException(msg if msg.startswith(str(policy_path)) else f"{policy_path}: {msg}") from None


def _built(policy_path: Path, motions: Path | None, device: str, quiet: bool, robot: str | None = None):
    """:func:`_trained`, with a note on the terminal while a first run compiles the env's Warp kernels."""
    from crossloco.core.progress import first_run_note

    with first_run_note(quiet=quiet):
        return _trained(policy_path, motions, device, robot)


def _rewards(rec) -> str:
    mean = rec.rewards.mean(axis=0) if rec.num_frames else [float("nan")] * 5
    return f"mean reward {mean[0]:.3f} (cpd {mean[1]:.3f} root {mean[2]:.3f})"


def _describe(rec) -> str:
    """A USD recording: one frame (time code) per policy step."""
    return f"{rec.num_frames} frames ({rec.duration:.2f} s), ended by {rec.termination}; {_rewards(rec)}"


@click.command()
@_POLICY
@click.option("--clip", default=None, help="Clip to play (its file name without .bvh). Required without --batch.")
@_MOTIONS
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
@_DEVICE
@_ROBOT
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
      crossloco export usd runs/walk --clip walk --out walk.usda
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
    jobs = _export_jobs(clip, batch, out, _clip_names(motions), (".usda", ".usdc", ".usd"), f".{batch_fmt}", checked_format)
    fmt = batch_fmt if batch else checked_format(out)

    from crossloco.core.progress import progress

    t0 = time.time()
    trained = _built(policy_path, motions, device, quiet, robot)
    if batch:
        click.echo(f"policy {policy_path}: {len(jobs)} clips -> {out}/ ({fmt}), env built in {time.time() - t0:.1f} s")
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
        clips_bar.write(f"{prefix}wrote {path} (+ {path.with_suffix('.npz').name}): {name}, {_describe(rec)}; "
                        f"rollout {t2 - t1:.1f} s, USD {t3 - t2:.2f} s")
    clips_bar.close()
    if batch:
        click.echo(f"done: {len(jobs)} clips in {time.time() - t0:.1f} s")


@click.command()
@_POLICY
@click.option("--clip", required=True, help="Clip to play (its file name without .bvh).")
@_MOTIONS
@click.option("--seconds", type=positive_float, default=6.0, show_default=True,
              help="Render at most this long [s] (less if the clip ends or the robot falls).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output .gif or .mp4 (mp4 needs ffmpeg).")
@click.option("--fps", "out_fps", type=positive_float, default=25.0, show_default=True,
              help="Frames per second of the video (at most the rollout's 50 Hz).")
@click.option("--panel-px", type=positive_int, default=400, show_default=True,
              help="Width and height of each panel [px], at least 64.")
@_DEVICE
@_ROBOT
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
    from crossloco.export.render import FORMATS, Skeleton, frame_indices, render
    from crossloco.export.rollout import record, robot_skeleton
    from crossloco.export.usd import set_default_mode
    from crossloco.learn.networks import action_noise

    if out.suffix.lower() not in FORMATS:
        raise click.BadParameter(f"{out}: use one of {', '.join(FORMATS)}", param_hint="--out")
    if panel_px < 64:
        raise click.BadParameter("must be at least 64", param_hint="--panel-px")
    names = _clip_names(motions)
    _check_clip(clip, names)
    if out.is_dir():
        raise click.ClickException(f"cannot write {out}: it is a folder")
    _check_writable(out.parent if str(out.parent) else Path("."), out)

    t0 = time.time()
    trained = _built(policy_path, motions, device, quiet, robot)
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
    click.echo(f"wrote {out} ({size / 1024:.0f} KiB, {frames} frames at {shown_fps:g} fps, {frames / shown_fps:.2f} s): "
               f"{clip}, {rec.num_frames} policy steps, ended by {rec.termination}; {_rewards(rec)}; "
               f"env {t1 - t0:.1f} s, rollout {t2 - t1:.1f} s, render {t3 - t2:.1f} s")
