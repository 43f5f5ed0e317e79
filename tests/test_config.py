"""Configuration overrides: the one place settings change is type-checked, so a CLI --set cannot slip a string
into a number or a truthy "false" into a switch."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.config import EnvConfig, TrainConfig, override


def test_values_take_the_field_type():
    cfg = override(TrainConfig(), ppo__reward_scale=1, env__observe_root_error=np.bool_(True),
                   motion__future_offsets_s=[0.1, 0.2], motion__motions=Path("data/synthetic"), env__num_envs=np.int64(8))
    assert cfg.ppo.reward_scale == 1.0 and type(cfg.ppo.reward_scale) is float
    assert cfg.env.observe_root_error is True
    assert cfg.motion.future_offsets_s == (0.1, 0.2)
    assert cfg.motion.motions == "data/synthetic"
    assert cfg.env.num_envs == 8 and type(cfg.env.num_envs) is int
    assert override(EnvConfig(), stiffness=None).stiffness is None and override(EnvConfig(), stiffness=30).stiffness == 30.0


@pytest.mark.parametrize("change, message", [
    ({"env__observe_root_error": "False"}, "env.observe_root_error must be bool, not 'False'"),
    ({"ppo__reward_scale": "abc"}, "ppo.reward_scale must be float"),
    ({"env__num_envs": 3.5}, "env.num_envs must be int"),
    ({"env__default_pose": ("hip", 0.6)}, "env.default_pose must be tuple[float, ...] | None"),
    ({"env__stiffness": "stiff"}, "env.stiffness must be float | None"),
    ({"env__nope": 1}, "unknown configuration key 'env.nope'"),
])
def test_wrong_types_are_refused(change, message):
    with pytest.raises(TypeError) as e:
        override(TrainConfig(), **change)
    assert message in str(e.value)


def test_cli_set_parses_json_and_names_a_bad_value(tmp_path):
    r = CliRunner().invoke(cli, ["train", "--out", str(tmp_path / "run"), "--iterations", "1",
                                 "--set", "env.observe_root_error=False"])
    assert r.exit_code != 0 and "bad configuration: env.observe_root_error must be bool, not 'False'" in r.output
    r = CliRunner().invoke(cli, ["train", "--out", str(tmp_path / "run"), "--iterations", "1", "--num-envs", "4",
                                 "--set", "env.observe_root_error=false", "--set", "ppo.reward_scale=1"])
    assert r.exit_code == 0, r.output
    cfg = (tmp_path / "run" / "config.json").read_text()
    assert '"observe_root_error": false' in cfg and '"reward_scale": 1.0' in cfg


def test_parse_sets_gives_override_keywords_with_json_values():
    from crossloco.config import make_config, parse_sets

    sets = parse_sets(["ppo.entropy_coef=0.005", "network.actor_hidden=[64, 64]", "env.observe_root_error=false",
                       "motion.motions=clips/a b.txt", "seed=3"])
    assert sets == {"ppo__entropy_coef": 0.005, "network__actor_hidden": (64, 64), "env__observe_root_error": False,
                    "motion__motions": "clips/a b.txt", "seed": 3}
    cfg = make_config("crossloco", **sets)
    assert (cfg.ppo.entropy_coef, cfg.network.actor_hidden, cfg.env.observe_root_error, cfg.seed) == (0.005, (64, 64), False, 3)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_sets(["ppo.entropy_coef"])


def test_the_robot_is_one_field_and_its_numbers_come_from_its_description():
    from crossloco.robot.description import RobotError, load_robot
    from crossloco.robot.embodiment import env_robot

    go2 = env_robot(override(EnvConfig(), robot="go2"))
    desc = load_robot("go2")
    assert (go2.joint_names, go2.default_pose, go2.action_scale, go2.spawn_height) == \
        (desc.joints, desc.default_joint_pos, desc.action_scale, desc.spawn_height)
    assert (go2.kp, go2.kd, go2.trunk, go2.termination_bodies) == (20.0, 0.5, "base", desc.termination_bodies)
    # a value in the config overrides the robot's; the per-leg triple of old checkpoints is repeated on every leg
    mine = env_robot(override(EnvConfig(), robot="go2", stiffness=30, default_pose=(0.0, 0.7, -1.4), spawn_height=0.35))
    assert (mine.kp, mine.default_pose, mine.spawn_height) == (30.0, (0.0, 0.7, -1.4) * 4, 0.35)
    twelve = tuple(k / 10 for k in range(12))
    assert env_robot(override(EnvConfig(), default_pose=twelve)).default_pose == twelve
    with pytest.raises(RobotError, match=r"default_pose has 2 values; aliengo needs 12 \(one per joint\) or 3"):
        env_robot(override(EnvConfig(), default_pose=(0.0, 0.6)))


def test_a_config_saved_before_the_robot_field_is_the_aliengo():
    from crossloco.config import config_from_dict, config_to_dict
    from crossloco.robot.embodiment import env_robot

    saved = config_to_dict(TrainConfig())
    del saved["env"]["robot"]
    saved["env"].update(default_pose=[0.0, 0.6, -1.25], action_scale=0.25, spawn_height=0.42,
                        termination_bodies=["trunk", "hip", "thigh"])
    saved["motion"]["robot_base_height"] = 0.42
    cfg = config_from_dict(TrainConfig, saved)
    assert cfg.env.robot == "aliengo"
    old, new = env_robot(cfg.env), env_robot(EnvConfig())
    assert (old.default_pose, old.action_scale, old.spawn_height, old.kp) == \
        (new.default_pose, new.action_scale, new.spawn_height, new.kp)


def test_a_mistyped_choice_in_a_config_names_the_nearest_one():
    """make_config's preset and every OneOf field (``--set``, ``--config``) name the nearest choice where one is close."""
    from crossloco.config import ConfigError, did_you_mean, make_config, parse_sets

    with pytest.raises(ConfigError, match=r"preset='task_only': must be one of .* \(did you mean 'task-only'\?\)"):
        make_config("task_only")
    with pytest.raises(ConfigError, match=r"must be one of action, torque, torque_squared \(did you mean 'action'\?\)"):
        make_config("crossloco", **parse_sets(["env.reward.torque_term=actoin"]))
    assert did_you_mean("zzz", ("crossloco", "deepmimic")) == ""
