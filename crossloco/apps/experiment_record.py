"""An experiment's record: OUT/record.json and OUT/record.md, small enough to commit. Which runs (preset,
overrides, seed, budget, how far each got), on which code (``git rev-parse HEAD``), card and date, with each
run's evaluation figures over all clips and per split; the comparison tables over methods and seeds stay in
OUT/compare/ (and OUT/robustness_compare/), each run's own reports in its folder."""

from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import asdict
from pathlib import Path

from crossloco.config import REPO_ROOT
from crossloco.core.io import write_text_atomic
from crossloco.core.words import count

from .experiment import Experiment
from .experiment_plan import PlannedRun

__all__ = ["build_record", "write_record", "FIGURES"]

FIGURES = ("ACR", "RTR", "DIV", "upright", "completion")  # of `crossloco eval`'s summary, over all clips and per split
SPLITS = ("train", "held-out")


def build_record(exp: Experiment, file: Path, runs: list[PlannedRun], out: Path, command: str, device: str) -> dict:
    """The record of ``runs`` as they stand in ``out`` now (read after the training and evaluation)."""
    commit, dirty = _git()
    record = {
        "experiment": exp.name, "question": exp.question, "file": str(file), "command": command,
        "commit": commit, "uncommitted_changes": dirty, "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "device": device, "card": _card(device), "motions": asdict(exp.motions), "evaluation": asdict(exp.evaluation),
        "runs": [_run(r, out) for r in runs],
    }
    for key, table in (("compare", out / "compare" / "compare.md"),
                       ("robustness_compare", out / "robustness_compare" / "robustness_compare.md")):
        record[key] = str(table.relative_to(out)) if table.is_file() else None
    return record


def write_record(record: dict, out: Path) -> tuple[Path, Path]:
    """record.json and record.md in ``out``."""
    return (write_text_atomic(out / "record.json", json.dumps(record, indent=1) + "\n"),
            write_text_atomic(out / "record.md", markdown(record)))


def _run(r: PlannedRun, out: Path) -> dict:
    entry = {"name": r.name, "seed": r.seed, "preset": r.spec.preset, "set": list(r.spec.set),
             "num_envs": r.spec.num_envs, "folder": _relative(r.folder, out), "iterations": r.iterations,
             "iteration": r.progress.iteration, "env_steps": r.progress.env_steps,
             "train_minutes": round(r.progress.wall_s / 60, 2), "finished": r.finished, "metrics": None,
             "robustness": None}
    report = r.eval_folder / "metrics.json"
    if r.evaluated(report):
        summary = json.loads(report.read_text())["summary"]
        entry["metrics"] = {"all": _figures(summary),
                            **{s: _figures(p) for s, p in summary.get("splits", {}).items()}}
    table = r.robustness_folder / "robustness.json"
    if r.evaluated(table):
        rows = json.loads(table.read_text())["conditions"]
        entry["robustness"] = {row["name"]: {"all": row["all"], **row["splits"]} for row in rows}
    return entry


def _figures(part: dict) -> dict:
    return {"episodes": part.get("episodes"), **{k: part.get(k) for k in FIGURES}}


