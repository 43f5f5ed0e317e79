"""The asymmetric critic's input (crossloco/sim/privileged.py): the true s_r and the randomisation's samples beside
the policy input, checked against the env's own buffers and the randomisation's samples, and a training run whose
critic reads it while the policy file keeps the actor's input."""

import numpy as np
import pytest
import torch

from crossloco.learn.checkpoint import load_policy, save_policy
from crossloco.learn.runner import Runner, make_config
from crossloco.sim.privileged import PRIVILEGED, PRIVILEGED_DIM
from crossloco.sim.task import CrossLocoTask

SMALL = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))
PUSHY = dict(env__randomization__enabled=True, env__randomization__push_interval_s=(0.04, 0.04),
             env__randomization__push_velocity=(0.5, 1.0), env__randomization__latency_s=(0.005, 0.02),
             env__randomization__base_mass_kg=(-1.0, 2.0), env__randomization__base_com_m=0.02)


def test_the_critic_reads_the_true_state_and_every_sample_the_actor_cannot():
    cfg = make_config("crossloco", env__num_envs=6, network__privileged_critic=True, **PUSHY, **SMALL)
    task = CrossLocoTask(cfg)
    assert task.num_critic_obs == task.num_obs + PRIVILEGED_DIM
    g = torch.Generator().manual_seed(0)
    obs = task.observations()
    for _ in range(3):
        obs, *_ = task.step(torch.rand(6, 12, generator=g) * 2 - 1)
    critic = task.critic_observations(obs).numpy()
    env, dr = task.env, task.env.randomization
    s_r = env.obs["s_r"].numpy()
    n_s = s_r.shape[1]
    np.testing.assert_array_equal(critic[:, :n_s], s_r)  # the true s_r ...
    assert not np.allclose(obs[:, :n_s].numpy(), s_r)  # ... where the actor reads the noisy one
    np.testing.assert_array_equal(critic[:, n_s:task.num_obs], obs[:, n_s:].numpy())  # x_h and e_root as the actor's
    priv, samples = critic[:, task.num_obs:], dr.samples()
    np.testing.assert_allclose(priv[:, PRIVILEGED["friction"]][:, 0], samples["friction"], rtol=1e-6)
    gains = np.stack([samples[k].mean(axis=1) for k in ("kp_scale", "kd_scale", "effort_scale", "joint_damping")], 1)
    np.testing.assert_allclose(priv[:, PRIVILEGED["gains"]], gains, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(priv[:, PRIVILEGED["latency_s"]][:, 0], samples["latency"] * cfg.env.sim_dt, rtol=1e-6)
    np.testing.assert_allclose(priv[:, PRIVILEGED["mass_delta_kg"]][:, 0], samples["mass_delta"], rtol=1e-6)
    np.testing.assert_allclose(priv[:, PRIVILEGED["com_delta_m"]], samples["com_delta"], rtol=1e-6)
    np.testing.assert_allclose(priv[:, PRIVILEGED["push_mps"]], samples["kick"], rtol=1e-6)
    assert np.abs(samples["kick"]).max() > 0.4  # pushes every 2 steps: this step's kick is in the input
    assert len(np.unique(samples["mass_delta"])) == 6


def test_without_randomisation_the_privileged_part_is_nominal_and_off_it_is_the_policy_input():
    task = CrossLocoTask(make_config("crossloco", env__num_envs=4, network__privileged_critic=True, **SMALL))
    obs = task.observations()
    priv = task.critic_observations(obs)[:, task.num_obs:]
    torch.testing.assert_close(priv, torch.tensor([[1.0] * 4 + [0.0] * 8]).expand(4, -1))
    plain = CrossLocoTask(make_config("crossloco", env__num_envs=4, **SMALL))
    obs = plain.observations()
    assert plain.num_critic_obs == plain.num_obs and plain.critic_observations(obs) is obs


def test_a_run_with_the_privileged_critic_trains_and_ships_the_actor_alone(tmp_path):
    cfg = make_config("crossloco", env__num_envs=8, network__privileged_critic=True, **PUSHY, **SMALL)
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    row = runner.learn(2, save_interval=2)
    assert np.isfinite(row["value_loss"]) and row["iteration"] == 2
    first = runner.policy.critic[0].weight
    assert first.shape[1] == runner.task.num_obs + PRIVILEGED_DIM
    assert runner.ppo.storage.critic_obs.shape[-1] == runner.task.num_obs + PRIVILEGED_DIM
    path = save_policy(runner.state_dict(), tmp_path / "policy.pt")
    _, ac, _ = load_policy(path)
    assert ac.actor[0].weight.shape[1] == runner.task.num_obs
    obs = runner.task.observations()
    torch.testing.assert_close(ac.act_inference(obs), runner.policy.act_inference(obs))
