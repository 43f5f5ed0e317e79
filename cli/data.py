"""``crossloco data``: human motion clips: generate the shipped synthetic set, inspect and preview clips."""

from __future__ import annotations

from pathlib import Path

import click

from .options import non_negative_float, positive_float, quiet_option


@click.group()
def data():
    """Human motion data: generate, inspect and preview clips."""


@data.command()
@click.option("--out", type=click.Path(path_type=Path), default=Path("data/synthetic"), show_default=True,
              help="Output folder for <clip>.bvh and README.md; files are written atomically.")
@click.option("--set", "clip_set", type=click.Choice(["shipped", "spins"]), default="shipped", show_default=True,
              help="shipped: the clips of data/synthetic (walk, run, turn_left, turn_right, side_step, sway, crouch, "
                   "walk_back); spins: spin_left, spin_right, zigzag and pirouette, turns at 220-400 deg/s "
                   "(the rates the falls came at) to add to a training set (give them their own --out).")
@click.option("--clip", "clips", multiple=True, metavar="NAME", help="Only this clip of the set (repeatable). Default: all.")
def synth(out: Path, clip_set: str, clips: tuple[str, ...]):
    """Write the synthetic BVH clips made by the parametric gait model in crossloco/motion/synth_gait.py
    (not motion capture): Y-up, centimetres, 30 fps, deterministic byte for byte."""
    from crossloco.motion import synth as model
    from crossloco.motion.synth_gait import FPS

    known = model.SETS[clip_set]
    unknown = [c for c in clips if c not in known]
    if unknown:
        raise click.BadParameter(f"unknown clip(s) {', '.join(unknown)} in the {clip_set} set; choose from "
                                 f"{', '.join(known)}", param_hint="--clip")
    if clip_set != "shipped" and out.resolve() == Path("data/synthetic").resolve():
        raise click.BadParameter(f"give the {clip_set} set its own folder: data/synthetic holds the shipped set",
                                 param_hint="--out")
    try:
        paths = model.write_all(out, list(clips) or None, clip_set)
    except OSError as exc:
        raise click.ClickException(str(exc)) from None
    for p in paths:
        spec = known[p.stem]
        frames = int(round(spec.duration * FPS))
        click.echo(f"{p}  {frames} frames  {frames / FPS:.2f} s")


_SKELETON_MAP = click.option(
    "--skeleton-map", default=None, metavar="NAME|FILE.json",
    help="Skeleton map: a built-in name (lafan1, bandai-namco, cmu-motionbuilder, cmu-3dsmax, cmu-daz, "
         "crossloco-synthetic) or a JSON file. Default: detected from the joint names.")


@data.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@_SKELETON_MAP
def inspect(paths: tuple[Path, ...], skeleton_map: str | None):
    """Clips, frames, fps, duration, detected skeleton and problems found, for BVH files, folders of them
    or .txt lists. Exits non-zero if any clip cannot be used."""
    import numpy as np

    from crossloco.core.words import count
    from crossloco.motion.clips import find_clips

    from crossloco.motion.clips import clip_names
    from crossloco.motion.human import physical_problems

    files, labels = [], []
    for p in paths:
        try:
            found = find_clips(p)
        except (FileNotFoundError, ValueError) as exc:  # a missing path, an unreadable .txt list
            raise click.ClickException(str(exc)) from None
        files += found
        labels += [n + f.suffix if not n.endswith(f.suffix) else n for n, f in zip(clip_names(p, found), found)]
    click.echo(f"{'clip':40s} {'frames':>7s} {'fps':>5s} {'seconds':>8s}  {'skeleton':19s} {'hip m':>5s}  problems")
    bad = 0
    total = 0.0
    for f, label in zip(files, labels):
        try:
            clip, frames, fps, skeleton, dropped_first = _inspect_one(f, skeleton_map)
        except (ValueError, OSError) as exc:  # BVHError, SkeletonError, HumanML3D shape errors: one line naming the file
            bad += 1
            click.echo(f"{label[:40]:40s} {'-':>7s} {'-':>5s} {'-':>8s}  {'-':19s} {'-':>5s}  {exc}")
            continue
        unusable = physical_problems(clip)  # what training refuses
        if unusable:
            bad += 1
        problems = [f"unusable: {'; '.join(unusable)}"] if unusable else []
        if clip.duration < 1.0:
            problems.append("shorter than 1 s (episodes start anywhere in it)")
        if not np.isfinite(clip.frame_table()).all():
            problems.append("non-finite features")
        feet = clip.canonical[:, [11, 14], 2].min(axis=1)
        if np.percentile(feet, 5) < -0.05:
            problems.append(f"feet below the ground ({np.percentile(feet, 5):.2f} m)")
        if not 0.5 < clip.standing_hip_height < 1.5:
            problems.append(f"hip height {clip.standing_hip_height:.2f} m: wrong scale in the skeleton map?")
        if dropped_first:
            problems.append("frame 0 is a reference pose (dropped)")
        total += 0.0 if unusable else clip.duration
        seconds = (frames - 1) / fps
        click.echo(f"{label[:40]:40s} {frames:7d} {fps:5.0f} {seconds:8.1f}  {skeleton:19s} "
                   f"{clip.standing_hip_height:5.2f}  {'; '.join(problems) or '-'}")
    click.echo(f"{count(len(files) - bad, 'usable clip')}, {total / 60:.1f} min of motion" + (f"; {bad} unusable" if bad else ""))
    if bad:
        raise SystemExit(1)


