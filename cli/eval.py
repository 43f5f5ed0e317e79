"""``crossloco eval``: ACR, DIV, RTR and the health of a trained policy's motion, on its training and held-out clips;
``--compare`` for tables over methods and seeds."""

from __future__ import annotations

from pathlib import Path

import click

from .options import (check_sources, compare_options, device_option, positive_float, positive_int, quiet_option,
                      robot_option, stochastic_option, training_motions_option)


@click.command(name="eval")
@click.argument("sources", nargs=-1, required=True, metavar="RUN_OR_CHECKPOINT...")
@click.option("--motions", default=None, metavar="PATH", help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips.")
@click.option("--episodes", type=positive_int, default=1, show_default=True,
              help="Episodes per clip: the first from the clip's start, the others from starts spread over the clip.")
@click.option("--seconds", type=positive_float, default=None, help="Cap each episode at this length (default: the run's episode length, 20 s).")
@device_option()
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder. Default: <run>/eval for a run folder, ./eval/<name> for a file, ./compare with --compare "
                   "(each one's own report in a sub-folder named after its method; seeds: <name>, <name>-2, ...).")
@compare_options("Evaluate (or read the eval folder of) every RUN_OR_CHECKPOINT and write one table (compare.md, "
                 "compare.json, compare.png), with the correct-rate stand-in and the common judge's ACR (one R2H / H2R "
                 "pair fitted on every method's training-clip rollouts, crossloco/evaluation/judge.py) beside each "
                 "method's own ACR when there are two methods or more.",
                 "the run's preset / folder")
@click.option("--baseline", default=None, metavar="NAME",
              help="With --compare: also set every other method against this one (a --name) episode by episode: the "
                   "mean difference of ACR and RTR over the matched episodes, its bootstrap interval over clips and "
                   "the share of episodes where the method is the higher.")
@click.option("--judge-steps", type=click.IntRange(min=0), default=None, metavar="N",
              help="With --compare: Adam steps of the common judge (default 1500; 0: no judge).")
@robot_option(policy=True)
@stochastic_option
@training_motions_option
@quiet_option
def eval_cmd(sources, motions, episodes, seconds, device, out, compare, names, baseline, judge_steps, robot,
             stochastic, training_motions, quiet):
    """Roll a trained policy out deterministically (with --stochastic: as in training) on every clip and write
    metrics.json, metrics.md and per_clip.csv: ACR (average correspondence reward, from the run's own
    mappers) and RTR (average root-tracking reward), both over the planned steps with the steps after a fall
    counting 0 (and over the played steps only), DIV (diversity of the robot motions, raw units), upright rate,
    completion, mean torque ‖τ‖ (the norm over the joints) and joint-limit violations per second; over all clips and per split (the clips the
    policy trained on, and the held-out ones). Definitions: crossloco/evaluation/evaluate.py. falls.csv (one row
    per fallen episode, the header alone when none fell) says why each episode fell: the cause and the colliders on
    the ground, the base's height, tilt and distance from s̄_root, torques and joint limits over the last second, and
    the human's speed, turn rate and pelvis height then, against what the training clips cover
    (crossloco/evaluation/falls.py).

    Each RUN_OR_CHECKPOINT is a run folder, a checkpoint or a policy file (data/checkpoints/crossloco_aliengo.pt and
    crossloco_go2.pt ship with the project); with --compare it may also be a folder written by an earlier
    `crossloco eval`, and several under one --name are the seeds of one method.

    \b
    Examples:
      crossloco eval runs/2026-12-16_14-25-01_crossloco_aliengo
      crossloco eval data/checkpoints/crossloco_aliengo.pt --episodes 3
      crossloco eval runs/2026-12-16_14-25-01_crossloco_aliengo runs/2026-12-16_15-30-12_task-only_aliengo --compare
    """
    from crossloco.evaluation import compare as C, report as R
    from crossloco.learn.checkpoint import CheckpointError

    check_sources(sources, compare, names)
    if baseline is not None and not compare:
        raise click.UsageError("--baseline needs --compare")
    if judge_steps is not None and not compare:
        raise click.UsageError("--judge-steps needs --compare")
    if baseline is not None and names and baseline not in names:  # before any evaluation
        raise click.BadParameter(f"'{baseline}' is none of the --name values ({', '.join(dict.fromkeys(names))})",
                                 param_hint="--baseline")
    evaluations, folders = [], set()
    for k, src in enumerate(sources):
        path = Path(src)
        if compare and (path / "metrics.json").is_file():
            try:
                ev = R.load_evaluation(path)
            except ValueError as exc:  # its metrics.json or poses.npz is damaged: the file named
                raise click.ClickException(f"{path}: cannot compare this evaluation: {exc}") from None
        else:
            try:
                # with --compare every source's own report goes into the table's folder, one sub-folder each
                own = Path(out or "compare") / _unique(_slug(names[k] if names else path.stem), folders) if compare else out
                ev, _ = _evaluate_one(path, motions, episodes, seconds, device, own, names[k] if names else None,
                                      stochastic, quiet, robot, training_motions)
            except (FileNotFoundError, CheckpointError, ValueError) as exc:
                raise click.ClickException(str(exc)) from None
        if names:
            ev.method = names[k]
        evaluations.append(ev)
        click.echo(R.summary_line(ev.summary()))
    if compare:
        rates, one = None, len({ev.method for ev in evaluations}) < 2
        if one:
            click.echo("correct rate: undefined with one method (its judge is trained on the other methods' rollouts)")
        missing = [src for src, ev in zip(sources, evaluations) if not ev.poses]
        notes = ()
        if missing and not one:  # the judges' pools would differ between methods: no partial rate
            notes = (f"Correct rate: left out, no poses.npz in {', '.join(missing)} (it needs every evaluation's poses).",)
            click.echo(notes[0])
        if not missing:
            if not one:
                click.echo("training one evaluator R2H mapper per method, on the other methods' rollouts, for the correct rate ...")
            rates = C.correct_rate(evaluations)  # NaN for one method: the table shows "–" and says why
        paired = []
        if baseline is not None:  # before any table is written: a refused baseline costs no file
            try:
                paired = C.paired_rows(evaluations, baseline)
            except ValueError as exc:
                raise click.BadParameter(str(exc), param_hint="--baseline") from None
        judged = None
        if not missing and not one and judge_steps != 0:
            from crossloco.evaluation.judge import JUDGE_STEPS, judge_scores

            click.echo("fitting the common judge on every method's training-clip rollouts (and one per method without "
                       "it, with three methods or more) ...")
            judged = judge_scores(evaluations, steps=JUDGE_STEPS if judge_steps is None else judge_steps)
        md, png = C.compare_table(evaluations, out or Path("compare"), rates, notes=notes, paired=paired, judged=judged)
        click.echo(md.read_text())
        click.echo(f"wrote {md}, {md.with_suffix('.json')} and {png}")