def markdown(record: dict) -> str:
    """record.md: what ran, on what, and each run's figures; the comparison table is linked, not copied."""
    runs = record["runs"]
    motions, ev = record["motions"], record["evaluation"]
    held = (", ".join(motions["holdout_clips"]) if motions["holdout_clips"]
            else f"a share of {motions['holdout_fraction']:g} by the hash rule" if motions["holdout_fraction"] is not None
            else "crossloco train's default share")
    commit = record["commit"] or "unknown (not a git checkout)"
    lines = [f"# Experiment {record['experiment']}", ""]
    if record["question"]:
        lines += [record["question"], ""]
    lines += [
        f"- file: `{record['file']}`", f"- command: `{record['command']}`",
        f"- code: {commit}{' with uncommitted changes' if record['uncommitted_changes'] else ''}",
        f"- date: {record['date']}; device: {record['device']} ({record['card']})",
        f"- motions: {motions['path'] or 'the shipped synthetic clips'}; held out: {held}",
        f"- evaluation: {count(ev['episodes'], 'episode')} per clip"
        f"{', at most %g s each' % ev['seconds'] if ev['seconds'] else ''}, conditions {', '.join(ev['conditions'])}",
        "", f"{count(len(runs), 'run')}, {sum(r['finished'] for r in runs)} finished. Figures of `crossloco eval` "
        "(ACR, RTR: means over the planned steps, falls counting 0; upright: share of episodes):", "",
        "| run | seed | preset | iterations | env steps | ACR | RTR | DIV | upright | ACR train / held-out "
        "| RTR train / held-out | upright train / held-out |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        m = r["metrics"] or {}
        reached = f"{r['iteration']}" if r["finished"] else f"{r['iteration']} of {r['iterations']}"
        lines.append(f"| {r['name']} | {r['seed']} | {r['preset']} | {reached} | {r['env_steps']:,} | "
                     + " | ".join(_cell(m.get("all", {}), k) for k in ("ACR", "RTR", "DIV", "upright")) + " | "
                     + " | ".join(" / ".join(_cell(m.get(s, {}), k) for s in SPLITS) for k in ("ACR", "RTR", "upright"))
                     + " |")
    robust = [r for r in runs if r["robustness"]]
    if robust:
        lines += ["", "Under `crossloco robustness`'s conditions (upright train / held-out, ACR and RTR held-out):", "",
                  "| run | seed | condition | upright | ACR | RTR |", "|---|---|---|---|---|---|"]
        for r in robust:
            for name, row in r["robustness"].items():
                lines.append(f"| {r['name']} | {r['seed']} | {name} | "
                             f"{' / '.join(_cell(row.get(s, {}), 'upright') for s in SPLITS)} | "
                             f"{_cell(row.get('held-out', {}), 'ACR')} | {_cell(row.get('held-out', {}), 'RTR')} |")
    lines.append("")
    for key, what in (("compare", "Methods over seeds (means, 95% intervals, correct rate)"),
                      ("robustness_compare", "Robustness, methods over seeds")):
        if record.get(key):
            lines.append(f"{what}: [{record[key]}]({record[key]}).")
    unfinished = [r for r in runs if not r["finished"]]
    if unfinished:
        lines.append(f"Not finished: {', '.join(r['folder'] for r in unfinished)}; the same command resumes them.")
    lines += ["Each run's folder holds its config.json, metrics.csv, train.log and eval/ (metrics.md, per_clip.csv).", ""]
    return "\n".join(lines)


def _cell(part: dict, key: str) -> str:
    value = part.get(key)
    if value is None:
        return "–"
    return f"{value:.0%}" if key in ("upright", "completion") else f"{value:.3f}"


def _relative(path: Path, out: Path) -> str:
    try:
        return str(path.relative_to(out))
    except ValueError:
        return str(path)


def _git() -> tuple[str | None, bool | None]:
    """The checkout's commit and whether tracked files differ from it; (None, None) outside a git checkout."""
    def git(*args):
        return subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True, timeout=30)

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return None, None
        return head.stdout.strip(), bool(git("status", "--porcelain", "--untracked-files=no").stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def _card(device: str) -> str:
    """The GPU's name (nvidia-smi) for a CUDA device, the core count for the CPU."""
    if not device.startswith("cuda"):
        return f"CPU, {count(os.cpu_count() or 1, 'core')}"
    index = device.partition(":")[2] or "0"
    try:
        r = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader", "-i", index],
                           capture_output=True, text=True, timeout=30)
        name = r.stdout.strip() if r.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        name = ""
    return name or "a CUDA GPU (no name: nvidia-smi did not answer)"
