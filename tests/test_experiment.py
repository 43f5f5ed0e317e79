"""Experiments as data: the files under experiments/ parse into typed runs (a bad value is one line naming the file
and the key), the launcher's plan gives each run's `crossloco train` command and the GPU time, the tiny CPU
experiment trains, evaluates and leaves its record for real, and a second call retrains nothing; the preset
crossloco-robust is the shipped policies' recipe."""

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from crossloco.apps.experiment import Experiment, load_experiment, run_config
from crossloco.apps.experiment_plan import gpu_seconds, plan
from crossloco.apps.processes import Job, crossloco_command, run_jobs
from crossloco.cli.main import cli
from crossloco.cli.train import train
from crossloco.config import ConfigError, changed_keys, config_from_checkpoint, make_config, parse_sets

from .conftest import REPO

EXPERIMENTS = REPO / "experiments"
TABLE_HELD_OUT = {
    "dance1_subject1", "dance1_subject2", "obstacles1_subject1", "obstacles1_subject5", "01_01", "131_02",
    "dataset-2_walk_normal_001", "dataset-2_raise-up-both-hands_normal_001", "dataset-1_walk-back_active_001",
    "dataset-2_walk_elderly_001", "dataset-1_walk_happy_001", "dataset-1_walk_old_001", "dataset-2_run_feminine_001",
    "dataset-2_walk_youthful_001", "dataset-1_bow_normal_001", "dataset-1_walk-back_normal_001",
    "dataset-1_walk_tired_001"}