def _unique(name: str, taken: set) -> str:
    """``name``, or ``name-2``, ``name-3``, ... if taken (the seeds of one method each get their own folder)."""
    k, out = 1, name
    while out in taken:
        k += 1
        out = f"{name}-{k}"
    taken.add(out)
    return out


def _slug(name: str) -> str:
    """A folder name for a method name: "R2H-only (ours)" -> "R2H-only-ours"."""
    return "-".join("".join(c if c.isalnum() or c in "-_." else " " for c in name).split()) or "method"


def _evaluate_one(path: Path, motions, episodes, seconds, device, out, name, stochastic=False, quiet=False, robot=None,
                  training_motions=None):
    from crossloco.evaluation import evaluate as E, report as R
    from crossloco.learn.checkpoint import load_policy
    from crossloco.motion.clips import default_motions, find_clips

    load_policy(path, robot=robot)  # fail fast on a bad file or another robot's policy, before building anything
    clips = len(find_clips(motions or default_motions()))  # one env per clip and episode
    extra = {"env__episode_length_s": seconds} if seconds else {}
    from crossloco.core.progress import first_run_note, follow, progress
    from crossloco.core.words import count
    from crossloco.learn.trained import load_trained

    with first_run_note(quiet=quiet):
        trained = load_trained(path, num_envs=clips * episodes, device=device, motions=motions,
                               training_motions=training_motions, **extra)
    held = len(trained.task.motion.held_out_names)
    click.echo(f"evaluating {path}: {count(clips, 'clip')} ({held} held out of training) x {count(episodes, 'episode')} on {device}"
               f"{', actions sampled from the policy' if stochastic else ''}")
    if stochastic and not name:
        name = f"{trained.cfg.preset} (sampled actions)"  # a --compare table must tell the two modes apart
    with progress(None, desc="eval", unit="step", quiet=quiet) as bar:
        ev = E.evaluate(trained.task, trained.policy, trained.mappers, episodes, method=name, progress=follow(bar),
                        stochastic=stochastic, ranges=trained.motion_ranges)
    out = out or (path / "eval" if path.is_dir() else Path("eval") / path.stem)  # a run folder keeps its own
    summary = R.write_report(ev, out)
    click.echo(f"wrote {out}/metrics.json, metrics.md, per_clip.csv, poses.npz, falls.csv ({count(len(ev.falls), 'fall')})")
    return ev, summary
