"""Every shipped quadruped in the env on the CPU: it stands at zero action, random actions never let a NaN out, one
training iteration runs, and its checkpoint refuses other robots. The Warp kernels are the same for every robot
(compiled once); only the Newton models differ. A user's own description builds its asset into the cache."""

import json
import os
import re

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.config import EnvConfig
from crossloco.robot.description import ROBOTS, ROBOTS_DIR, load_robot
from crossloco.robot.embodiment import ASSET_CACHE_ENV, env_robot, robot_asset
from crossloco.sim.env import QuadrupedEnv

from .conftest import REPO

# Standing at zero action for 4 s with the description's gains (CPU backend, 3 envs, all identical): the settled base
# height [m] and the sag (angle - target) [rad] of hip, thigh, calf per leg FR, FL, RR, RL. docs/robots.md gives
# this table; the test holds the simulation to it.
STANDING = {
    "a1": (0.242, [[-0.108, -0.044, -0.216], [0.111, -0.052, -0.228], [-0.199, -0.043, -0.296], [0.203, -0.048, -0.312]]),
    "aliengo": (0.305, [[-0.017, -0.097, -0.123], [0.015, -0.100, -0.125], [-0.177, -0.366, -0.343], [0.186, -0.365, -0.343]]),
    "go1": (0.262, [[-0.142, -0.030, -0.260], [0.143, -0.036, -0.267], [-0.154, 0.011, -0.228], [0.157, 0.011, -0.235]]),
    "go2": (0.199, [[-0.062, -0.150, -0.203], [0.062, -0.150, -0.203], [-0.398, -0.279, -0.516], [0.398, -0.279, -0.516]]),
}
N = 3


@pytest.fixture(scope="module", params=ROBOTS)
def env(request, one_torch_thread):
    if not (REPO / "assets" / f"{request.param}.usda").is_file():
        pytest.skip(f"assets/{request.param}.usda is not built")
    return QuadrupedEnv(cfg=EnvConfig(num_envs=N, robot=request.param))


def test_the_env_is_the_description(env):
    desc = load_robot(env.robot.name)
    assert env.joint_names == desc.joints and env.num_joints == 12
    assert (env.p_r_dim, env.s_r_dim) == (17, 47)
    np.testing.assert_array_equal(env.default_q, np.float32(desc.default_joint_pos))
    np.testing.assert_allclose(env.kp, desc.kp, rtol=1e-5)
    np.testing.assert_allclose(env.kd, desc.kd, rtol=1e-5)
    names = [label.rsplit("/", 1)[-1] for label in env.model.body_label[: env.bodies_per_env]]
    assert names[0] == desc.trunk
    watched = {names[env.model.shape_body.numpy()[s]] for s in env._watched}
    assert watched == set(desc.termination_bodies)


def test_stands_for_4_seconds_at_zero_action(env):
    name = env.robot.name
    env.reset()
    zeros = torch.zeros(N, env.num_joints)
    heights = []
    for _ in range(round(4.0 / env.cfg.policy_dt)):
        obs, _, dones, info = env.step(zeros)
        assert not dones.any(), info["term_bits"]
        heights.append(float(obs["p_r"][0, 0]))
    s_r = obs["s_r"].numpy()
    assert np.ptp(s_r, axis=0).max() < 1e-3  # identical robots, identical starts
    settled = heights[-1]
    sag = (s_r[0, 5:17] - env.default_q).reshape(4, 3)
    print(f"\n{name}: settled {settled:.3f} m, sag (hip, thigh, calf per leg) {np.round(sag.astype(float), 3).tolist()}")
    assert max(abs(h - settled) for h in heights[-25:]) < 2e-3  # settled: still over the last half second
    assert env.robot.min_base_height < settled < load_robot(name).standing_height()
    assert np.abs(sag).max() < 0.6  # the PD targets hold the pose: no leg folds
    height, table = STANDING[name]
    assert settled == pytest.approx(height, abs=5e-3)
    np.testing.assert_allclose(sag, table, atol=1e-2)


def test_random_actions_for_4_seconds_never_let_a_nan_out(env):
    """4 s of random actions leave every state and reward finite (resets counted: tests/test_env.py's 10 s run)."""
    env.reset()
    before = env.counts()
    g = torch.Generator().manual_seed(0)
    dones = 0
    for _ in range(round(4.0 / env.cfg.policy_dt)):
        out = env.step(2 * torch.rand(N, env.num_joints, generator=g) - 1)
        assert torch.isfinite(out.obs["s_r"]).all() and torch.isfinite(out.final_obs["s_r"]).all()
        assert all(torch.isfinite(r).all() for r in out.rewards.values())
        dones += int(out.dones.sum())
    after = env.counts()
    assert after["resets"] - before["resets"] == dones  # every ended episode was counted and reset
    assert after["nonfinite_actions"] == before["nonfinite_actions"]


def test_one_training_iteration_and_the_checkpoint_keeps_its_robot(env, tmp_path):
    name, out = env.robot.name, tmp_path / "run"
    small = ["--set", "network.actor_hidden=[32,32]", "--set", "network.critic_hidden=[32,32]",
             "--set", "network.mapper_hidden=[32,32]"]
    r = CliRunner().invoke(cli, ["train", "--robot", name, "--num-envs", "4", "--iterations", "1", "--out", str(out),
                                 "--quiet", *small])
    assert r.exit_code == 0, r.output
    assert f"robot {name}" in r.output
    assert json.loads((out / "config.json").read_text())["env"]["robot"] == name
    other = "go2" if name != "go2" else "aliengo"
    r = CliRunner().invoke(cli, ["export", "policy", str(out), "--out", str(tmp_path / "p.pt"), "--robot", other])
    assert r.exit_code != 0 and r.output.strip().splitlines()[-1] == f"Error: {out} was trained on {name}, not {other}"
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--robot", other, "--iterations", "2"])
    assert r.exit_code != 0 and f"{out} was trained on {name}, not {other}" in r.output


def test_a_users_description_builds_its_asset_into_the_cache(tmp_path, monkeypatch, one_torch_thread):
    """A TOML outside the package: its asset is built on first use under a name hashing TOML and URDF, then reused."""
    text = (ROBOTS_DIR / "go2.toml").read_text()
    urdf = load_robot("go2").urdf_path()
    text = re.sub(r'^name = "go2"', 'name = "my_dog"', text, flags=re.M)
    text = re.sub(r'^file = ".*"', f'file = "{urdf}"', text, flags=re.M)
    (tmp_path / "my_dog.toml").write_text(text)
    monkeypatch.setenv(ASSET_CACHE_ENV, str(tmp_path / "cache"))
    robot = env_robot(EnvConfig(robot=str(tmp_path / "my_dog.toml")))
    asset = robot.asset()
    assert asset.parent == tmp_path / "cache" and asset.name.startswith("my_dog-") and asset.suffix == ".usda"
    stamp = os.stat(asset).st_mtime_ns
    assert robot_asset(robot.description) == asset and os.stat(asset).st_mtime_ns == stamp  # reused, not rebuilt
    env = QuadrupedEnv(cfg=EnvConfig(num_envs=1, robot=str(tmp_path / "my_dog.toml")))
    out = env.step(torch.zeros(1, 12))
    assert torch.isfinite(out.obs["s_r"]).all() and not out.dones.any()
    (tmp_path / "my_dog.toml").write_text(text.replace("kp = 20.0", "kp = 25.0"))  # an edit builds a new asset
    assert robot_asset(load_robot(tmp_path / "my_dog.toml")) != asset