def _file(tmp_path: Path, text: str, name: str = "x.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = """
[[runs]]
name = "a"
num_envs = 8
iterations = 3
"""


# ------------------------------------------------------------------ the files


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.toml")), ids=lambda p: p.name)
def test_every_experiment_file_parses(path):
    exp = load_experiment(path)
    assert isinstance(exp, Experiment) and exp.name == path.stem and exp.runs
    for run in exp.runs:
        run_config(exp, run)  # what train will resolve, checked


def test_table1_is_five_methods_three_seeds_at_150m():
    exp = load_experiment(EXPERIMENTS / "table1.toml")
    assert [r.preset for r in exp.runs] == ["crossloco", "crossloco-joint", "r2h-only", "task-only", "deepmimic"]
    assert {(r.seeds, r.num_envs, r.iterations) for r in exp.runs} == {((1, 2, 3), 16384, 382)}
    assert set(exp.motions.holdout_clips) == TABLE_HELD_OUT and len(exp.motions.holdout_clips) == 17
    runs = plan(exp, Path("out"), "cuda")
    assert len(runs) == 15 and {r.env_steps for r in runs} == {150_208_512}  # 382 x 16,384 x 24


def test_cycle_sweep_is_three_weights_two_distances_and_r2h_only():
    exp = load_experiment(EXPERIMENTS / "cycle_sweep.toml")
    assert load_experiment(EXPERIMENTS / "table1.toml").motions == exp.motions
    settings = set()
    for run in exp.runs:
        cfg = run_config(exp, run)
        settings.add((cfg.mapper.cpd_mode, cfg.mapper.cycle_weight if cfg.mapper.cpd_mode == "crossloco" else None,
                      cfg.mapper.pose_distance))
        assert run.seeds == (1, 2) and run.iterations == 382  # 150M env steps, whole iterations
    assert settings == {("crossloco", w, d) for w in (0.25, 0.5, 1.0) for d in ("standardized", "raw")} | \
                       {("r2h-only", None, d) for d in ("standardized", "raw")}


def test_defaults_reach_every_run_and_a_runs_own_set_item_wins(tmp_path):
    exp = load_experiment(_file(tmp_path, """
[defaults]
seeds = [3, 4]
num_envs = 8
iterations = 2
set = ["ppo.entropy_coef=0.01", "network.actor_hidden=[32]"]

[[runs]]
name = "a"

[[runs]]
name = "b"
seeds = [5]
set = ["ppo.entropy_coef=0.02"]
"""))
    a, b = exp.runs
    assert (a.seeds, a.set) == ((3, 4), ("ppo.entropy_coef=0.01", "network.actor_hidden=[32]"))
    assert (b.seeds, b.num_envs, b.set) == ((5,), 8, ("network.actor_hidden=[32]", "ppo.entropy_coef=0.02"))
    assert run_config(exp, b).ppo.entropy_coef == 0.02
    exp = load_experiment(_file(tmp_path, """
[defaults]
num_envs = 8
iterations = 2

[[runs]]
name = "a"
env_steps = 1920
"""))
    assert (exp.runs[0].iterations, exp.runs[0].env_steps) == (10, 1920.0)  # its own budget, not the defaults'


def test_seeds_expand_into_one_folder_each(tmp_path):
    exp = load_experiment(_file(tmp_path, GOOD.replace('name = "a"', 'name = "a"\nseeds = [1, 2, 7]')))
    runs = plan(exp, tmp_path / "out", "cpu")
    assert [(r.name, r.seed, r.folder.name) for r in runs] == [("a", 1, "a_s1"), ("a", 2, "a_s2"), ("a", 7, "a_s7")]
    assert [r.new_run[r.new_run.index("--seed") + 1] for r in runs] == ["1", "2", "7"]


def test_env_steps_become_whole_iterations(tmp_path):
    exp = load_experiment(_file(tmp_path, GOOD.replace("iterations = 3", "env_steps = 1000")))
    assert exp.runs[0].iterations == 6  # 1000 / (8 x 24) = 5.2, rounded up
    exp = load_experiment(_file(tmp_path, GOOD.replace("iterations = 3", 'env_steps = 960\nset = ["ppo.num_steps_per_env=10"]')))
    assert exp.runs[0].iterations == 12  # 960 / (8 x 10), the run's own steps per env


# ------------------------------------------------------------------ bad files: one line naming the file and the key


@pytest.mark.parametrize("text,expected", [
    (GOOD.replace("iterations = 3", "iterations = 3\nsed = [1]"), ["[[runs]] 1 of 1 (a)", "'sed'", "seeds"]),
    (GOOD + '\n[motions]\npth = "x"\n', ["'motions.pth'", "motions.path"]),
    (GOOD + '\n[evaluation]\nepisodes = 0\n', ["evaluation.episodes=0", "> 0"]),
    (GOOD + '\n[evaluation]\nconditions = ["push-2"]\n', ["evaluation.conditions='push-2'", "push-1.0"]),
    (GOOD + '\n[evaluation]\nseconds = 1.5\nconditions = ["push-1.0"]\n', ["evaluation.conditions", "seconds"]),
    (GOOD.replace("num_envs = 8", 'num_envs = 8\npreset = "crosloco"'), ["preset='crosloco'", "must be one of"]),
    (GOOD.replace("num_envs = 8", 'num_envs = 8\nset = ["ppo.lr=1e-3"]'), ["(a)", "'ppo.lr'"]),
    (GOOD.replace("num_envs = 8", 'num_envs = 8\nset = ["ppo.learning_rate=-1"]'), ["ppo.learning_rate=-1.0", "in (0, 1]"]),
    (GOOD.replace("num_envs = 8", 'num_envs = 8\nset = ["seed=2"]'), ["set seed", "seeds"]),
    (GOOD.replace("num_envs = 8", 'num_envs = 8\nseeds = "1"'), ["seeds must be", "'1'"]),
    (GOOD.replace("num_envs = 8", "num_envs = 8\nseeds = [1, 1]"), ["a seed is given twice"]),
    (GOOD.replace("num_envs = 8", "num_envs = 8\nenv_steps = 1e6"), ["iterations, env_steps", "one of them"]),
    (GOOD.replace("iterations = 3", ""), ["iterations, env_steps"]),
    (GOOD.replace("num_envs = 8", ""), ["num_envs=0"]),
    (GOOD.replace('name = "a"', 'name = "a/b"'), ["name='a/b'", "a folder name"]),
    (GOOD + GOOD, ["the name 'a' is given to two"]),
    (GOOD + '\n[motions]\nholdout_clips = ["x"]\nholdout_fraction = 0.2\n', ["motions.holdout_clips", "one of them"]),
    ("name = 'x'\n", ["runs", "at least one [[runs]]"]),
    ("qestion = 'why'\n" + GOOD, ["'qestion'", "question"]),
    ("[[runs]\n", ["not a valid TOML experiment file"]),
])
def test_a_bad_value_is_one_line_naming_the_file_and_the_key(tmp_path, text, expected):
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_experiment(path)
    message = str(info.value)
    assert len(message.splitlines()) == 1 and message.startswith(f"{path}: "), message
    for part in expected:
        assert part in message, message


def test_the_command_refuses_a_bad_file_in_one_line(tmp_path):
    path = _file(tmp_path, GOOD.replace('name = "a"', 'name = "a"\npreset = "nope"'))
    r = CliRunner().invoke(cli, ["experiment", "run", str(path), "--dry-run", "--device", "cpu"])
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    lines = r.output.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"Error: {path}: [[runs]] 1 of 1 (a): preset='nope': must be one of ")
    r = CliRunner().invoke(cli, ["experiment", "run", str(tmp_path / "missing.toml"), "--dry-run"])
    assert r.exit_code == 1 and "cannot read the experiment file" in r.output


# ------------------------------------------------------------------ the plan


def test_dry_run_prints_each_runs_train_command_and_the_gpu_time(tmp_path):
    out = tmp_path / "t1"
    r = CliRunner().invoke(cli, ["experiment", "run", str(EXPERIMENTS / "table1.toml"), "--dry-run", "--device", "cuda",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    commands = [line.strip() for line in r.output.splitlines() if line.strip().startswith("crossloco train ")]
    assert len(commands) == 15
    first = commands[0].split()
    assert first[:4] == ["crossloco", "train", "--preset", "crossloco"]
    for flag, value in (("--seed", "1"), ("--num-envs", "16384"), ("--iterations", "382"), ("--device", "cuda"),
                        ("--out", str(out / "crossloco_s1")), ("--motions", "../shared/data/table")):
        assert first[first.index(flag) + 1] == value, (flag, commands[0])
    assert {first[k + 1] for k, w in enumerate(first) if w == "--holdout"} == TABLE_HELD_OUT
    assert sum("--preset deepmimic" in c for c in commands) == 3
    # 15 x 150.2M env steps at the default 1.0M env steps/s summed on one card: 2253 s
    assert "training left: 2.25G env steps, estimated GPU time 38 min at 1.0M env steps/s" in r.output
    assert "eval --compare" in r.output and not out.exists()  # a plan writes nothing
    r = CliRunner().invoke(cli, ["experiment", "run", str(EXPERIMENTS / "table1.toml"), "--dry-run", "--device", "cuda",
                                 "--out", str(out), "--steps-per-s", "2e6"])
    assert "estimated GPU time 19 min at 2.0M" in r.output


def test_the_plans_commands_are_what_train_and_eval_take(tmp_path):
    exp = load_experiment(EXPERIMENTS / "smoke.toml")
    for run in plan(exp, tmp_path, "cpu"):
        args = run.train_arguments()
        ctx = train.make_context("train", args[1:])  # parses, checks every option, runs nothing
        assert ctx.params["sets"] == exp.defaults.set and ctx.params["holdout"] == ("turn_left",)
        assert run.eval_arguments(exp)[:2] == ["eval", str(run.folder)]
    assert gpu_seconds(plan(exp, tmp_path, "cpu"), 96.0) == 4.0  # 2 runs x 2 iterations x 4 envs x 24 steps


# ------------------------------------------------------------------ the launcher's processes


def test_a_failing_process_leaves_the_others_running(tmp_path):
    lines = []
    codes = run_jobs([Job("bad", ["--no-such-option"], tmp_path / "bad.log"), Job("good", ["--version"], tmp_path / "good.log")],
                     parallel=2, echo=lines.append)
    assert codes == {"bad": 2, "good": 0}
    assert "No such option" in (tmp_path / "bad.log").read_text() and "version" in (tmp_path / "good.log").read_text()
    assert sum(" start " in line for line in lines) == 2 and any("FAILED (exit status 2" in line for line in lines)
    codes = run_jobs([Job("late", ["--version"], tmp_path / "late.log", timed=True)], 1, echo=lines.append,
                     deadline=time.monotonic() - 1)
    assert codes == {"late": None} and not (tmp_path / "late.log").exists()


# ------------------------------------------------------------------ the tiny experiment, for real


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """experiments/smoke.toml run on the CPU, from the checkout (its motions path is relative to it), into a folder
    where the crossloco run was cut at iteration 1 of 2: its first iteration trained by the plan's own command."""
    out = tmp_path_factory.mktemp("experiment") / "smoke"
    started = time.monotonic()
    cut = plan(load_experiment(EXPERIMENTS / "smoke.toml"), out, "cpu")[0]
    args = cut.train_arguments()
    args[args.index("--iterations") + 1] = "1"
    subprocess.run(crossloco_command(args), cwd=REPO, check=True, capture_output=True, timeout=600)
    r = _launch(EXPERIMENTS / "smoke.toml", out)
    return out, r, time.monotonic() - started


def _launch(path, out, *extra):
    import os

    here = os.getcwd()
    os.chdir(REPO)
    try:
        return CliRunner().invoke(cli, ["experiment", "run", str(path), "--device", "cpu", "--out", str(out),
                                        "--parallel", "2", *extra])
    finally:
        os.chdir(here)


def test_the_smoke_experiment_resumes_the_cut_run_trains_the_other_evaluates_and_records(smoke):
    out, r, seconds = smoke
    assert r.exit_code == 0, r.output
    print(f"smoke experiment: {seconds:.0f} s")
    assert "crossloco_s1: resume at iteration 1 of 2" in r.output and "r2h-only_s1: new" in r.output
    assert "resumed at iteration 1" in (out / "crossloco_s1" / "train.log").read_text()
    for name in ("crossloco_s1", "r2h-only_s1"):
        assert (out / name / "checkpoints" / "last.pt").is_file()
        assert "done:" in (out / name / "train.log").read_text()  # the run's console output
        assert (out / name / "eval" / "metrics.json").is_file()
        assert f"start train {name}" in r.output and f"done train {name}" in r.output
        assert f"start eval {name}" in r.output and f"done eval {name}" in r.output
    record = json.loads((out / "record.json").read_text())
    assert record["experiment"] == "smoke" and record["device"] == "cpu" and record["date"]
    # the checkout's commit then: HEAD or, if a commit came since, one of its ancestors
    assert subprocess.run(["git", "merge-base", "--is-ancestor", record["commit"], "HEAD"], cwd=REPO).returncode == 0
    runs = {(run["name"], run["seed"]): run for run in record["runs"]}
    assert set(runs) == {("crossloco", 1), ("r2h-only", 1)}
    for run in runs.values():
        assert run["finished"] and run["iteration"] == 2 and run["env_steps"] == 2 * 4 * 24
        metrics = run["metrics"]
        assert set(metrics) == {"all", "train", "held-out"}
        assert metrics["held-out"]["episodes"] == 1 and metrics["train"]["episodes"] == 7  # turn_left held out
        assert all(0.0 <= metrics["all"][k] <= 1.0 for k in ("ACR", "RTR", "upright"))
    md = (out / "record.md").read_text()
    assert "| crossloco | 1 | crossloco | 2 | 192 |" in md and "| r2h-only | 1 | r2h-only | 2 | 192 |" in md
    assert f"{runs['crossloco', 1]['metrics']['all']['ACR']:.3f}" in md


def test_a_second_call_retrains_and_reevaluates_nothing(smoke):
    out, first, _ = smoke
    assert first.exit_code == 0, first.output
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.parent.name in ("checkpoints", "eval")}
    r = _launch(EXPERIMENTS / "smoke.toml", out)
    assert r.exit_code == 0, r.output
    assert "crossloco_s1: finished (2 iterations)" in r.output and " start " not in r.output
    assert before == {p: p.stat().st_mtime_ns for p in before}
    assert len(json.loads((out / "record.json").read_text())["runs"]) == 2


