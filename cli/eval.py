"""``crossloco eval``: ACR, DIV, RTR and the health of a trained policy's motion; ``--compare`` for tables."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .options import stochastic_option


@click.command(name="eval")
@click.argument("sources", nargs=-1, required=True, metavar="RUN_OR_CHECKPOINT...")
@click.option("--motions", default=None, metavar="PATH", help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips.")
@click.option("--episodes", type=int, default=1, show_default=True,
              help="Episodes per clip: the first from the clip's start, the others from starts spread over the clip.")
@click.option("--seconds", type=float, default=None, help="Cap each episode at this length (default: the run's episode length, 20 s).")
@click.option("--device", default="cpu", show_default=True, help="cpu or cuda:0.")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder. Default: <run>/eval for a run folder, ./eval/<name> for a file, ./compare with --compare "
                   "(each method's own report in a sub-folder named after it).")
@click.option("--compare", is_flag=True,
              help="Evaluate (or read the eval folder of) every source and write one table (compare.md, compare.png).")
@click.option("--name", "names", multiple=True, help="Method name per source for the table (default: the run's preset / folder).")
@stochastic_option
def eval_cmd(sources, motions, episodes, seconds, device, out, compare, names, stochastic):
    """Roll a trained policy out deterministically (with --stochastic: as in training) on every clip and write
    metrics.json, metrics.md and per_clip.csv: ACR (average correspondence reward, from the run's own
    mappers), DIV (diversity of the robot motions), RTR (average root-tracking reward), upright rate,
    completion, mean torque and joint-limit violations per second. Definitions: crossloco/evaluate.py.

    SOURCES are run folders, checkpoints or policy files (data/checkpoints/crossloco_synthetic.pt ships with
    the project); with --compare they may also be folders written by an earlier `crossloco eval`.
    """
    from crossloco import evaluate as E
    from crossloco.checkpoint import CheckpointError

    if len(sources) > 1 and not compare:
        raise click.UsageError("several sources need --compare")
    if names and len(names) != len(sources):
        raise click.BadParameter(f"{len(names)} names for {len(sources)} sources", param_hint="--name")
    summaries, evaluations = [], []
    for k, src in enumerate(sources):
        path = Path(src)
        if compare and (path / "metrics.json").is_file():
            ev = E.load_evaluation(path)
            summary = json.loads((path / "metrics.json").read_text())["summary"]
        else:
            try:
                # with --compare every method's own report goes into the table's folder, one sub-folder each
                own = Path(out or "compare") / _slug(names[k] if names else path.stem) if compare else out
                ev, summary = _evaluate_one(path, motions, episodes, seconds, device, own, names[k] if names else None,
                                            stochastic)
            except (FileNotFoundError, CheckpointError, ValueError) as exc:
                raise click.ClickException(str(exc)) from None
        if names:
            ev.method = names[k]
        evaluations.append(ev)
        if names:
            summary["method"] = names[k]
        summaries.append(summary)
        click.echo(f"{summary['method']}: ACR {summary['ACR']:.3f}  DIV {summary['DIV']:.2f} ± {summary['DIV_std']:.2f}  "
                   f"RTR {summary['RTR']:.3f}  upright {summary['upright']:.0%}  completion {summary['completion']:.0%}"
                   + (f"  locomotion distance {loco:.0%}" if (loco := summary.get("speed_ratio_locomotion")) is not None else ""))
    if compare:
        if all(ev.poses for ev in evaluations):
            click.echo("training the evaluator R2H mapper for the correct rate ...")
            for summary, rate in zip(summaries, E.correct_rate(evaluations)):
                summary["correct_rate"] = rate
        md, png = E.compare_table(summaries, out or Path("compare"))
        click.echo(md.read_text())
        click.echo(f"wrote {md} and {png}")


def _slug(name: str) -> str:
    """A folder name for a method name: "R2H-only (ours)" -> "R2H-only-ours"."""
    return "-".join("".join(c if c.isalnum() or c in "-_." else " " for c in name).split()) or "method"


def _evaluate_one(path: Path, motions, episodes, seconds, device, out, name, stochastic=False):
    from crossloco import evaluate as E
    from crossloco.checkpoint import load_policy
    from crossloco.motion_library import default_motions, find_clips
    from crossloco.runner import Runner

    load_policy(path)  # fail fast on a bad file, before building anything
    clips = len(find_clips(motions or default_motions()))  # one env per clip and episode
    extra = {"env__episode_length_s": seconds} if seconds else {}
    runner = Runner.from_policy(path, num_envs=clips * episodes, device=device, motions=motions, log=lambda s: None, **extra)
    click.echo(f"evaluating {path}: {clips} clips x {episodes} episode(s) on {device}"
               f"{', actions sampled from the policy' if stochastic else ''}")
    if stochastic and not name:
        name = f"{runner.cfg.preset} (sampled actions)"  # a --compare table must tell the two modes apart
    ev = E.evaluate(runner, episodes, method=name, progress=lambda t, T: click.echo(f"  step {t}/{T}", err=True),
                    stochastic=stochastic)
    out = out or (path / "eval" if path.is_dir() else Path("eval") / path.stem)  # a run folder keeps its own
    summary = E.write_report(ev, out)
    click.echo(f"wrote {out}/metrics.json, metrics.md, per_clip.csv, poses.npz")
    return ev, summary
