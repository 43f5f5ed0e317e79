"""Bad configuration values get one line naming the key, the value and what is allowed, before anything is built
and before a run folder exists: through ``crossloco train --set`` and ``--config``, checked in crossloco/config.py."""

import dataclasses
import json
import math
import typing

import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.config import (ACTIVATIONS, PRESETS, RULES, ConfigError, TrainConfig, check_config, config_to_dict,
                              make_config, override)


def _train(tmp_path, monkeypatch, *args):
    """``crossloco train`` in an empty folder; returns the result and what the folder holds after it."""
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["train", "--iterations", "1", "--num-envs", "2", *args])
    return r, sorted(p.name for p in tmp_path.iterdir())


def _one_line_error(r, *expected):
    assert r.exit_code != 0
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception  # no traceback
    lines = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1, r.output
    for text in expected:
        assert text in lines[0], r.output


@pytest.mark.parametrize("item, expected", [
    ("foo.bar=1", ["unknown configuration key 'foo.bar'", "the keys are preset,"]),
    ("w_root", ["Invalid value for --set: 'w_root' is not KEY=VALUE"]),
    ("ppo.learnign_rate=1e-3", ["unknown configuration key 'ppo.learnign_rate'", "did you mean ppo.learning_rate"]),
    ("w_root=2", ["unknown configuration key 'w_root'", "did you mean env.reward.w_root"]),
    ("env.reward.w_root=NaN", ["env.reward.w_root=nan", "must be a finite number"]),
    ("env.reward.w_root=Infinity", ["env.reward.w_root=inf", "must be a finite number"]),
    ("ppo.num_steps_per_env=0", ["ppo.num_steps_per_env=0", "must be in [1, 10000]"]),
    ("ppo.learning_rate=-1e-3", ["ppo.learning_rate=-0.001", "must be in (0, 1]"]),
    ("mapper.learning_rate=0", ["mapper.learning_rate=0.0", "must be in (0, 1]"]),
    ("ppo.gamma=1.5", ["ppo.gamma=1.5", "must be in [0, 1]"]),
    ("motion.holdout_fraction=1", ["motion.holdout_fraction=1.0", "must be in [0, 1)"]),
    ("ppo.schedule=cosine", ["ppo.schedule='cosine'", "must be one of adaptive, fixed"]),
    ("network.activation=swish", ["network.activation='swish'", "must be one of elu, relu"]),
    ("env.solver.cone=round", ["env.solver.cone='round'", "must be one of pyramidal, elliptic"]),
    ("network.actor_hidden=[64,0]", ["network.actor_hidden=(64, 0)", "must be in [1, 8192]"]),
    ("network.actor_hidden=[]", ["network.actor_hidden=()", "must not be empty"]),
    ("env.randomization.friction=[1.2,0.3]", ["env.randomization.friction=(1.2, 0.3)", "low <= high"]),
    ("save_interval=2.5", ["save_interval must be int, not 2.5"]),
    ("env.device=gpu0", ["env.device: 'gpu0' is not a device"]),
    ("seed=-1", ["seed=-1", "must be in [0, 4294967295]"]),
    ("env=1", ["env is a section"]),
    ("seed.x=1", ["seed is a value, not a section"]),
    ("ppo.num_mini_batches=49", ["ppo.num_mini_batches=49", "more mini-batches than the 48 samples"]),
])
def test_a_bad_set_is_one_line_and_leaves_no_run_folder(item, expected, tmp_path, monkeypatch):
    r, left = _train(tmp_path, monkeypatch, "--set", item)
    _one_line_error(r, *expected)
    assert left == [], left


def test_an_explicit_option_and_a_set_that_disagree_are_refused(tmp_path, monkeypatch):
    r, left = _train(tmp_path, monkeypatch, "--num-envs", "4", "--set", "env.num_envs=8")
    _one_line_error(r, "--num-envs 4 and --set env.num_envs=8 disagree")
    assert left == []
    r, left = _train(tmp_path, monkeypatch, "--seed", "3", "--set", "seed=4")
    _one_line_error(r, "--seed 3 and --set seed=4 disagree")
    r, left = _train(tmp_path, monkeypatch, "--set", "seed=4", "--set", "seed=5")
    _one_line_error(r, "seed is set twice")


@pytest.mark.parametrize("text, expected", [
    ("[ppo]\nlearning_rate = -3e-4\n", ["bad.toml: ppo.learning_rate=-0.0003", "must be in (0, 1]"]),
    ("[ppo]\nlearnig_rate = 3e-4\n", ["bad.toml: unknown configuration key 'ppo.learnig_rate'", "did you mean ppo.learning_rate"]),
    ("[ppo\n", ["bad.toml: not a valid TOML config file", "line 1"]),
    ("[env.reward]\nw_root = nan\n", ["bad.toml: env.reward.w_root=nan", "must be a finite number"]),
    ("preset = \"nope\"\n", ["bad.toml: preset='nope'", "must be one of crossloco"]),
    ("ppo = 3\n", ["bad.toml: ppo is a section"]),
])
def test_a_bad_config_file_is_one_line_naming_the_file(text, expected, tmp_path, monkeypatch):
    (tmp_path / "bad.toml").write_text(text)
    r, left = _train(tmp_path, monkeypatch, "--config", "bad.toml")
    _one_line_error(r, *expected)
    assert left == ["bad.toml"]


