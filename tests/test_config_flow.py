"""One config, resolved once: building the task, the env and the runner reads the config and never writes it."""

import copy
import dataclasses
import json

from crossloco.config import EnvConfig, config_to_dict, make_config
from crossloco.learn.runner import Runner, resolve_config
from crossloco.sim.env import QuadrupedEnv
from crossloco.sim.task import CrossLocoTask

SMALL = {"env__num_envs": 2, "network__actor_hidden": (32,), "network__critic_hidden": (32,),
         "network__mapper_hidden": (32,)}


def test_the_env_leaves_its_config_unchanged():
    cfg = EnvConfig(num_envs=3)
    before = copy.deepcopy(dataclasses.asdict(cfg))
    env = QuadrupedEnv(num_envs=2, device="cpu", cfg=cfg)
    assert env.num_envs == 2 and env.cfg.num_envs == 2
    assert dataclasses.asdict(cfg) == before


def test_building_a_task_leaves_its_config_unchanged():
    for preset in ("crossloco", "deepmimic"):
        cfg = make_config(preset, **SMALL)
        before = copy.deepcopy(dataclasses.asdict(cfg))
        task = CrossLocoTask(cfg)
        assert dataclasses.asdict(cfg) == before and task.cfg is cfg


def test_the_runner_resolves_the_split_once_and_leaves_the_given_config_unchanged(tmp_path):
    cfg = make_config("crossloco", **SMALL)
    before = copy.deepcopy(dataclasses.asdict(cfg))
    runner = Runner(cfg, tmp_path, log=lambda s: None)
    assert dataclasses.asdict(cfg) == before and cfg.motion.train_clips == ()
    resolved = resolve_config(cfg)
    assert resolved.motion.train_clips == tuple(runner.task.motion.names)  # the clips the task plays
    assert "turn_left" not in resolved.motion.train_clips  # the shipped set's held-out clip
    assert runner.cfg == resolved and resolve_config(resolved) == resolved
    after = copy.deepcopy(dataclasses.asdict(runner.cfg))
    runner.learn(1)  # the run reads its config; config.json records the split
    assert dataclasses.asdict(runner.cfg) == after
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved == config_to_dict(resolved) and saved["motion"]["train_clips"] == list(resolved.motion.train_clips)
