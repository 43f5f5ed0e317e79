"""A trained policy under fixed perturbations: one evaluation per condition and the table ``crossloco robustness``
writes (upright rate, completion, RTR and ACR per split, against the nominal run).

    from crossloco.evaluation.robustness import load_condition, run_condition, write_table
    rows = [run_condition(load_condition(policy, name, clips), name, out / name)[0] for name in ("nominal", "push-1.0")]
    write_table({"policy": str(policy), ..., "conditions": rows}, out)

Several policies side by side (``crossloco robustness --compare``), the seeds of a method pooled into means with 95%
intervals: :func:`load_report` (a robustness folder, with a ``sim2sim/`` report as one more row), :func:`compare_rows`,
:func:`write_compare`.

The conditions are those of :data:`crossloco.sim.randomization.PERTURBATIONS` (this module names them without
importing Newton, so that ``crossloco --help`` stays fast). Each one evaluates with
:func:`crossloco.evaluation.evaluate.evaluate` and writes its full report
(:func:`crossloco.evaluation.report.write_report`) in a sub-folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from crossloco.core.io import write_text_atomic
from crossloco.core.words import count

__all__ = ["DESCRIPTIONS", "CONDITIONS", "describe", "idle_reason", "is_push", "load_condition", "run_condition", "pool_draws",
           "table", "write_table", "load_report", "compare_rows", "compare_table", "write_compare"]

# what each condition does ({interval}: the seconds between pushes); the keys after "nominal" are those of
# crossloco.sim.randomization.PERTURBATIONS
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
CONDITIONS = tuple(name for name in DESCRIPTIONS if name != "nominal")  # the perturbations


def describe(name: str, push_interval: float) -> str:
    return DESCRIPTIONS[name].format(interval=push_interval)


def is_push(name: str) -> bool:
    """Whether condition ``name`` pushes the base (its outcome depends on the seed's push directions)."""
    return name.startswith("push-")


def idle_reason(name: str, push_interval: float, episode_s: float) -> str | None:
    """Why condition ``name`` would change nothing in episodes of ``episode_s`` seconds (its row would equal the
    nominal one), or None if it acts: a push comes one ``push_interval`` after each start, so none falls inside an
    episode that ends first."""
    if is_push(name) and push_interval >= episode_s:
        return (f"{name} pushes first {push_interval:g} s after each start, and the episodes end at {episode_s:g} s: "
                "no push would land")
    return None


def load_condition(policy: str | Path, name: str, clips: int, motions=None, episodes: int = 1,
                   seconds: float | None = None, push_interval: float = 2.0, seed: int = 0, device: str = "cpu",
                   training_motions=None):
    """``policy`` on its task under condition ``name`` ("nominal" or one of :data:`CONDITIONS`), with envs for its
    ``clips`` clips x ``episodes`` (a :class:`crossloco.learn.trained.Trained`). ``seed`` draws the push directions;
    ``training_motions`` as :func:`crossloco.learn.trained.load_trained`."""
    from crossloco.learn.trained import load_trained
    from crossloco.sim.randomization import perturbation_overrides

    extra = {"seed": seed, **({"env__episode_length_s": seconds} if seconds else {})}
    return load_trained(policy, num_envs=clips * episodes, device=device, motions=motions,
                        training_motions=training_motions, **perturbation_overrides(name, push_interval), **extra)


def run_condition(trained, name: str, out: str | Path, episodes: int = 1, push_interval: float = 2.0,
                  progress=None) -> tuple[dict, dict]:
    """Evaluate ``trained`` (from :func:`load_condition`) as condition ``name``, write the evaluation report to
    ``out`` and return ``(row, summary)``: the table's row and the report's summary. ``progress(t, T)`` as
    :func:`crossloco.evaluation.evaluate.evaluate`."""
    from .evaluate import evaluate
    from .report import write_report

    ev = evaluate(trained.task, trained.policy, trained.mappers, episodes, method=name, progress=progress,
                  ranges=trained.motion_ranges)
    summary = write_report(ev, out)
    return _row(name, push_interval, Path(out).name, summary), summary


def pool_draws(name: str, folder: str | Path, seeds, push_interval: float = 2.0) -> dict:
    """The row of push condition ``name`` played once per push-direction seed of ``seeds``, each draw's report in
    ``folder``/seed-S (:func:`run_condition`): its figures over all the draws' episodes together
    (:meth:`crossloco.evaluation.evaluate.Evaluation.summary`), the draws' own rows under "draws"."""
    from dataclasses import replace

    from .report import load_evaluation

    folder = Path(folder)
    evaluations = {seed: load_evaluation(folder / f"seed-{seed}") for seed in seeds}
    draws = [{"seed": seed, **_row(name, push_interval, f"{folder.name}/seed-{seed}", ev.summary())}
             for seed, ev in evaluations.items()]
    first = next(iter(evaluations.values()))
    together = replace(first, episodes=[e for ev in evaluations.values() for e in ev.episodes], div_by_split={},
                       div_mean=float("nan"), div_std=float("nan"), poses=[], falls=[])
    row = _row(name, push_interval, folder.name, together.summary())
    row["description"] += f", {count(len(draws), 'draw')} of the directions"
    row["draws"] = [{k: d[k] for k in ("seed", "folder", "all", "splits")} for d in draws]
    return row


def _row(name: str, push_interval: float, folder: str, summary: dict) -> dict:
    """The table's row of condition ``name`` from its report's ``summary``, its report in ``folder``."""
    from crossloco.sim.randomization import perturbation_overrides

    return {"name": name, "description": describe(name, push_interval),
            "overrides": perturbation_overrides(name, push_interval), "folder": folder,
            "all": _figures(summary), "splits": {s: _figures(p) for s, p in summary["splits"].items()}}


def _figures(p: dict) -> dict:
    """A row's figures of one split; ``pushed`` / ``upright_pushed``: how many episodes a push reached and the upright
    rate over those (None in reports written before the pushes were counted)."""
    return {"episodes": p["episodes"], "upright": p["upright"], "completion": p["completion"], "RTR": p["RTR"],
            "ACR": p["ACR"], "pushed": p.get("pushed"), "upright_pushed": p.get("upright_pushed")}


def _pushed_cell(p: dict, push: bool) -> str:
    """The upright rate over the episodes a push reached, with how many those were ("90% of 20"); "–" outside the
    push rows and where the pushes were not counted."""
    if not push or p.get("pushed") is None:
        return "–"
    if not p["pushed"]:
        return f"none of {p['episodes']}"
    return f"{p['upright_pushed']:.0%} of {p['pushed']}"


def table(report: dict) -> str:
    """robustness.md: one row per condition (the first is the nominal run), upright / completion / RTR / ACR for
    each split (all clips when the policy's clips have no split), RTR's change from the nominal run and, in the push
    rows, the upright rate over the episodes a push reached."""
    from .report import number_cell  # here, not at the top: the report loads Warp, and the CLI imports CONDITIONS

    rows = report["conditions"]
    splits = [s for s in ("train", "held-out") if any(s in r["splits"] for r in rows)] or ["all"]
    get = lambda r, s: r["all"] if s == "all" else r["splits"].get(s)  # noqa: E731
    head = ["condition", "what"]
    for s in splits:
        head += [f"{s}: upright", "upright, pushed", "completion", "RTR", "ΔRTR", "ACR"]
    lines = [f"# Robustness: {report['policy']}", "",
             f"Motions: {report['motions']}; {count(report['episodes'], 'episode')} per clip"
             f"{', ' + format(report['seconds'], 'g') + ' s each' if report['seconds'] else ''}; deterministic policy; "
             f"{_draws_note(report)}. RTR and ACR are over the planned steps, the steps after a fall "
             "counting 0 (crossloco/evaluation/evaluate.py); ΔRTR is the change from the nominal run. \"Upright, "
             "pushed\": over the episodes that at least one push reached (an episode shorter than the push interval "
             "receives none). Each condition's full report is in its sub-folder.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    nominal = rows[0]
    for r in rows:
        cells = [r["name"], r["description"]]
        for s in splits:
            p, p0 = get(r, s), get(nominal, s)
            if p is None:
                cells += ["–"] * 6
                continue
            delta = p["RTR"] - p0["RTR"] if p0 is not None and p["RTR"] is not None and p0["RTR"] is not None else None
            cells += [f"{p['upright']:.0%}", _pushed_cell(p, is_push(r["name"])), f"{p['completion']:.0%}",
                      number_cell(p["RTR"]), "" if r is nominal else number_cell(delta, "+.3f"), number_cell(p["ACR"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _draws_note(report: dict) -> str:
    draws, seed = report.get("push_draws", 1), report["seed"]
    if draws == 1:
        return f"push directions from seed {seed}"
    return (f"each push condition over {draws} draws of the push directions (seeds {seed}-{seed + draws - 1}, the same "
            "clips and starts), pooled")


def write_table(report: dict, out: str | Path) -> str:
    """``out``/robustness.json (``report``) and robustness.md (:func:`table`, with the row of a ``sim2sim/`` report in
    ``out`` after the nominal one), each written atomically; returns the table."""
    return _write(out, "robustness", report, table(with_sim2sim_row(report, out)))


def _write(out: str | Path, stem: str, data: dict, text: str) -> str:
    """``out``/<stem>.json (``data``) and <stem>.md (``text``), each written atomically; returns ``text``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / f"{stem}.json", json.dumps(data, indent=2) + "\n")
    write_text_atomic(out / f"{stem}.md", text)
    return text


# ---------------------------------------------------------------------------------------------- several policies
SIM2SIM = "sim2sim"  # a robustness folder's sub-folder holding `crossloco sim2sim`'s report, shown as a row
FIGURES = ("upright", "ACR", "RTR")


def load_report(folder: str | Path) -> dict:
    """The robustness.json of ``folder`` (a folder :func:`write_table` wrote), with the figures of its ``sim2sim/``
    sub-folder (a `crossloco sim2sim --out FOLDER/sim2sim` report) as a condition named "sim2sim" after the nominal
    one. Raises ValueError naming the file when it is missing or not a robustness report."""
    folder = Path(folder)
    path = folder / "robustness.json"
    try:
        report = json.loads(path.read_text())
        rows = report["conditions"]
        if not rows or rows[0]["name"] != "nominal":
            raise KeyError("conditions")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file (a folder that `crossloco robustness --out` wrote)") from None
    except (json.JSONDecodeError, KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"{path}: not a robustness report ({type(exc).__name__}: {exc})") from None
    return with_sim2sim_row(report, folder)


def with_sim2sim_row(report: dict, folder: str | Path) -> dict:
    """``report`` with the figures of ``folder``/sim2sim (a `crossloco sim2sim` report, if there is one) as the
    condition "sim2sim" after the nominal one."""
    from .report import load_evaluation

    if not (Path(folder) / SIM2SIM / "metrics.json").is_file():
        return report
    summary = load_evaluation(Path(folder) / SIM2SIM).summary()
    row = {"name": SIM2SIM, "description": "C MuJoCo (`crossloco sim2sim`)", "folder": SIM2SIM,
           "all": _figures(summary), "splits": {s: _figures(p) for s, p in summary["splits"].items()}}
    rows = report["conditions"]
    return {**report, "conditions": [rows[0], row, *rows[1:]]}


def compare_rows(entries: list[tuple[str, dict]]) -> dict:
    """The conditions of several policies side by side: ``entries`` are ``(method, report)`` pairs (reports of
    :func:`load_report`; those with the same method are its seeds). Per condition, method and split: upright, ACR and
    RTR as the mean over seeds with a 95% t interval, and ΔACR, ΔRTR, each seed's change from its own nominal run,
    likewise. A condition appears where any seed has it; its cells count only the seeds that do."""
    from .evaluate import nan_if_none
    from .stats import seed_cell

    methods: dict[str, list[dict]] = {}
    for method, report in entries:
        methods.setdefault(method, []).append(report)
    conditions = list(dict.fromkeys(r["name"] for _, rep in entries for r in rep["conditions"]))
    splits = [s for s in ("train", "held-out") if any(s in r["splits"] for _, rep in entries for r in rep["conditions"])]
    splits = splits or ["all"]

    def part(row, split):
        return row["all"] if split == "all" else row["splits"].get(split)

    def cell(values):
        return {**seed_cell(values), "seeds": sum(1 for v in values if math.isfinite(v))}

    out = []
    for name in conditions:
        row = {"condition": name, "description": next(r["description"] for _, rep in entries for r in rep["conditions"]
                                                     if r["name"] == name), "methods": {}}
        for method, reports in methods.items():
            per_split = {}
            for split in splits:
                got = [(part(r, split), part(rep["conditions"][0], split)) for rep in reports
                       for r in rep["conditions"] if r["name"] == name]
                got = [(p, p0) for p, p0 in got if p is not None]
                figures = {k: cell([nan_if_none(p[k]) for p, _ in got]) for k in FIGURES}
                for k in ("ACR", "RTR"):
                    figures[f"Δ{k}"] = cell([nan_if_none(p[k]) - nan_if_none(p0[k]) for p, p0 in got if p0 is not None])
                figures["episodes"] = int(sum(p["episodes"] for p, _ in got))
                figures["upright_pushed"] = cell([nan_if_none(p.get("upright_pushed")) for p, _ in got])
                pushed = [p.get("pushed") for p, _ in got]
                figures["pushed"] = None if None in pushed else int(sum(pushed))
                per_split[split] = figures
            row["methods"][method] = per_split
        out.append(row)
    return {"methods": {m: len(r) for m, r in methods.items()}, "splits": splits, "conditions": out}


def compare_table(compared: dict) -> str:
    """robustness_compare.md: per split (held-out first), one row per condition and, per method, upright, ACR,
    RTR and their change from the nominal run, each a mean over seeds ± the half width of its 95% t interval."""
    def fmt(c, spec, pct=False):
        if c["mean"] is None:
            return "–"
        v = f"{c['mean']:{'.0%' if pct else spec}}"
        if c["ci95"] is not None:
            half = (c["ci95"][1] - c["ci95"][0]) / 2
            v += f" ± {half:.0%}" if pct else f" ± {half:{spec.lstrip('+')}}"
        return v

    methods = compared["methods"]
    lines = ["# Robustness of several policies", "",
             "Per method: the mean over its seeds ± the half width of the 95% t interval over seeds (none with one "
             "seed); ΔACR and ΔRTR are each seed's change from its own nominal run. Deterministic policies (the mean "
             "action); RTR and ACR over the planned steps, the steps after a fall counting 0.", "",
             "Seeds: " + ", ".join(f"{m} {n}" for m, n in methods.items()) + "."]
    order = [s for s in ("held-out", "train", "all") if s in compared["splits"]]
    for split in order:
        head = ["condition"]
        for m in methods:
            head += [f"{m}: upright", "ACR", "ΔACR", "RTR", "ΔRTR"]
        lines += ["", f"## {'held-out clips' if split == 'held-out' else 'training clips' if split == 'train' else 'all clips'}",
                  "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row in compared["conditions"]:
            cells = [row["condition"]]
            for m in methods:
                f = row["methods"][m][split]
                nominal = row["condition"] == "nominal"
                cells += [fmt(f["upright"], ".0%", pct=True), fmt(f["ACR"], ".3f"),
                          "" if nominal else fmt(f["ΔACR"], "+.3f"), fmt(f["RTR"], ".3f"),
                          "" if nominal else fmt(f["ΔRTR"], "+.3f")]
            lines.append("| " + " | ".join(cells) + " |")
        lines += _pushed_lines(compared, split, fmt)
    return "\n".join(lines) + "\n"


def _pushed_lines(compared: dict, split: str, fmt) -> list[str]:
    """The push rows' upright rate over the episodes a push reached (and how many those were, over all seeds)."""
    rows = [r for r in compared["conditions"] if is_push(r["condition"])
            and any(r["methods"][m][split]["upright_pushed"]["mean"] is not None for m in compared["methods"])]
    if not rows:
        return []
    head = ["condition"] + [f"{m}: upright, pushed" for m in compared["methods"]]
    lines = ["", "Over the episodes that at least one push reached (an episode shorter than the push interval "
             "receives none), with how many those were over all seeds:", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["condition"]]
        for m in compared["methods"]:
            f = r["methods"][m][split]
            cells.append(fmt(f["upright_pushed"], ".0%", pct=True) + (f" ({f['pushed']} of {f['episodes']})"
                                                                        if f["pushed"] is not None else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_compare(compared: dict, out: str | Path) -> str:
    """``out``/robustness_compare.json and robustness_compare.md, each written atomically; returns the table."""
    return _write(out, "robustness_compare", compared, compare_table(compared))
