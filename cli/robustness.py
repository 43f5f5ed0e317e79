"""``crossloco robustness``: a trained policy under fixed perturbations (pushes, friction, latency, payload), one
evaluation per condition, and a table of upright rate, completion, RTR and ACR per split against the nominal run."""

from __future__ import annotations

from pathlib import Path

import click

from crossloco.evaluation.robustness import CONDITIONS, SIM2SIM, describe, idle_reason, is_push

from .options import (check_sources, compare_options, device_option, positive_float, positive_int, quiet_option,
                      robot_option, training_motions_option)


@click.command(name="robustness")
@click.argument("sources", nargs=-1, required=True, metavar="RUN_OR_CHECKPOINT...")
@click.option("--motions", default=None, metavar="PATH", help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips.")
@click.option("--episodes", type=positive_int, default=1, show_default=True, help="Episodes per clip (as in `crossloco eval`).")
@click.option("--seconds", type=positive_float, default=None, help="Cap each episode at this length (default: the run's episode length, 20 s).")
@click.option("--condition", "conditions", multiple=True, type=click.Choice(CONDITIONS),
              help="A perturbation to run (repeatable). Default: all of them. The nominal run always comes first.")
@click.option("--push-interval", type=positive_float, default=2.0, show_default=True,
              help="Seconds between pushes in the push conditions (the first one interval after each start).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the push directions.")
@click.option("--push-draws", type=positive_int, default=1, show_default=True,
              help="Play each push condition this many times, with the push directions of seeds --seed, --seed+1, ... "
                   "on the same clips and starts (one folder each); its row pools them. With 24 episodes one fall "
                   "moves a push row by 4 points.")
@device_option()
@click.option("--sim2sim/--no-sim2sim", "sim2sim", default=None,
              help="Also play the nominal episodes in C MuJoCo (`crossloco sim2sim`, the same clips and starts) into "
                   "OUT/sim2sim, a row of the table. Default: when mujoco and onnxruntime are installed.")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder. Default: <run>/robustness for a run folder, ./robustness/<name> for a file, "
                   "./robustness_compare with --compare (each policy's own tables in a sub-folder).")
@compare_options("Several policies side by side: run (or read the folder of an earlier run of) every RUN_OR_CHECKPOINT "
                 "and write robustness_compare.md and .json, held-out and training clips, means over seeds with 95% "
                 "intervals.", "its folder or file name")
@robot_option(policy=True)
@training_motions_option
@quiet_option
def robustness(sources, motions, episodes, seconds, conditions, push_interval, seed, push_draws, device, sim2sim, out,
               compare, names, robot, training_motions, quiet):
    """Evaluate a trained policy once per condition, the nominal one and fixed perturbations: pushes of 0.5 and
    1.0 m/s in a random planar direction every --push-interval seconds, ground friction 0.4 and 1.2, PD targets
    10 and 20 ms late, the trunk 3 kg heavier and lighter (crossloco/sim/randomization.py, PERTURBATIONS). Every
    condition gets its own `crossloco eval` report in a sub-folder; robustness.md and robustness.json hold the
    table: upright rate, completion, RTR and ACR per split (the clips the policy trained on, and the held-out ones),
    and in the push rows the upright rate over the episodes a push reached (an episode that ends before the first
    push, e.g. a clip shorter than --push-interval, gets none; per_clip.csv counts each episode's pushes).

    With --compare, every RUN_OR_CHECKPOINT is a policy (run as above, into a sub-folder of --out) or a folder an
    earlier `crossloco robustness` wrote; robustness_compare.md puts them side by side, those under one --name as the
    seeds of one method (mean ± 95% t interval over seeds). A folder's `sim2sim/` report (--sim2sim, or `crossloco
    sim2sim POLICY --episodes N --out FOLDER/sim2sim`) is the row for C MuJoCo.

    \b
    Examples:
      crossloco robustness data/checkpoints/crossloco_aliengo.pt --episodes 4
      crossloco robustness data/checkpoints/crossloco_aliengo.pt --episodes 4 --push-draws 3
      crossloco robustness --compare a_s1/ a_s2/ b_s1/ b_s2/ --name A --name A --name B --name B
    """
    check_sources(sources, compare, names)
    if names and not compare:
        raise click.UsageError("--name goes with --compare")
    if compare:
        from crossloco.evaluation.robustness import compare_rows, load_report, write_compare

        out = out or Path("robustness_compare")
        entries = []
        for k, src in enumerate(sources):
            path, name = Path(src), names[k] if names else Path(src).stem
            if not (path / "robustness.json").is_file():
                own = out / f"{k + 1:02d}_{path.stem}"
                _run_one(path, motions, episodes, seconds, conditions, push_interval, seed, push_draws, device, sim2sim,
                         own, robot, training_motions, quiet)
                path = own
            try:
                entries.append((name, load_report(path)))
            except ValueError as exc:
                raise click.ClickException(str(exc)) from None
        click.echo(write_compare(compare_rows(entries), out))
        click.echo(f"wrote {out}/robustness_compare.md and robustness_compare.json")
        return
    _run_one(Path(sources[0]), motions, episodes, seconds, conditions, push_interval, seed, push_draws, device, sim2sim,
             out, robot, training_motions, quiet)


