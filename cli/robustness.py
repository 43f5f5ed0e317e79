"""``crossloco robustness``: a trained policy under fixed perturbations (pushes, friction, latency, payload), one
evaluation per condition, and a table of upright rate, completion, RTR and ACR per split against the nominal run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from .options import device_option, positive_float, positive_int, quiet_option, robot_option

# what each condition does, for the table ({interval}: --push-interval); the keys after "nominal" are those of
# crossloco.randomization.PERTURBATIONS (named here so that `crossloco --help` need not import Newton)
DESCRIPTIONS = {
    "nominal": "no perturbation",
    "push-0.5": "base kicked by 0.5 m/s every {interval:g} s",
    "push-1.0": "base kicked by 1.0 m/s every {interval:g} s",
    "friction-0.4": "ground friction 0.4 (nominal 1.0)",
    "friction-1.2": "ground friction 1.2",
    "latency-10ms": "PD targets 10 ms late",
    "latency-20ms": "PD targets 20 ms late (one policy step)",
    "payload+3kg": "trunk 3 kg heavier",
    "payload-3kg": "trunk 3 kg lighter",
}


def _conditions() -> list[str]:
    return [name for name in DESCRIPTIONS if name != "nominal"]


@click.command(name="robustness")
@click.argument("policy", metavar="RUN_OR_CHECKPOINT")
@click.option("--motions", default=None, metavar="PATH", help="BVH or HumanML3D .npy file, folder or .txt list. Default: the shipped synthetic clips.")
@click.option("--episodes", type=positive_int, default=1, show_default=True, help="Episodes per clip (as in `crossloco eval`).")
@click.option("--seconds", type=positive_float, default=None, help="Cap each episode at this length (default: the run's episode length, 20 s).")
@click.option("--condition", "conditions", multiple=True, type=click.Choice(_conditions()),
              help="A perturbation to run (repeatable). Default: all of them. The nominal run always comes first.")
@click.option("--push-interval", type=positive_float, default=2.0, show_default=True,
              help="Seconds between pushes in the push conditions (the first one interval after each start).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the push directions.")
@device_option()
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder. Default: <run>/robustness for a run folder, ./robustness/<name> for a file.")
@robot_option(policy=True)
@quiet_option
def robustness(policy, motions, episodes, seconds, conditions, push_interval, seed, device, out, robot, quiet):
    """Evaluate a trained policy once per condition, the nominal one and fixed perturbations: pushes of 0.5 and
    1.0 m/s in a random planar direction every --push-interval seconds, ground friction 0.4 and 1.2, PD targets
    10 and 20 ms late, the trunk 3 kg heavier and lighter (crossloco/randomization.py, PERTURBATIONS). Every
    condition gets its own `crossloco eval` report in a sub-folder; robustness.md and robustness.json hold the
    table: upright rate, completion, RTR and ACR per split (the clips the policy trained on, and the held-out ones).
    """
    from crossloco import evaluate as E
    from crossloco import report as R
    from crossloco.checkpoint import CheckpointError, load_policy
    from crossloco.motion_library import default_motions, find_clips
    from crossloco.progress import first_run_note, follow, progress
    from crossloco.randomization import perturbation_overrides
    from crossloco.task import load_trained

    path = Path(policy)
    names = ["nominal", *dict.fromkeys(conditions or _conditions())]
    try:
        load_policy(path, robot=robot)  # fail fast on a bad file or another robot's policy, before building anything
        clips = len(find_clips(motions or default_motions()))
    except (FileNotFoundError, CheckpointError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    out = out or (path / "robustness" if path.is_dir() else Path("robustness") / path.stem)
    extra = {"seed": seed, **({"env__episode_length_s": seconds} if seconds else {})}
    rows = []
    for k, name in enumerate(names, 1):
        changes = perturbation_overrides(name, push_interval)
        click.echo(f"[{k}/{len(names)}] {name}: {DESCRIPTIONS[name].format(interval=push_interval)}")
        try:
            with first_run_note(quiet=quiet):
                trained = load_trained(path, num_envs=clips * episodes, device=device, motions=motions, **changes, **extra)
        except (FileNotFoundError, CheckpointError, ValueError) as exc:
            raise click.ClickException(str(exc)) from None
        with progress(None, desc=name, unit="step", quiet=quiet) as bar:
            ev = E.evaluate(trained.task, trained.policy, trained.mappers, episodes, method=name, progress=follow(bar))
        summary = R.write_report(ev, out / name)
        click.echo("  " + R.summary_line(summary).replace("\n", "\n  "))
        rows.append({"name": name, "description": DESCRIPTIONS[name].format(interval=push_interval),
                     "overrides": changes, "folder": name, "all": _figures(summary),
                     "splits": {s: _figures(p) for s, p in summary["splits"].items()}})
    report = {"policy": str(path), "motions": str(motions or "synthetic"), "episodes": episodes, "seconds": seconds,
              "push_interval_s": push_interval, "seed": seed, "device": device, "conditions": rows}
    out.mkdir(parents=True, exist_ok=True)
    from crossloco.io import write_text_atomic

    write_text_atomic(out / "robustness.json", json.dumps(report, indent=2) + "\n")
    write_text_atomic(out / "robustness.md", _table(report))
    click.echo(_table(report))
    click.echo(f"wrote {out}/robustness.md, robustness.json and one eval folder per condition")


def _figures(p: dict) -> dict:
    return {"episodes": p["episodes"], "upright": p["upright"], "completion": p["completion"], "RTR": p["RTR"],
            "ACR": p["ACR"]}


def _f(x, spec=".3f") -> str:
    return "–" if x is None or not math.isfinite(x) else format(x, spec)


def _table(report: dict) -> str:
    """robustness.md: one row per condition, upright / completion / RTR / ACR for each split (all clips when the
    policy's clips have no split), and RTR's change from the nominal run."""
    rows = report["conditions"]
    splits = [s for s in ("train", "held-out") if any(s in r["splits"] for r in rows)] or ["all"]
    get = lambda r, s: r["all"] if s == "all" else r["splits"].get(s)  # noqa: E731
    head = ["condition", "what"]
    for s in splits:
        head += [f"{s}: upright", "completion", "RTR", "ΔRTR", "ACR"]
    lines = [f"# Robustness: {report['policy']}", "",
             f"Motions: {report['motions']}; {report['episodes']} episode(s) per clip"
             f"{', ' + format(report['seconds'], 'g') + ' s each' if report['seconds'] else ''}; deterministic policy; "
             f"push directions from seed {report['seed']}. RTR and ACR are over the planned steps, the steps after a fall "
             "counting 0 (crossloco/evaluate.py); ΔRTR is the change from the nominal run. Each condition's full "
             "report is in its sub-folder.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    nominal = rows[0]
    for r in rows:
        cells = [r["name"], r["description"]]
        for s in splits:
            p, p0 = get(r, s), get(nominal, s)
            if p is None:
                cells += ["–"] * 5
                continue
            delta = p["RTR"] - p0["RTR"] if p0 is not None and p["RTR"] is not None and p0["RTR"] is not None else None
            cells += [f"{p['upright']:.0%}", f"{p['completion']:.0%}", _f(p["RTR"]),
                      "" if r is nominal else _f(delta, "+.3f"), _f(p["ACR"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
