"""An experiment as data: a small TOML file of runs (a preset, ``--set`` overrides, seeds, a budget), the motions
they train on and how they are evaluated, read into typed dataclasses (experiments/README.md shows the file).

Every value is judged by crossloco.config, as ``crossloco train --config`` and ``--set`` are: the file's own keys by
:func:`~crossloco.config.override` (unknown keys get the nearest names; values must have the field's type), each
run's overrides by :func:`~crossloco.config.parse_sets` and :func:`~crossloco.config.make_config`. An error is a
:class:`~crossloco.config.ConfigError` of one line naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from crossloco.config import (MAX_CONFIG_BYTES, NON_NEGATIVE, POSITIVE, SHARE, ConfigError, OneOf, Pattern, make_config,
                              override, parse_sets)
from crossloco.core.io import read_bounded
from crossloco.evaluation.robustness import CONDITIONS, idle_reason

__all__ = ["RunSpec", "MotionSpec", "EvaluationSpec", "Experiment", "load_experiment", "run_config", "EVAL_CONDITIONS"]

# a run's folder is NAME_sSEED, an experiment's OUT/...: names that are plain folder names
NAME = Pattern(r"[A-Za-z0-9][A-Za-z0-9._-]*", "a folder name (letters, digits, '.', '_', '-')")


@dataclass
class RunSpec:
    """One method of the experiment: a preset with overrides, trained once per seed for the same budget."""

    name: str = ""  # required; the runs of one name are the seeds of one method in the comparison
    preset: str = "crossloco"  # a key of crossloco.config.PRESETS
    set: tuple[str, ...] = ()  # KEY=VALUE overrides, as `crossloco train --set` takes them
    seeds: tuple[int, ...] = (1,)
    num_envs: int = 0  # required
    # the budget, one of the two: PPO iterations, or env steps (made whole iterations, rounded up)
    iterations: int | None = None
    env_steps: float | None = None


@dataclass
class MotionSpec:
    """The clips every run trains on and is evaluated on, and which of them no run trains on."""

    path: str | None = None  # a clip file, folder or .txt list (`crossloco train --motions`); None: data/synthetic
    holdout_clips: tuple[str, ...] = ()  # clip names held out of training (`--holdout`)
    holdout_fraction: float | None = None  # or this share of them, by `crossloco train`'s hash rule; None: its default


# `crossloco eval` plays "nominal"; the others are `crossloco robustness` conditions
EVAL_CONDITIONS = ("nominal", *CONDITIONS)
PUSH_INTERVAL_S = 2.0  # `crossloco robustness --push-interval`'s default, which the launcher keeps


@dataclass
class EvaluationSpec:
    """How every finished run is evaluated, on all clips of the motions (training and held-out side by side)."""

    episodes: int = 1  # per clip (`crossloco eval --episodes`)
    seconds: float | None = None  # cap on each episode's length; None: the run's episode length
    conditions: tuple[str, ...] = ("nominal",)  # any but "nominal" also runs `crossloco robustness` with them
    push_draws: int = 1  # `crossloco robustness --push-draws`, for the push conditions
    # `crossloco eval --compare` (and `crossloco robustness --compare`) over the methods and their seeds; its
    # correct rate and common judge train small mappers on the rollouts, which takes minutes on a CPU
    compare: bool = True


@dataclass
class Experiment:
    """What an experiment file holds. ``defaults`` are the run keys every ``[[runs]]`` table takes unless it sets its
    own (its ``set`` items come first, a run's item of the same key replaces one); ``runs`` already include them."""

    name: str = ""  # default: the file's name without .toml
    question: str = ""  # what the experiment asks, for its record
    motions: MotionSpec = field(default_factory=MotionSpec)
    evaluation: EvaluationSpec = field(default_factory=EvaluationSpec)
    defaults: RunSpec = field(default_factory=RunSpec)
    runs: tuple[RunSpec, ...] = ()


# `--set` keys that an experiment gives with its own keys; a run setting them too would be two answers to one question
OWN_KEYS = {"preset": "preset", "seed": "seeds", "env__num_envs": "num_envs",
            "num_iterations": "iterations or env_steps", "env__device": "the launcher's --device",
            "motion__motions": "[motions] path", "motion__holdout_clips": "[motions] holdout_clips",
            "motion__holdout_fraction": "[motions] holdout_fraction", "motion__train_clips": "[motions]"}


def load_experiment(path: str | Path) -> Experiment:
    """The experiment in ``path``, checked, each run's budget in whole iterations; :class:`ConfigError` (one line
    naming the file and the key) for a file that is missing, does not parse or holds a value no run can use."""
    path = Path(path)
    table = _read(path)
    runs = table.pop("runs", None)
    if not isinstance(runs, list) or not runs or not all(isinstance(r, dict) for r in runs):
        raise ConfigError(f"{path}: runs: an experiment needs at least one [[runs]] table")
    keywords = {}
    for key, value in table.items():  # sections as override()'s section__key keywords
        if isinstance(value, dict):
            keywords.update({f"{key}__{k}": v for k, v in value.items()})
        else:
            keywords[key] = value
    try:
        exp = override(Experiment(), **keywords)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    exp = replace(exp, name=exp.name or path.stem)
    _check_rule(path, "name", exp.name, NAME)
    _check_motions(path, exp.motions)
    _check_evaluation(path, exp.evaluation)
    defaults = table.get("defaults", {})
    specs = tuple(_run(path, k, len(runs), _with_defaults(defaults, raw)) for k, raw in enumerate(runs))
    names = [spec.name for spec in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"{path}: runs: the name {twice[0]!r} is given to two [[runs]] tables; give the seeds of one "
                          "method as one table's seeds")
    return replace(exp, runs=specs)


def run_config(exp: Experiment, run: RunSpec):
    """The :class:`~crossloco.config.TrainConfig` that ``crossloco train`` starts ``run`` from (its seed and device
    aside, before its clips are split): its preset, overrides, env count, budget and the experiment's split."""
    extra = {}
    if run.iterations is not None:
        extra["num_iterations"] = run.iterations
    motions = exp.motions
    if motions.holdout_clips:
        extra["motion__holdout_clips"] = motions.holdout_clips
    if motions.holdout_fraction is not None:
        extra["motion__holdout_fraction"] = motions.holdout_fraction
    return make_config(run.preset, env__num_envs=run.num_envs, **extra, **parse_sets(run.set))


def _read(path: Path) -> dict:
    try:
        text = read_bounded(path, MAX_CONFIG_BYTES, "an experiment file")  # not /dev/zero read until memory runs out
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the experiment file ({exc.strerror or type(exc).__name__})") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:  # tomllib's decode errors are ValueErrors
        raise ConfigError(f"{path}: not a valid TOML experiment file ({str(exc).splitlines()[0]})") from None


def _check_rule(where, key: str, value, rule) -> None:
    """:class:`ConfigError` ``where: key=value: what is allowed`` if crossloco.config's ``rule`` refuses ``value``."""
    problem = rule.problem(value)
    if problem:
        raise ConfigError(f"{where}: {key}={value!r}: {problem}")


def _check_motions(path: Path, motions: MotionSpec) -> None:
    if motions.holdout_clips and motions.holdout_fraction is not None:
        raise ConfigError(f"{path}: motions.holdout_clips and motions.holdout_fraction: give one of them (the clips "
                          "replace the fraction's hash rule)")
    if motions.holdout_fraction is not None:
        _check_rule(path, "motions.holdout_fraction", motions.holdout_fraction, SHARE)


def _check_evaluation(path: Path, ev: EvaluationSpec) -> None:
    _check_rule(path, "evaluation.episodes", ev.episodes, POSITIVE)
    _check_rule(path, "evaluation.push_draws", ev.push_draws, POSITIVE)
    if ev.seconds is not None:
        _check_rule(path, "evaluation.seconds", ev.seconds, POSITIVE)
    if not ev.conditions:
        raise ConfigError(f"{path}: evaluation.conditions=[]: name at least one, e.g. [\"nominal\"]")
    for condition in ev.conditions:
        _check_rule(path, "evaluation.conditions", condition, OneOf(EVAL_CONDITIONS))
        idle = ev.seconds and idle_reason(condition, PUSH_INTERVAL_S, ev.seconds)
        if idle:  # its row would read as a policy the pushes do not move
            raise ConfigError(f"{path}: evaluation.conditions: {idle}; give longer evaluation.seconds")


def _with_defaults(defaults: dict, run: dict) -> dict:
    """A ``[[runs]]`` table with the ``[defaults]`` it does not set; ``set`` lists joined, the run's item winning; a
    run's budget (iterations or env_steps) replaces the defaults' budget."""
    merged = {**defaults, **run}
    if {"iterations", "env_steps"} & run.keys():  # a run's own budget replaces the defaults' of either kind
        merged = {k: v for k, v in merged.items() if k in run or k not in ("iterations", "env_steps")}
    if isinstance(defaults.get("set"), list) and isinstance(run.get("set"), list):
        own = {str(item).partition("=")[0].strip() for item in run["set"]}
        merged["set"] = [i for i in defaults["set"] if str(i).partition("=")[0].strip() not in own] + run["set"]
    return merged


def _run(path: Path, k: int, n: int, raw: dict) -> RunSpec:
    """The ``k``-th of ``n`` runs, checked, its budget in iterations."""
    where = f"{path}: [[runs]] {k + 1} of {n}" + (f" ({raw['name']})" if isinstance(raw.get("name"), str) else "")
    try:
        run = override(RunSpec(), **raw)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not run.name:
        raise ConfigError(f"{where}: name: every run needs a name (its folders are NAME_sSEED)")
    _check_rule(where, "name", run.name, NAME)
    _check_rule(where, "num_envs", run.num_envs, POSITIVE)
    if not run.seeds:
        raise ConfigError(f"{where}: seeds=[]: give at least one seed")
    for seed in run.seeds:
        _check_rule(where, "seeds", seed, NON_NEGATIVE)
    if len(set(run.seeds)) < len(run.seeds):
        raise ConfigError(f"{where}: seeds={list(run.seeds)}: a seed is given twice")
    if (run.iterations is None) == (run.env_steps is None):
        raise ConfigError(f"{where}: iterations, env_steps: give the budget as one of them")
    for key in ("iterations", "env_steps"):
        if getattr(run, key) is not None:
            _check_rule(where, key, getattr(run, key), POSITIVE)
    try:
        sets = parse_sets(run.set)
        for key in sets.keys() & OWN_KEYS.keys():
            raise ConfigError(f"set {key.replace('__', '.')}: an experiment gives it as {OWN_KEYS[key]}")
        cfg = make_config(run.preset, env__num_envs=run.num_envs, **sets)  # every override judged as train will
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if run.iterations is None:  # whole iterations of num_envs x num_steps_per_env env steps
        per_iteration = run.num_envs * cfg.ppo.num_steps_per_env
        run = replace(run, iterations=max(1, math.ceil(run.env_steps / per_iteration - 1e-9)))
    return run
