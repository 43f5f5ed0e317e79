"""``crossloco train`` and ``crossloco plot``: train a policy with co-trained mappers, plot a run's curves."""

from __future__ import annotations

import shlex
import time
from pathlib import Path

import click

from crossloco.core.words import count

from .options import Interrupted, LazyChoice, check_device, device_option, quiet_option, robot_option

# Small enough that a new user sees it learn on a laptop CPU in minutes; the GPU default is the paper-sized run.
CPU_DEFAULTS = {"num_envs": 32, "iterations": 20, "save_interval": 10}
GPU_DEFAULTS = {"num_envs": 4096, "iterations": 1500, "save_interval": 50}


def _presets():
    from crossloco.config import PRESETS

    return PRESETS


def _parse_set(values: tuple[str, ...]) -> dict:
    from crossloco.config import parse_sets

    try:
        return parse_sets(values)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--set") from None


class _RunFolder(click.Path):
    """A run folder's path; an empty one is refused (it would train into the current directory)."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("an empty path names no folder; give the run folder (or leave --out out for runs/<date>_...)",
                      param, ctx)
        return super().convert(value, param, ctx)


@click.command()
@click.option("--preset", default="crossloco", show_default=True,
              type=LazyChoice(_presets),
              help="crossloco: the paper's method, with e_root observed, rewards x dt, a 1 m root-distance "
                   "termination and the cycle's gradient stopped at R2H as in the authors' code (docs/architecture.md); "
                   "crossloco-joint: the same with the cycle's gradient reaching both mappers; crossloco-paper: the "
                   "paper's text literally (235 inputs, unscaled rewards, no such termination, Eq. 8 in raw units); "
                   "task-only: no correspondence reward (w_cpd = 0); r2h-only: r_cpd without the cycle term; "
                   "deepmimic: the baseline, tracking an engineered retargeting (crossloco/robot/retarget.py); "
                   "crossloco-dr: crossloco with domain randomisation; crossloco-robust: the shipped policies' recipe, "
                   "crossloco-dr with mirrored and speed-scaled clips, pushes to 1.5 m/s every 2-5 s and a "
                   "200-iteration curriculum (data/checkpoints/README.md).")
@click.option("--motions", default=None, metavar="PATH",
              help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips (data/synthetic).")
@click.option("--skeleton-map", default=None, metavar="NAME|FILE.json", help="Skeleton map (default: detected).")
@click.option("--holdout-fraction", type=click.FloatRange(0.0, 1.0, max_open=True), default=None,
              help="Share of the clips never trained on, for `crossloco eval` to report apart; chosen by a hash of each "
                   "clip's name, so the same clips are held out in every run. Default 0.2 (at least one clip of two or more).")
@click.option("--holdout", "holdout", multiple=True, metavar="CLIP",
              help="Hold out this clip (its name: the file name without extension); repeat for several. Replaces the hash rule.")
@click.option("--num-envs", type=click.IntRange(min=1), default=None, help="Parallel envs. Default: 32 on the CPU, 4096 on CUDA.")
@click.option("--iterations", type=click.IntRange(min=1), default=None,
              help="Total PPO iterations (24 steps per env each). Default: 20 on the CPU, 1500 on CUDA.")
@robot_option()
@device_option()
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--out", type=_RunFolder(file_okay=False, path_type=Path), default=None,
              help="Run folder. Default: runs/<date>_<time>_<preset>_<robot>. A folder that holds an earlier run is "
                   "refused unless --resume or --overwrite; one that another run is writing is always refused.")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint.")
@click.option("--overwrite", is_flag=True,
              help="Delete the earlier run's files in --out (config.json, metrics.csv, checkpoints/, tensorboard/, "
                   "wandb/, previews/, training.png; only the files its run recorded writing, in "
                   "RUN/.crossloco-manifest.json: any other file there refuses it) and start a new run there.")
@click.option("--init-from", "init_from", default=None, metavar="CHECKPOINT",
              type=click.Path(exists=True, path_type=Path),
              help="Start a new run (iteration 0, fresh optimisers and learning rate) from the policy, critic (if the "
                   "file has one) and mappers of another run's checkpoint, run folder or policy file, normalisers "
                   "included: fine-tuning, new clips, or another robot with the same observation and action sizes. "
                   "Unlike --resume, this run's own config (preset, --set, --robot) applies.")
@click.option("--keep-last", "keep_last", type=click.IntRange(min=1), default=None, metavar="N",
              help="Keep only the N newest checkpoints/ckpt_*.pt (each a full training checkpoint), besides last.pt, "
                   "which --resume reads. Default: keep all. Give it again with --resume.")
@click.option("--preview-interval", "preview_interval", type=click.IntRange(min=1), default=None, metavar="N",
              help="Every N iterations, write the player page (as `crossloco view` shows it; mean action, up to 10 s) "
                   "of the current policy on the first training clip and the first held-out clip to "
                   "RUN/previews/it<iteration>_<clip>.html. Training is unchanged by it. Default: none.")
@click.option("--logger", type=click.Choice(["tensorboard", "wandb"]), default="tensorboard", show_default=True,
              help="metrics.csv and TensorBoard events are always written; wandb logs to Weights & Biases too "
                   "(pip install -e '.[wandb]'; project $WANDB_PROJECT, default crossloco; WANDB_MODE=offline keeps "
                   "it on this machine).")
@click.option("--save-interval", type=click.IntRange(min=1), default=None,
              help="Checkpoint every K iterations (and at the end). Default: 10 on the CPU, 50 on CUDA.")
@click.option("--gpus", type=click.IntRange(min=1), default=1, show_default=True,
              help="Data-parallel processes, one per GPU (cuda:0 .. cuda:N-1; NCCL), each with num-envs / N envs. "
                   "With --device cpu: N CPU processes over gloo (for testing).")
@click.option("--max-minutes", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Stop (with a checkpoint) after the first iteration that ends past this many minutes from the "
                   "command's start (loading the clips and building the envs included).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override any config field, e.g. --set ppo.entropy_coef=0.005 --set env.reward.w_root=2 "
                   "(see crossloco/config.py). With --resume: change that field of the checkpoint's config.")
@click.option("--config", "config", type=click.Path(path_type=Path), default=None, metavar="FILE.toml|config.json",
              help="Config values from a file: TOML with the keys of --set in tables ([ppo] learning_rate = 3e-4), "
                   "or a run's config.json, which reproduces that run. Options and --set apply on top; an option "
                   "and a --set that disagree are refused.")
@quiet_option
def train(preset, motions, skeleton_map, holdout_fraction, holdout, num_envs, iterations, robot, device, seed, out,
          resume, overwrite, init_from, keep_last, preview_interval, logger, save_interval, gpus, max_minutes, sets, config,
          quiet):
    """Train a CrossLoco policy: PPO on the robot (--robot, default the Aliengo) with co-trained R2H/H2R mappers
    (Algorithm 1). With --resume, --robot is only checked against the run's.

    Writes to the run folder: config.json, metrics.csv, TensorBoard events (tensorboard/), checkpoints
    (checkpoints/ckpt_<it>.pt and last.pt, atomic) and training.png at the end, each recorded in
    .crossloco-manifest.json (all that --overwrite removes). A killed run continues
    with --resume and repeats exactly what an uninterrupted run would have done. One run at a time writes a
    folder: it holds RUN/run.lock while it runs.
    """
    # the clock starts here, so that a caller's time limit also covers the setup (envs, compilation)
    deadline = time.monotonic() + max_minutes * 60 if max_minutes else None
    from crossloco.core.io import WriteError
    from crossloco.learn.run_folder import RunFolderError, RunLock

    if resume and (overwrite or init_from):
        raise click.UsageError(f"--resume continues the run in --out; it cannot be combined with "
                               f"{'--overwrite' if overwrite else '--init-from'}")
    if resume and config is not None:
        raise click.UsageError("--config starts a new run; with --resume, change a field with --set")
    if out is None and resume:
        raise click.BadParameter("--resume needs the run folder", param_hint="--out")
    if resume and not out.is_dir():
        raise click.ClickException(f"{out}: no such run folder, no checkpoint to resume from")
    if logger == "wandb":
        from crossloco.learn.logger import LoggerUnavailable, wandb_module

        try:
            wandb_module()
        except LoggerUnavailable as exc:
            raise click.ClickException(str(exc)) from None
    args = dict(preset=preset, motions=motions, skeleton_map=skeleton_map, holdout_fraction=holdout_fraction,
                holdout=holdout, num_envs=num_envs, iterations=iterations, robot=robot, device=device, seed=seed,
                resume=resume, overwrite=overwrite, init_from=init_from, keep_last=keep_last,
                preview_interval=preview_interval, logger=logger,
                save_interval=save_interval, gpus=gpus, deadline=deadline, sets=sets, config=config, quiet=quiet)
    cfg = None if resume else _new_config(**args)
    if out is None:
        from crossloco.learn.run_folder import default_run_dir

        out = default_run_dir(cfg.preset, cfg.env.robot)
    try:
        with RunLock(out):  # held until the run ends: a second run into this folder is refused, not interleaved
            _train(cfg, out, **args)
    except (RunFolderError, WriteError) as exc:  # another run's folder, a file in the way, a full disk: one line
        raise click.ClickException(str(exc)) from None


def _new_config(preset, motions, skeleton_map, holdout_fraction, holdout, num_envs, iterations, robot, device, seed,
                save_interval, sets, config, **_):
    """A new run's config, resolved (the clip split included) before the run folder is touched."""
    from crossloco.learn import runner as R

    from click.core import ParameterSource

    from crossloco.config import read_config_file, run_overrides

    try:  # every source of a value checked in one place (crossloco.config), before any folder is made
        flags = {"preset": ("--preset", preset), "seed": ("--seed", seed), "env__device": ("--device", device),
                 "env__num_envs": ("--num-envs", num_envs), "num_iterations": ("--iterations", iterations),
                 "save_interval": ("--save-interval", save_interval), "motion__motions": ("--motions", motions),
                 "motion__skeleton_map": ("--skeleton-map", skeleton_map), "env__robot": ("--robot", robot),
                 "motion__holdout_fraction": ("--holdout-fraction", holdout_fraction),
                 "motion__holdout_clips": ("--holdout", tuple(holdout) or None)}
        ctx = click.get_current_context()
        given = {k: (f, v) for k, (f, v) in flags.items() if v is not None
                 and ctx.get_parameter_source(f.lstrip("-").replace("-", "_")) != ParameterSource.DEFAULT}
        overrides = run_overrides(given, _parse_set(sets), read_config_file(config) if config else {})
        if overrides.get("env__device", device) != device:  # from --set or --config: checked like --device
            check_device(overrides["env__device"], param_hint="env.device")
        defaults = GPU_DEFAULTS if str(overrides.get("env__device", device)).startswith("cuda") else CPU_DEFAULTS
        overrides = {"seed": seed, "env__device": device, "env__num_envs": defaults["num_envs"],
                     "num_iterations": defaults["iterations"], "save_interval": defaults["save_interval"], **overrides}
        cfg = R.make_config(overrides.pop("preset", preset), **overrides)
    except (TypeError, ValueError) as exc:
        raise click.ClickException(f"bad configuration: {exc}") from None
    try:  # one config, resolved before anything is built (the clip split included); the run only reads it
        cfg = R.resolve_config(cfg)
        _check_clips(cfg.motion)
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    return cfg