def test_a_longer_budget_resumes_every_run(smoke, tmp_path):
    out, first, _ = smoke
    assert first.exit_code == 0, first.output
    longer = _file(tmp_path, (EXPERIMENTS / "smoke.toml").read_text().replace("iterations = 2", "iterations = 3"))
    runs = plan(load_experiment(longer), out, "cpu")
    assert [r.state for r in runs] == ["resume at iteration 2 of 3"] * 2
    assert runs[0].train_arguments() == ["train", "--resume", "--out", str(out / "crossloco_s1"), "--iterations", "3",
                                         "--device", "cpu", "--quiet"]
    assert gpu_seconds(runs, 96.0) == 2.0  # one iteration of 4 x 24 env steps left in each


# ------------------------------------------------------------------ the shipped recipe as a preset

# what a run sets beside its recipe: its budget, seed, device, clips and split, and the robot for the Go2's file
RUN_KEYS = {"preset", "num_iterations", "save_interval", "seed", "env.num_envs", "env.device", "env.robot",
            "motion.motions", "motion.train_clips"}
# the solver buffers before they were sized from the robot's worst case: not part of the recipe
OLD_DEFAULTS = {"env.solver.nconmax": 96, "env.solver.njmax": 320}


@pytest.mark.parametrize("name", ["crossloco_aliengo", "crossloco_go2"])
def test_crossloco_robust_is_the_config_stored_in_the_shipped_file(name):
    from crossloco.learn.checkpoint import load

    shipped = config_from_checkpoint(load(REPO / "data" / "checkpoints" / f"{name}.pt"))
    robust = make_config("crossloco-robust")
    recipe = changed_keys(make_config("crossloco"), robust)
    assert set(recipe) == {"preset", "env.randomization.enabled", "motion.mirror", "motion.speed_scales",
                           "env.randomization.push_velocity", "env.randomization.push_interval_s",
                           "env.randomization.curriculum_iterations"}
    stored = changed_keys(robust, shipped)  # every key where the shipped file's config differs from the preset's
    assert set(stored) - RUN_KEYS == set(OLD_DEFAULTS), stored
    assert {k: stored[k] for k in OLD_DEFAULTS} == OLD_DEFAULTS
    assert shipped.preset == "crossloco-dr"  # the preset it was trained with, plus the recipe's --set


def test_crossloco_robust_is_the_gpu_scripts_augment_push15():
    """The independent reference while the GPU scripts exist: the spec the robust runs' script built by string
    concatenation, as it lists it."""
    scripts = [p for p in (REPO / "benchmarks" / "gpu_robust.sh", REPO / "tools" / "offline-gpu" / "gpu_robust.sh")
               if p.is_file()]
    if not scripts or shutil.which("bash") is None:
        pytest.skip("no gpu_robust.sh (or bash) to read the spec from")
    out = subprocess.run(["bash", str(scripts[0]), "--list", "augment_push15"], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    name, _, spec = out.partition("=")
    preset, *sets = spec.split("+")
    assert name == "augment_push15_s1" and preset == "crossloco-dr"
    overrides = {k: v for k, v in parse_sets(sets).items() if k != "seed"}
    assert changed_keys(make_config(preset, **overrides), make_config("crossloco-robust")) == {"preset": "crossloco-robust"}
