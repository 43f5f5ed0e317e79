"""Damaged or mismatched policy and checkpoint files get one line naming the file and what is wrong with it, in every
command that loads one (crossloco/learn/checkpoint.py checks a file's parts, config, robot and weights on load)."""

import copy
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.learn.checkpoint import CheckpointError, load, load_latest, load_policy

SHIPPED = Path(__file__).resolve().parent.parent / "data" / "checkpoints" / "crossloco_synthetic.pt"


def _state():
    return torch.load(SHIPPED, map_location="cpu", weights_only=True)


def _no_config(s):
    del s["config"]


def _wrong_width(s):  # a hidden layer cut to 100 units: the config still says 512
    s["actor"]["actor.2.weight"] = s["actor"]["actor.2.weight"][:100]


def _unknown_robot(s):
    s["config"]["env"]["robot"] = "nosuchbot"


def _nan_weight(s):
    s["actor"]["actor.0.weight"][3, 5] = float("nan")


def _bad_config_value(s):
    s["config"]["ppo"]["learning_rate"] = -1.0


def _config_not_a_table(s):
    s["config"] = "hello"


def _no_mappers_stats(s):
    del s["mappers"]["norm_r.mean"]


DAMAGE = {
    "no_config": (_no_config, "damaged policy file: it has no config"),
    "wrong_width": (_wrong_width, "actor weight actor.2.weight is (100, 512) in the file, but the network of its config "
                                  "needs (512, 512)"),
    "unknown_robot": (_unknown_robot, "its robot cannot be loaded here (unknown robot 'nosuchbot'"),
    "nan_weight": (_nan_weight, "actor weight actor.0.weight holds 1 non-finite value (NaN or inf)"),
    "bad_config_value": (_bad_config_value, "its config is unusable (ppo.learning_rate=-1.0: must be in (0, 1])"),
    "config_not_a_table": (_config_not_a_table, "its config is unusable (the config is str, not a table of keys)"),
    "no_mapper_stats": (_no_mappers_stats, "its mappers have no norm_r.mean"),
}


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    folder = tmp_path_factory.mktemp("damaged")
    files = {}
    for name, (damage, _) in DAMAGE.items():
        s = copy.deepcopy(_state())
        damage(s)
        torch.save(s, folder / f"{name}.pt")
        files[name] = folder / f"{name}.pt"
    return files


@pytest.mark.parametrize("name", list(DAMAGE))
def test_load_policy_names_the_file_and_the_damage(name, damaged):
    with pytest.raises(CheckpointError) as e:
        load_policy(damaged[name])
    assert str(e.value).startswith(f"{damaged[name]}: ") and DAMAGE[name][1] in str(e.value)
    assert "\n" not in str(e.value)


def _commands(path: Path, tmp: Path) -> dict[str, list[str]]:
    return {
        "eval": ["eval", str(path), "--out", str(tmp / "eval")],
        "export policy": ["export", "policy", str(path), "--out", str(tmp / "p.onnx")],
        "export html": ["export", "html", str(path), "--clip", "walk", "--out", str(tmp / "p.html")],
        "export usd": ["export", "usd", str(path), "--clip", "walk", "--out", str(tmp / "p.usda")],
        "view": ["view", str(path), "--clip", "walk"],
        "drive": ["drive", str(path), "--source", "synth:walk", "--seconds", "0.1"],
        "sim2sim": ["sim2sim", str(path), "--clip", "walk", "--out", str(tmp / "s2s")],
        "robustness": ["robustness", str(path), "--out", str(tmp / "rob")],
    }


@pytest.mark.parametrize("command", ["eval", "export policy", "export html", "export usd", "view", "drive", "sim2sim",
                                     "robustness"])
@pytest.mark.parametrize("name", ["no_config", "wrong_width", "unknown_robot", "nan_weight"])
def test_every_command_that_loads_a_policy_gives_one_line(command, name, damaged, tmp_path):
    r = CliRunner().invoke(cli, _commands(damaged[name], tmp_path)[command])
    assert r.exit_code != 0
    assert r.exception is None or isinstance(r.exception, SystemExit), (command, r.exception)
    errors = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and str(damaged[name]) in errors[0] and DAMAGE[name][1] in errors[0], r.output


def test_a_policy_whose_inputs_do_not_fit_its_robot_is_named(tmp_path):
    s = _state()
    for key in list(s["actor"]):  # consistent weights for 100 inputs: the network loads, the robot gives 238
        if (key == "actor.0.weight" or key.startswith("obs_normalizer.")) and s["actor"][key].dim():
            s["actor"][key] = s["actor"][key][..., :100]
    torch.save(s, tmp_path / "narrow.pt")
    r = CliRunner().invoke(cli, ["eval", str(tmp_path / "narrow.pt"), "--seconds", "0.1", "--out", str(tmp_path / "e")])
    assert r.exit_code != 0 and (r.exception is None or isinstance(r.exception, SystemExit))
    assert f"Error: {tmp_path / 'narrow.pt'}: the policy takes 100 observations and gives 12 actions, but its robot " \
           "and config have 238 and 12" in r.output, r.output


def test_a_damaged_last_checkpoint_is_passed_over_for_an_intact_one(tmp_path):
    """load_latest sees a last.pt without a config as damaged, as it sees an unreadable one."""
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    intact = {"format": "crossloco-checkpoint-1", "config": _state()["config"], "iteration": 2,
              "ppo": {"actor_critic": _state()["actor"]}, "mappers": {"mappers": _state()["mappers"]}}
    torch.save(intact, folder / "ckpt_000002.pt")
    torch.save({k: v for k, v in intact.items() if k != "config"}, folder / "last.pt")
    path, state, problems = load_latest(tmp_path)
    assert path == folder / "ckpt_000002.pt" and state["iteration"] == 2
    assert problems == [f"{folder / 'last.pt'}: damaged training checkpoint: it has no config"]
    assert load(folder / "ckpt_000002.pt")["iteration"] == 2
