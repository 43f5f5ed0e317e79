"""The words the commands print: counts in the singular for one, help that names its own arguments, examples with
run folders as `crossloco train` names them, the evaluation report's definition of torque, and its files."""

import csv
import re

import click
import numpy as np
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.config import PRESETS
from crossloco.core.words import count
from crossloco.evaluation.evaluate import EpisodeResult, Evaluation
from crossloco.evaluation.falls import FALL_COLUMNS
from crossloco.evaluation.report import summary_line, write_report


def test_count():
    assert [count(n, "episode") for n in (0, 1, 2)] == ["0 episodes", "1 episode", "2 episodes"]
    assert count(1, "policy step") == "1 policy step" and count(3, "body", "bodies") == "3 bodies"


def _evaluation(splits=("train", "held-out")) -> Evaluation:
    eps = [EpisodeResult(f"clip{k}", 0.0, 50, 50, 0.5, 0.5, True, 20.0 + k, 0.0, 1.0, 1.0, split=s)
           for k, s in enumerate(splits)]
    return Evaluation("synthetic", "m", eps, 1.5, 0.1, 100, 10)


def test_one_episode_is_singular(tmp_path):
    ev = _evaluation()
    line = summary_line(ev.summary())
    assert "train (1 episode)" in line and "held-out (1 episode)" in line and "episodes)" not in line
    write_report(_evaluation(("train",)), tmp_path)
    md = (tmp_path / "metrics.md").read_text()
    assert "Motions: synthetic; 1 episode, 50 of 50" in md and "1 episodes" not in md


def test_metrics_md_defines_torque(tmp_path):
    ev = _evaluation()
    write_report(ev, tmp_path)
    md = (tmp_path / "metrics.md").read_text()
    assert "torque 20.5 N m" in md  # the mean over the played steps of both episodes (20 and 21)
    assert "‖τ‖, the Euclidean norm of the applied joint torques over all the robot's joints" in md
    header = next(line for line in md.splitlines() if line.startswith("| clip |"))
    assert "torque ‖τ‖ [N m]" in header and len(header.strip("|").split("|")) == 12  # the cell keeps the table's shape


def _help(*args) -> str:
    r = CliRunner().invoke(cli, [*args, "--help"], terminal_width=200)
    assert r.exit_code == 0, r.output
    return r.output


def test_eval_usage_and_help_name_the_same_argument():
    text = _help("eval")
    usage = re.search(r"Usage: .* eval \[OPTIONS\] (\S+)", text).group(1)
    assert usage == "RUN_OR_CHECKPOINT..."
    body = text.split("\n", 1)[1]
    assert "Each RUN_OR_CHECKPOINT is" in body
    assert not re.search(r"\bSOURCES?\b", body)  # the parameter's name in the code, not in the usage line


def _all_help():
    def walk(cmd, path):
        yield path
        if isinstance(cmd, click.Group):
            for name in cmd.list_commands(None):
                yield from walk(cmd.get_command(None, name), [*path, name])

    return {" ".join(p): _help(*p) for p in walk(cli, [])}


def test_help_examples_use_run_folders_as_train_names_them():
    """`crossloco train` writes runs/<date>_<time>_<preset>_<robot> (default_run_dir); an example naming another form
    shows a folder no run has."""
    from crossloco.learn.run_folder import default_run_dir

    named = re.compile(rf"^runs/\d{{4}}-\d\d-\d\d_\d\d-\d\d-\d\d_({'|'.join(map(re.escape, PRESETS))})_(aliengo|go2|go1|a1)$")
    assert named.match(default_run_dir("task-only", "go2").as_posix())  # the pattern is what train writes
    found = {}
    for command, text in _all_help().items():
        for folder in re.findall(r"\bruns/[^\s,;)]*", text):
            found.setdefault(folder, command)
    examples = {f: c for f, c in found.items() if not f.startswith("runs/<")}  # train's --out default, described
    assert examples, "no example names a run folder"
    bad = {f: c for f, c in examples.items() if not named.match(f)}
    assert not bad, bad


def test_a_folder_evaluated_again_keeps_nothing_of_the_earlier_run(tmp_path):
    fallen = _evaluation()
    fallen.falls = [{k: 0.0 for k in FALL_COLUMNS} | {"clip": "clip0", "split": "train", "cause": "contact",
                                                       "bodies": "trunk", "outside_training": "", "pose_dims_outside": ""}]
    fallen.poses = [(np.zeros((50, 17)), np.zeros((50, 23)))]
    write_report(fallen, tmp_path)
    with open(tmp_path / "falls.csv", newline="") as f:
        assert [r["clip"] for r in csv.DictReader(f)] == ["clip0"]
    assert (tmp_path / "poses.npz").exists()
    write_report(_evaluation(), tmp_path)  # nothing fell, no poses
    with open(tmp_path / "falls.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert list(reader) == [] and tuple(reader.fieldnames) == FALL_COLUMNS
    assert not (tmp_path / "poses.npz").exists()
