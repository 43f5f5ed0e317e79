"""What the commands that roll a trained policy out in one env share (``export usd``, ``export video``,
``export html``, ``view``): the policy argument and options, the checks of clip and output made before any work,
the trained policy built with a note while a first run compiles, and the one-line account of a Recording.

They roll the policy out deterministically (mean action; ``--stochastic``: sampled as in training) on a clip from
its first frame (:func:`crossloco.export.rollout.record`), until the clip ends, ``--seconds`` pass or the robot falls.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

from crossloco.core.words import count

from .options import device_option, robot_option

POLICY = click.argument("policy_path", metavar="RUN_OR_CHECKPOINT", type=click.Path(path_type=Path))
MOTIONS = click.option("--motions", type=click.Path(path_type=Path), default=None,
                        help="BVH or HumanML3D .npy file, folder or .txt list the clip comes from. Default: the shipped synthetic clips.")
DEVICE = device_option(help="Warp/torch device of the rollout: auto (CUDA where present, else the CPU), cpu, cuda or cuda:N; "
                            "checked before any work starts.")
ROBOT = robot_option(policy=True)


def clip_names(motions: Path | None) -> list[str]:
    """Clip names of a motion set without building the env (:func:`crossloco.motion.clips.clip_names`)."""
    from crossloco.motion.clips import clip_names as names_of, default_motions

    try:
        return names_of(motions or default_motions())
    except FileNotFoundError as exc:
        raise click.ClickException(str(exc)) from None


def check_clip(clip: str, names: list[str]) -> None:
    if clip not in names:
        raise click.ClickException(f"unknown clip {clip!r}; available: {', '.join(names)}")


def export_jobs(clip: str | None, batch: bool, out: Path, names: list[str], suffixes: tuple[str, ...], batch_suffix: str,
                 check_file=None) -> list[tuple[str, Path]]:
    """The (clip, output path) pairs of an export, checked before any work: with ``batch`` every clip into the folder
    ``out`` (``<clip><batch_suffix>``); else ``clip`` into the file ``out`` (``check_file(out)`` raises on a bad
    name). ``suffixes``: the file endings that make ``out`` a file, not a folder."""
    if batch:
        if clip is not None:
            raise click.UsageError("--clip and --batch exclude each other")
        if out.suffix.lower() in suffixes:
            raise click.UsageError(f"with --batch, --out is a folder (got {out})")
        check_writable(out, out)
        from crossloco.motion.clips import clip_file_stem

        return [(c, out / f"{clip_file_stem(c)}{batch_suffix}") for c in names]
    if clip is None:
        raise click.UsageError("give --clip NAME (or --batch for every clip)")
    check_clip(clip, names)
    if check_file is not None:
        check_file(out)
    if out.is_dir():
        raise click.ClickException(f"cannot write {out}: it is a folder")
    check_writable(out.parent if str(out.parent) else Path("."), out)
    return [(clip, out)]


def check_writable(folder: Path, what: Path) -> None:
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


def trained_policy(policy_path: Path, motions: Path | None, device: str, robot: str | None = None):
    from crossloco.learn.checkpoint import CheckpointError
    from crossloco.learn.trained import load_trained

    if not policy_path.exists():
        raise click.ClickException(f"{policy_path}: no such run folder, checkpoint or policy file")
    try:
        return load_trained(policy_path, num_envs=1, device=device, motions=motions, robot=robot)
    except (CheckpointError, FileNotFoundError, ValueError, KeyError, RuntimeError) as exc:
        msg = str(exc)  # most name the file already ("RUN was trained on go2, not aliengo")
        raise click.ClickException(msg if msg.startswith(str(policy_path)) else f"{policy_path}: {msg}") from None


def built(policy_path: Path, motions: Path | None, device: str, quiet: bool, robot: str | None = None):
    """:func:`trained_policy`, with a note on the terminal while a first run compiles the env's Warp kernels."""
    from crossloco.core.progress import first_run_note

    with first_run_note(quiet=quiet):
        return trained_policy(policy_path, motions, device, robot)


def rewards(rec) -> str:
    mean = rec.rewards.mean(axis=0) if rec.num_frames else [float("nan")] * 5
    return f"mean reward {mean[0]:.3f} (cpd {mean[1]:.3f} root {mean[2]:.3f})"


def describe(rec) -> str:
    """A USD recording: one frame (time code) per policy step."""
    return f"{count(rec.num_frames, 'frame')} ({rec.duration:.2f} s), ended by {rec.termination}; {rewards(rec)}"