def test_a_missing_config_file_is_named(tmp_path, monkeypatch):
    r, left = _train(tmp_path, monkeypatch, "--config", "nope.toml")
    _one_line_error(r, "nope.toml: cannot read the config file")
    assert left == []


class _Captured(Exception):
    pass


def _capture_config(monkeypatch) -> dict:
    """Replace the Runner with one that keeps the config the CLI built and stops: what the command resolved,
    without training."""
    seen = {}

    def runner(cfg, out, log=print, task=None):
        seen["cfg"], seen["out"] = cfg, out
        raise ValueError("stopped before building")

    monkeypatch.setattr("crossloco.learn.runner.Runner", runner)
    return seen


def test_a_toml_config_takes_the_keys_of_set(tmp_path, monkeypatch):
    (tmp_path / "c.toml").write_text('preset = "r2h-only"\nseed = 7\nnum_iterations = 3\n[ppo]\nlearning_rate = 3e-4\n'
                                    '[env]\nnum_envs = 6\n[env.reward]\nw_root = 2\n[network]\nactor_hidden = [32, 16]\n')
    seen = _capture_config(monkeypatch)
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["train", "--config", "c.toml", "--out", "run"])
    assert "stopped before building" in r.output, r.output
    want = make_config("r2h-only", seed=7, num_iterations=3, ppo__learning_rate=3e-4, env__num_envs=6,
                       env__reward__w_root=2.0, network__actor_hidden=(32, 16), save_interval=10,
                       motion__train_clips=seen["cfg"].motion.train_clips)
    assert seen["cfg"] == want
    # an option and a --set apply on top of the file
    r = CliRunner().invoke(cli, ["train", "--config", "c.toml", "--out", "run", "--seed", "9", "--set", "ppo.gamma=0.9"])
    assert (seen["cfg"].seed, seen["cfg"].ppo.gamma, seen["cfg"].ppo.learning_rate) == (9, 0.9, 3e-4)


def test_a_runs_config_json_fed_back_resolves_to_the_same_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["train", "--out", "first", "--iterations", "1", "--num-envs", "2", "--seed", "5",
                                 "--preset", "task-only", "--holdout", "walk", "--set", "network.actor_hidden=[16]",
                                 "--set", "network.critic_hidden=[16]", "--set", "network.mapper_hidden=[16]",
                                 "--set", "ppo.num_steps_per_env=4", "--set", "ppo.entropy_coef=0.01", "--quiet"])
    assert r.exit_code == 0, r.output
    saved = json.loads((tmp_path / "first" / "config.json").read_text())
    seen = _capture_config(monkeypatch)
    r = CliRunner().invoke(cli, ["train", "--config", "first/config.json", "--out", "second"])
    assert "stopped before building" in r.output, r.output
    assert config_to_dict(seen["cfg"]) == saved
    assert seen["cfg"].motion.train_clips and "walk" not in seen["cfg"].motion.train_clips
    # another hold-out on top of the file: the recorded split gives way to the new rule
    CliRunner().invoke(cli, ["train", "--config", "first/config.json", "--out", "second", "--holdout", "run"])
    assert "run" not in seen["cfg"].motion.train_clips and "walk" in seen["cfg"].motion.train_clips


def test_config_with_resume_is_refused(tmp_path):
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(tmp_path), "--config", "x.toml"])
    _one_line_error(r, "--config starts a new run")


def test_every_preset_passes_the_checks():
    for name in PRESETS:
        assert check_config(make_config(name)) == make_config(name)


def _numeric(tp) -> bool:
    args = typing.get_args(tp)
    return tp in (int, float) or any(_numeric(a) for a in args if a is not Ellipsis)


def test_every_number_field_has_a_rule():
    """A field added later without a range would let any number through: every numeric field has a rule."""
    missing = []

    def walk(cls):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(hints[f.name]):
                walk(hints[f.name])
            elif _numeric(hints[f.name]) and hints[f.name] is not bool and f.name not in RULES.get(cls.__name__, {}):
                missing.append(f"{cls.__name__}.{f.name}")

    walk(TrainConfig)
    allowed_any = {"EnvConfig.default_pose"}  # any finite joint angles
    assert set(missing) == allowed_any


def test_the_names_the_checks_allow_are_those_the_components_take():
    from crossloco.learn.networks import _ACTIVATIONS

    assert set(ACTIVATIONS) == set(_ACTIVATIONS)  # the mappers' mode names are config's own tuples


def test_every_rule_names_a_field():
    for owner, rules in RULES.items():
        cls = next(c for c in _config_classes() if c.__name__ == owner)
        assert set(rules) <= {f.name for f in dataclasses.fields(cls)}, owner


def _config_classes():
    out, todo = [], [TrainConfig]
    while todo:
        cls = todo.pop()
        out.append(cls)
        hints = typing.get_type_hints(cls)
        todo += [hints[f.name] for f in dataclasses.fields(cls) if dataclasses.is_dataclass(hints[f.name])]
    return out


def test_check_config_refuses_a_value_that_came_around_override():
    cfg = dataclasses.replace(TrainConfig(), ppo=dataclasses.replace(TrainConfig().ppo, clip_param=math.nan))
    with pytest.raises(ConfigError, match="ppo.clip_param=nan: must be a finite number"):
        check_config(cfg)
    assert override(TrainConfig(), ppo__clip_param=0.1).ppo.clip_param == 0.1
