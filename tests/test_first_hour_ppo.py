"""The adaptive learning rate on a default-sized first update: it acts on the update's KL (checked against
torch's own Gaussian KL), it does not fall to its floor, and the first Adam step barely moves a fresh policy.

A fresh 3 x 512 policy on a default-sized rollout (32 envs x 24 steps, 238 inputs): with rsl_rl's per-mini-batch
rule the rate fell to the 1e-5 floor during the first update, on this batch as in every CPU training run."""

import math

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from crossloco.config import NetworkConfig, PPOConfig
from crossloco.learn.networks import ActorCritic
from crossloco.learn.ppo import MIN_LR, PPO

N, T, D, A = 32, 24, 238, 12


def _rollout(cfg: PPOConfig, seed: int = 0):
    """A PPO with one stored rollout of random observations and rewards, sampled from a fresh default policy."""
    torch.manual_seed(seed)
    ac = ActorCritic(D, D, A, NetworkConfig())
    ppo = PPO(ac, cfg, N, D, D, A)
    with torch.no_grad():
        for _ in range(T):
            obs = torch.randn(N, D)
            ppo.act(obs, obs)
            ppo.process_env_step(torch.randn(N), torch.zeros(N), torch.zeros(N, dtype=torch.bool))
        ppo.compute_returns(torch.randn(N, D))
    return ac, ppo


def _torch_kl(ac, storage) -> float:
    """KL(pi_old || pi) over the rollout by torch.distributions (the stored rollout survives clear())."""
    with torch.no_grad():
        ac.update_distribution(storage.obs.flatten(0, 1), normalized=True)
        old = Normal(storage.mu.flatten(0, 1), storage.sigma.flatten(0, 1))
        return float(kl_divergence(old, ac.distribution).sum(-1).mean())


def test_first_update_keeps_the_rate_off_the_floor_and_reports_the_updates_kl(one_torch_thread):
    cfg = PPOConfig()
    ac, ppo = _rollout(cfg)
    info = ppo.update()
    kl = _torch_kl(ac, ppo.storage)
    # the KL the schedule read is the update's, up to the estimate's 1e-5 inside the log (12 action dims)
    assert info["approx_kl"] == pytest.approx(kl + A * 1e-5, rel=1e-3, abs=1e-5)
    assert info["learning_rate"] > 10 * MIN_LR
    # one decision per update: as many factors 1.5 as bring a KL that scales with lr^2 back under 2 kl*
    if kl > 2 * cfg.desired_kl:
        k = min(8, math.ceil(math.log(info["approx_kl"] / (2 * cfg.desired_kl)) / math.log(2.25)))
        assert info["learning_rate"] == pytest.approx(cfg.learning_rate / 1.5**k, rel=1e-5)


@pytest.mark.parametrize("kl,factor", [(0.05, 1 / 1.5**2), (0.03, 1 / 1.5), (1.0, 1 / 1.5**5), (1e6, 1 / 1.5**8),
                                       (0.01, 1.0), (0.001, 1.5), (float("nan"), 1.0)])
def test_one_decision_per_update_cuts_as_far_as_the_kl_is_over_the_band(kl, factor):
    """0.05 is 2.5x the band's top (0.02): 1.5^2 = 2.25 < 2.5 <= 1.5^4, two factors; 1.0 is 50x: five; any more
    than 1.5^16 stops at eight. Below the band the rate rises by one factor only."""
    ppo = PPO(ActorCritic(2, 2, 1, NetworkConfig(actor_hidden=(4,), critic_hidden=(4,))),
              PPOConfig(learning_rate=1e-3, desired_kl=0.01), 2, 2, 2, 1)
    ppo.adapt_learning_rate(torch.tensor(kl), max_steps_down=8)
    assert ppo.learning_rate == pytest.approx(1e-3 * factor, rel=1e-6)
    ppo.learning_rate = 1e-3
    ppo.adapt_learning_rate(torch.tensor(kl))  # rsl_rl's single step unless asked
    assert ppo.learning_rate == pytest.approx(1e-3 * (factor if factor >= 1 else 1 / 1.5), rel=1e-6)


def test_one_adam_step_barely_moves_a_fresh_policy(one_torch_thread):
    """Adam's first step moves every parameter by ~lr; at full scale the last layer carried the hidden layers'
    change to the action mean (KL 0.04 here, 0.5 on the CPU defaults' first rollout)."""
    ac, ppo = _rollout(PPOConfig(schedule="fixed", learning_rate=1e-3, num_learning_epochs=1, num_mini_batches=1))
    assert float(ppo.storage.mu.abs().max()) < 0.05  # a fresh policy's mean is ~0 for every observation
    ppo.update()
    assert _torch_kl(ac, ppo.storage) < 0.005