def _inspect_one(f: Path, skeleton_map):
    """``(clip, source frames, source fps, skeleton name, frame 0 dropped)`` of a BVH or HumanML3D file."""
    if f.suffix.lower() == ".npy":  # HumanML3D joint positions (text-to-motion output)
        import numpy as np

        from crossloco.motion.humanml3d import HUMANML3D_FPS, SKELETON_NAME, load_humanml3d

        clip = load_humanml3d(f)
        return clip, int(np.load(f, allow_pickle=False).reshape(-1, 66).shape[0]), HUMANML3D_FPS, SKELETON_NAME, False
    from crossloco.motion.bvh import load_bvh
    from crossloco.motion.human import clip_from_motion
    from crossloco.motion.skeleton import resolve

    motion = load_bvh(f)
    smap = resolve(motion, skeleton_map)
    return clip_from_motion(motion, smap), motion.num_frames, motion.fps, smap.name, smap.drop_first_frame


@data.command()
@click.argument("clip", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output .gif or .mp4 (mp4 needs ffmpeg). Default: <clip>.gif in the current folder.")
@click.option("--seconds", type=positive_float, default=6.0, show_default=True, help="How much of the clip to render [s].")
@click.option("--start", type=non_negative_float, default=0.0, show_default=True, help="Start time in the clip [s].")
@click.option("--fps", "out_fps", type=positive_float, default=25.0, show_default=True, help="Frames per second of the preview.")
@_SKELETON_MAP
@quiet_option
def preview(clip: Path, out: Path | None, seconds: float, start: float, out_fps: float, skeleton_map: str | None,
            quiet: bool):
    """Render a clip's human skeleton (headless) so you can see what the robot will be asked to do.
    CLIP is a BVH file or a HumanML3D .npy."""
    from crossloco.export.render import Skeleton, render
    from crossloco.motion.clips import load_motion_file
    from crossloco.motion.skeleton import CANONICAL

    try:
        c = load_motion_file(clip, skeleton_map)
    except (ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    first = int(round(start * c.rate_hz))
    if not 0 <= first < c.num_frames - 1:
        raise click.BadParameter(f"start {start} s is outside the clip ({c.duration:.1f} s)", param_hint="--start")
    out = out or Path(f"{c.name}.gif")
    frames = slice(first, min(c.num_frames, first + int(round(seconds * c.rate_hz)) + 1))
    feet_hands = [int(c.canonical_index[CANONICAL.index(k)]) for k in ("left_foot", "right_foot", "left_hand", "right_hand")]
    skel = Skeleton(c.positions[frames], c.parents, label=f"{c.name} ({c.skeleton})", root=0, markers=feet_hands)
    try:
        path = render([skel], out, c.rate_hz, title=f"{c.name}: human reference", out_fps=out_fps, quiet=quiet)
    except (ValueError, RuntimeError, OSError) as exc:
        raise click.ClickException(f"{out}: {exc}") from None
    click.echo(f"wrote {path} ({(frames.stop - frames.start - 1) / c.rate_hz:.1f} s of {c.name})")