def _check_clips(motion) -> None:
    """Load (and cache) every clip of the run's motion set before its folder is made: a clip that cannot be used
    is refused, naming its file, and leaves no folder behind. The run then reads the clips from the cache."""
    from crossloco.motion.clips import clip_names, default_motions, find_clips, load_clips

    where = motion.motions or default_motions()
    files = find_clips(where)
    load_clips(files, motion.skeleton_map, motion.rate_hz, motion.cache_dir, names=clip_names(where, files))


def _train(cfg, out, robot, device, iterations, resume, overwrite, init_from, keep_last, preview_interval, logger,
           save_interval, gpus, deadline, sets, quiet, **_):
    """The run in ``out``, whose lock the caller holds: ``cfg`` for a new run, None to resume."""
    from crossloco.config import changed_keys, override
    from crossloco.learn import runner as R
    from crossloco.learn.cuda_graph import GraphCaptureError
    from crossloco.learn.run_folder import check_clearable, clear_run, earlier_run_files

    init, earlier = None, []
    if resume:
        from crossloco.learn.checkpoint import load_latest

        try:
            ckpt, state, problems = load_latest(out)
        except FileNotFoundError as exc:
            raise click.ClickException(f"{exc}; start it anew with --overwrite") from None
        except R.CheckpointError as exc:
            raise click.ClickException(str(exc)) from None
        for problem in problems:  # a damaged last.pt: say so, and continue from the newest intact checkpoint
            click.echo(f"skipped a damaged checkpoint: {problem}")
        if problems:
            click.echo(f"resuming from {ckpt}")
        cfg = R.config_from_checkpoint(state)
        from crossloco.robot.embodiment import RobotMismatch, check_robot

        try:
            check_robot(out, cfg.env.robot, robot)
        except RobotMismatch as exc:
            raise click.ClickException(str(exc)) from None
        if iterations is not None:
            cfg = override(cfg, num_iterations=iterations)
        if sets:  # e.g. the precision or the update's speed settings; the next iterations then differ from an uninterrupted run
            try:
                before, cfg = cfg, override(cfg, **_parse_set(sets))
            except (TypeError, ValueError) as exc:
                raise click.ClickException(f"bad configuration: {exc}") from None
            changed = changed_keys(before, cfg)  # a --set that repeats the run's own value changes nothing
            if changed:
                click.echo(f"resuming with {', '.join(f'{k}={v!r}' for k, v in changed.items())} changed from the "
                           "checkpoint's config")
        if device != cfg.env.device:
            cfg = override(cfg, env__device=device)  # a run may move between machines; the state is device independent
        if state["iteration"] >= cfg.num_iterations:  # nothing to run: say how to extend it, before building anything
            click.echo(f"{out}: already at iteration {state['iteration']} of {cfg.num_iterations}; "
                       f"pass --iterations M (more than {state['iteration']}) to extend")
            click.echo(_next_steps(out, _a_clip(cfg)))
            return
        try:
            cfg = R.resolve_config(cfg)
        except (FileNotFoundError, ValueError) as exc:
            raise click.ClickException(str(exc)) from None
    else:
        earlier = earlier_run_files(out)
        if earlier and not overwrite:
            raise click.ClickException(f"{out} holds an earlier run ({', '.join(earlier)}); pass --resume to continue "
                                       "it, --overwrite to replace it, or choose another --out")
        if earlier:
            check_clearable(out)  # before anything is built: a file no run recorded writing refuses --overwrite
        if init_from is not None:
            from crossloco.learn.checkpoint import load

            try:
                init = (load(init_from), str(init_from))
            except (FileNotFoundError, R.CheckpointError) as exc:
                raise click.ClickException(str(exc)) from None

    def clear_earlier():  # only once nothing else can refuse the new run
        if earlier:
            clear_run(out)
            click.echo(f"--overwrite: removed the earlier run's {', '.join(earlier)} from {out}")
    click.echo(f"run folder {out}  preset {cfg.preset}  robot {Path(cfg.env.robot).stem}  {count(cfg.env.num_envs, 'env')} on {cfg.env.device}"
               f"{f' x {gpus} processes' if gpus > 1 else ''}  {count(cfg.num_iterations, 'iteration')} x {cfg.ppo.num_steps_per_env} steps")
    options = {"keep_last": keep_last, "logger": logger}
    if preview_interval is not None:
        from crossloco.export.previews import TrainingPreviews

        options["preview"] = (preview_interval, TrainingPreviews())
    if gpus > 1:
        clear_earlier()
        _train_parallel(cfg, out, resume, save_interval, deadline, gpus, init, options)
        return
    try:
        runner = R.Runner(cfg, out, log=click.echo)
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"motions: {count(runner.task.motion.num_clips, 'clip')} for training, {runner.task.motion.total_seconds / 60:.1f} min "
               f"({cfg.motion.motions or 'shipped synthetic set'}); {_held_out_line(runner)}")
    if resume:
        try:
            runner.resume(state)
        except ValueError as exc:  # a damaged metrics.csv, its file and line named
            raise click.ClickException(str(exc)) from None
        click.echo(f"resumed at iteration {runner.iteration}")
    elif init is not None:
        try:
            runner.init_from(*init)
        except R.CheckpointError as exc:
            raise click.ClickException(str(exc)) from None
        click.echo(f"initialised from {init_from} (iteration {init[0]['iteration']} of its run); this run starts at 0")
    clear_earlier()
    from crossloco.core.progress import progress

    bar = progress(cfg.num_iterations, desc="train", unit="it", quiet=quiet, initial=runner.iteration)
    try:
        runner.learn(cfg.num_iterations, save_interval or cfg.save_interval, R.seconds_left(deadline),
                     bar=bar, **options)
    except R.TrainingError as exc:
        raise click.ClickException(str(exc)) from None
    except GraphCaptureError as exc:  # nothing is lost: continue from the last checkpoint with graphs off
        raise click.ClickException(f"{exc}; continue with --resume --out {out} and that --set") from None
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted at iteration {runner.iteration}; continue with --resume --out {out}") from None
    finally:
        bar.close()
    from crossloco.learn.plots import plot_training

    png = plot_training(out)
    click.echo(f"done: {out / 'checkpoints' / 'last.pt'}, {png}")
    click.echo(_next_steps(out, _a_clip(cfg, runner.task.motion.held_out_names)))