def _run_one(path: Path, motions, episodes, seconds, conditions, push_interval, seed, push_draws, device, sim2sim, out,
             robot, training_motions, quiet) -> None:
    """One policy under every condition: one eval folder per condition (per push-direction seed under
    ``out``/<condition>/seed-S for a push condition when ``push_draws`` > 1, the row pooling them), robustness.md and
    robustness.json in ``out``, and with ``sim2sim`` (None: if its packages are installed) the nominal episodes in C
    MuJoCo in ``out``/sim2sim."""
    from crossloco.core.progress import first_run_note, follow, progress
    from crossloco.evaluation.report import summary_line
    from crossloco.evaluation.robustness import load_condition, pool_draws, run_condition, write_table
    from crossloco.learn.checkpoint import CheckpointError, load_policy
    from crossloco.motion.clips import default_motions, find_clips

    names = ["nominal", *dict.fromkeys(conditions or CONDITIONS)]
    try:
        cfg, _, _ = load_policy(path, robot=robot)  # fail fast on a bad file or another robot's policy, before building anything
        clips = len(find_clips(motions or default_motions()))
    except (FileNotFoundError, CheckpointError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    idle = [why for why in (idle_reason(n, push_interval, seconds or cfg.env.episode_length_s) for n in names) if why]
    if idle:  # its row would read as a policy unmoved by the perturbation
        raise click.UsageError(f"{idle[0]}; give a --push-interval shorter than the episode, a longer --seconds, "
                               "or --condition without the push conditions")
    out = out or (path / "robustness" if path.is_dir() else Path("robustness") / path.stem)
    sim2sim = _sim2sim_available(sim2sim)

    def play(name: str, draw_seed: int, folder: Path) -> dict:
        try:
            with first_run_note(quiet=quiet):
                trained = load_condition(path, name, clips, motions, episodes, seconds, push_interval, draw_seed, device,
                                         training_motions)
        except (FileNotFoundError, CheckpointError, ValueError) as exc:
            raise click.ClickException(str(exc)) from None
        with progress(None, desc=name, unit="step", quiet=quiet) as bar:
            row, summary = run_condition(trained, name, folder, episodes, push_interval, progress=follow(bar))
        click.echo("  " + summary_line(summary).replace("\n", "\n  "))
        return row

    rows = []
    for k, name in enumerate(names, 1):
        click.echo(f"[{k}/{len(names)}] {name}: {describe(name, push_interval)}")
        if is_push(name) and push_draws > 1:
            seeds = range(seed, seed + push_draws)
            for d, s in enumerate(seeds, 1):
                click.echo(f"  draw {d}/{push_draws}: push directions from seed {s}")
                play(name, s, out / name / f"seed-{s}")
            rows.append(pool_draws(name, out / name, seeds, push_interval))
        else:
            rows.append(play(name, seed, out / name))
    if sim2sim:
        _run_sim2sim(path, motions, episodes, seconds, out / SIM2SIM, robot, quiet)
    elif (out / SIM2SIM / "metrics.json").is_file():
        click.echo(f"note: the table keeps the C MuJoCo row of the report already in {out / SIM2SIM}")
    report = {"policy": str(path), "motions": str(motions or "synthetic"), "episodes": episodes, "seconds": seconds,
              "push_interval_s": push_interval, "seed": seed, "push_draws": push_draws, "device": device,
              "conditions": rows}
    click.echo(write_table(report, out))
    click.echo(f"wrote {out}/robustness.md, robustness.json and one eval folder per condition"
               f"{' (sim2sim/: C MuJoCo)' if sim2sim else ''}")


def _sim2sim_available(wanted: bool | None) -> bool:
    """Whether to play the C MuJoCo row: as asked, or (``wanted`` None) when its packages are installed."""
    if wanted is False:
        return False
    from crossloco.export.sim2sim import SIM2SIM_INSTALL, missing_packages

    missing = missing_packages()
    if missing and wanted:
        raise click.ClickException(f"--sim2sim needs {' and '.join(missing)}: {SIM2SIM_INSTALL}")
    if missing:
        click.echo(f"note: no C MuJoCo row ({' and '.join(missing)} not installed: {SIM2SIM_INSTALL})")
    return not missing


def _run_sim2sim(path: Path, motions, episodes, seconds, out: Path, robot, quiet) -> None:
    """The nominal episodes (the same clips and starts) in C MuJoCo, `crossloco sim2sim`'s report in ``out``."""
    from crossloco.evaluation.report import summary_line

    from .sim2sim import play_in_mujoco

    click.echo("[sim2sim] the nominal episodes in C MuJoCo (`crossloco sim2sim`)")
    summary, _ = play_in_mujoco(path, out, motions, episodes, seconds, robot, quiet)
    click.echo("  " + summary_line(summary).replace("\n", "\n  "))