def _a_clip(cfg, held_out=()) -> str:
    """A clip to show the run on: a held-out one if there is one (what the policy never trained on), else the first."""
    return next(iter(held_out), None) or next(iter(cfg.motion.train_clips), "walk")


def _next_steps(out: Path, clip: str) -> str:
    """What to do with a trained run, as lines to paste into a shell: evaluate it, watch it, open its curves."""
    run = shlex.quote(str(out))
    steps = [(f"crossloco eval {run}", f"ACR, DIV, RTR on the training and held-out clips, into {out / 'eval'}"),
             (f"crossloco view {run} --clip {shlex.quote(clip)}", "the policy on a clip, in the browser")]
    if (out / "tensorboard").is_dir():  # only where the events were written (tensorboardX installed)
        steps.append((f"tensorboard --logdir {shlex.quote(str(out / 'tensorboard'))}", "the training curves"))
    width = max(len(command) for command, _ in steps)
    return "next steps:\n" + "\n".join(f"  {command:<{width}}  # {what}" for command, what in steps)


def _held_out_line(runner) -> str:
    held = runner.task.motion.held_out_names
    return f"{len(held)} held out for evaluation: {', '.join(held)}" if held else "none held out"


@click.command()
@click.argument("runs", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path), metavar="RUN...")
@click.option("--out", type=click.Path(path_type=Path), default=None, help="PNG path. Default: RUN/training.png (one run).")
@click.option("--label", "labels", multiple=True, help="Legend name per run (default: the folder names).")
def plot(runs: tuple[Path, ...], out: Path | None, labels: tuple[str, ...]):
    """Plot training curves (reward, ACR, RTR, episode length, upright rate, mapper losses) from metrics.csv.
    Several runs share the panels, e.g. a method and its baselines:

    \b
    crossloco plot runs/2026-12-16_14-25-01_crossloco_aliengo runs/2026-12-16_15-30-12_task-only_aliengo --out cmp.png
    """
    from crossloco.learn.plots import plot_training

    if len(runs) > 1 and out is None:
        raise click.UsageError("several runs need --out")
    try:
        click.echo(f"wrote {plot_training(list(runs), out, list(labels) or None)}")
    except (FileNotFoundError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None


def _train_parallel(cfg, out, resume, save_interval, deadline, gpus, init, options):
    from crossloco.learn.launch import WorkerFailed, launch

    if cfg.env.num_envs % gpus:
        raise click.BadParameter(f"{cfg.env.num_envs} envs do not split evenly over {gpus} processes", param_hint="--num-envs")
    if cfg.env.device.startswith("cuda"):
        check_device(f"cuda:{gpus - 1}", param_hint="'--gpus'")
    try:  # this process holds the folder's lock for the run: the workers (rank 0 among them) do not take it again
        launch(cfg, out, gpus, resume, save_interval or cfg.save_interval, deadline, init, options)
    except WorkerFailed as exc:
        raise click.ClickException(f"a training process failed: {exc}") from None
    from crossloco.learn.plots import plot_training

    click.echo(f"done: {out / 'checkpoints' / 'last.pt'}, {plot_training(out)}")
    click.echo(_next_steps(out, _a_clip(cfg)))
