# SPDX-License-Identifier: BSD-3-Clause
"""PPO, its rollout storage and the actor-critic: GAE against a reference, the adaptive learning-rate
schedule, the normaliser rules, exact resume, and learning on two small problems with known optima."""

import copy

import numpy as np
import pytest
import torch

from crossloco.config import NetworkConfig, PPOConfig, override
from crossloco.learn.networks import ActorCritic, EmpiricalNormalization, action_noise, mlp
from crossloco.learn.ppo import PPO
from crossloco.learn.storage import RolloutStorage

SMALL = NetworkConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), init_noise_std=1.0)  # σ0 = 1: the cases' arithmetic


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ---- networks --------------------------------------------------------------------------------------


def test_mlp_layers():
    net = mlp(5, (7, 9), 3, "elu")
    kinds = [type(m).__name__ for m in net]
    assert kinds == ["Linear", "ELU", "Linear", "ELU", "Linear"]
    assert net(torch.zeros(4, 5)).shape == (4, 3)
    with pytest.raises(ValueError):
        mlp(5, (7,), 3, "nope")


def test_normalizer_matches_numpy_over_concatenated_batches():
    rng = np.random.default_rng(0)
    scale = np.array([0.1, 1.0, 10.0, 3.0])
    offset = np.array([-5.0, 0.0, 2.0, 100.0])
    batches = [rng.normal(size=(n, 4)) * scale + offset for n in (1, 7, 300, 64)]
    norm = EmpiricalNormalization(4)
    for b in batches:
        norm(torch.tensor(b, dtype=torch.float32))  # training mode: forward updates
    allx = np.concatenate(batches)
    assert int(norm.count) == len(allx)
    np.testing.assert_allclose(norm.mean.numpy()[0], allx.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy()[0], allx.var(0), rtol=1e-4)
    np.testing.assert_allclose(norm.std.numpy()[0], allx.std(0), rtol=1e-4)
    x = torch.tensor(batches[2], dtype=torch.float32)
    expected = (batches[2] - allx.mean(0)) / (allx.std(0) + 1e-2)
    np.testing.assert_allclose(norm.normalize(x).numpy(), expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(norm.inverse(norm.normalize(x)), x, rtol=1e-5, atol=1e-4)
    assert {"mean", "var", "std", "count"} <= set(norm.state_dict())

    # frozen when not training, and normalize() never updates
    before = copy.deepcopy(norm.state_dict())
    norm.eval()
    y = norm(x + 50.0)
    norm.normalize(x * 3.0)
    for k, v in norm.state_dict().items():
        assert torch.equal(v, before[k]), k
    torch.testing.assert_close(y, norm.normalize(x + 50.0))


def test_actor_critic_shapes_and_log_prob():
    torch.manual_seed(0)
    ac = ActorCritic(6, 8, 3, override(SMALL, init_noise_std=0.7))
    obs = torch.randn(5, 6)
    a = ac.act(obs)
    assert a.shape == (5, 3) and ac.evaluate(torch.randn(5, 8)).shape == (5, 1)
    torch.testing.assert_close(ac.action_std, torch.full((5, 3), 0.7))
    mu, sigma = ac.action_mean, ac.action_std
    ref = (-((a - mu) ** 2) / (2 * sigma**2) - torch.log(sigma) - 0.5 * np.log(2 * np.pi)).sum(-1)
    torch.testing.assert_close(ac.get_actions_log_prob(a), ref)
    torch.testing.assert_close(ac.entropy, (0.5 + 0.5 * np.log(2 * np.pi) + torch.log(sigma)).sum(-1))
    torch.testing.assert_close(ac.act_inference(obs), mu)
    # with a noise generator: mu + sigma eps, eps the generator's own normal draws (the same seed, the same sample)
    eps = torch.randn(5, 3, generator=torch.Generator().manual_seed(4))
    torch.testing.assert_close(ac.act_inference(obs, action_noise(True, "cpu", seed=4)), mu + 0.7 * eps)
    assert action_noise(False, "cpu") is None


def test_sample_with_log_prob_is_rsample_and_the_gaussian_density():
    ac = ActorCritic(6, 8, 3, override(SMALL, init_noise_std=0.7))
    with torch.no_grad():
        ac.log_std.copy_(torch.log(torch.tensor([0.3, 0.7, 1.9])))
    ac.update_distribution(torch.randn(5, 6))
    torch.manual_seed(11)
    a, log_prob = ac.sample_with_log_prob()
    torch.manual_seed(11)
    torch.testing.assert_close(a, ac.distribution.rsample())  # the same draw from the same seed
    mu, sigma = ac.action_mean.double(), ac.action_std.double()
    ref = (-((a.double() - mu) ** 2) / (2 * sigma**2) - torch.log(sigma) - 0.5 * np.log(2 * np.pi)).sum(-1)
    assert log_prob.shape == (5,)
    torch.testing.assert_close(log_prob.double(), ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(log_prob, ac.get_actions_log_prob(a), rtol=1e-5, atol=1e-5)


def test_the_critic_shares_the_actors_normaliser_when_it_sees_the_actors_input():
    torch.manual_seed(0)
    ac = ActorCritic(3, 3, 2, SMALL)
    assert ac.critic_sees_actor_input and ac.critic_obs_normalizer is ac.obs_normalizer
    assert not ActorCritic(3, 3, 2, override(SMALL, privileged_critic=True)).critic_sees_actor_input
    assert not ActorCritic(3, 4, 2, SMALL).critic_sees_actor_input
    ppo = PPO(ac, PPOConfig(num_steps_per_env=2), 10, 3, 3, 2)
    batches = [torch.randn(10, 3) * torch.tensor([0.5, 2.0, 8.0]) + 3 for _ in range(2)]
    for obs in batches:
        ppo.act(obs, obs)
        ppo.process_env_step(torch.randn(10), torch.zeros(10, dtype=torch.bool), torch.zeros(10, dtype=torch.bool))
    allx = torch.cat(batches).numpy()
    assert int(ac.obs_normalizer.count) == 20  # each batch merged once, not once per network
    np.testing.assert_allclose(ac.obs_normalizer.mean.numpy()[0], allx.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ac.obs_normalizer.var.numpy()[0], allx.var(0), rtol=1e-4)
    assert ppo.storage.critic_obs is ppo.storage.obs  # the critic's input, stored once
    mb = ppo.storage.mini_batch(torch.arange(10, 20))  # the second step: normalised with the final statistics
    assert mb.critic_obs is mb.obs
    torch.testing.assert_close(mb.obs, ac.normalize_obs(batches[1]))
    # the file keeps both names, so files with two separate (identical) copies load, and so do these
    state = ac.state_dict()
    torch.testing.assert_close(state["critic_obs_normalizer.mean"], state["obs_normalizer.mean"])
    fresh = ActorCritic(3, 3, 2, SMALL)
    fresh.load_state_dict({k: v.clone() for k, v in state.items()})
    torch.testing.assert_close(fresh.obs_normalizer.var, ac.obs_normalizer.var)


def test_actor_critic_normalizer_rule():
    """Rollouts (act, PPO.act) update the statistics; re-evaluation, inference and eval mode do not."""
    torch.manual_seed(0)
    ac = ActorCritic(3, 4, 2, SMALL)
    obs, cobs = torch.randn(10, 3) + 5, torch.randn(10, 4) - 5
    ac.update_distribution(obs)
    ac.evaluate(cobs)
    ac.act_inference(obs)
    assert int(ac.obs_normalizer.count) == 0 and int(ac.critic_obs_normalizer.count) == 0
    ac.act(obs)
    assert int(ac.obs_normalizer.count) == 10 and int(ac.critic_obs_normalizer.count) == 0
    ac.eval()
    ac.act(obs)
    ac.evaluate(cobs, update_normalizer=True)
    assert int(ac.obs_normalizer.count) == 10 and int(ac.critic_obs_normalizer.count) == 0
    ac.train()

    ppo = PPO(ac, PPOConfig(num_steps_per_env=2, num_mini_batches=2, num_learning_epochs=2), 10, 3, 4, 2)
    for _ in range(2):
        ppo.act(obs, cobs)
        ppo.process_env_step(torch.randn(10), torch.zeros(10, dtype=torch.bool), torch.zeros(10, dtype=torch.bool))
    assert int(ac.obs_normalizer.count) == 30 and int(ac.critic_obs_normalizer.count) == 20
    ppo.compute_returns(cobs)
    stats = copy.deepcopy({k: v for k, v in ac.state_dict().items() if "normalizer" in k})
    ppo.update()
    for k, v in stats.items():
        assert torch.equal(ac.state_dict()[k], v), k

    off = ActorCritic(3, 4, 2, override(SMALL, normalize_observations=False))
    assert off.obs_normalizer is None and off.act(obs).shape == (10, 2)


# ---- storage ---------------------------------------------------------------------------------------


def gae_reference(rewards, values, dones, last_values, gamma, lam):
    """A_t = sum_l (gamma lam)^l delta_{t+l}, summed forwards and stopped after the first done at or
    after t; delta_k bootstraps V(s_{k+1}) unless step k was done. Returns (advantages, returns)."""
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for n in range(N):
        for t in range(T):
            total, coef = 0.0, 1.0
            for k in range(t, T):
                next_v = last_values[n] if k == T - 1 else values[k + 1, n]
                delta = rewards[k, n] + (0.0 if dones[k, n] else gamma * next_v) - values[k, n]
                total += coef * delta
                if dones[k, n]:
                    break
                coef *= gamma * lam
            adv[t, n] = total
    return adv, adv + values


def fill(storage, rng, dones=None):
    T, N = storage.num_steps, storage.num_envs
    data = {
        "rewards": rng.normal(size=(T, N)),
        "values": rng.normal(size=(T, N)),
        "dones": rng.random((T, N)) < 0.25 if dones is None else dones,
    }
    f = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    for t in range(T):
        storage.add(
            obs=f(rng.normal(size=(N, storage.obs.shape[-1]))),
            critic_obs=f(rng.normal(size=(N, storage.critic_obs.shape[-1]))),
            actions=f(rng.normal(size=(N, storage.actions.shape[-1]))),
            rewards=f(data["rewards"][t]),
            dones=torch.tensor(data["dones"][t]),
            values=f(data["values"][t]).view(-1, 1),
            actions_log_prob=f(rng.normal(size=N)),
            mu=f(rng.normal(size=(N, storage.mu.shape[-1]))),
            sigma=f(rng.uniform(0.5, 1.5, size=(N, storage.sigma.shape[-1]))),
        )
    return data


@pytest.mark.parametrize("gamma,lam", [(0.99, 0.95), (0.9, 1.0), (0.5, 0.0)])
def test_gae_matches_reference(gamma, lam):
    rng = np.random.default_rng(1)
    T, N = 11, 6
    st = RolloutStorage(N, T, 3, 4, 2)
    dones = rng.random((T, N)) < 0.25
    dones[3, 0] = dones[T - 1, 1] = True  # a done mid-rollout and one at the last step
    dones[:, 2] = False  # an env that never ends
    data = fill(st, rng, dones)
    last = rng.normal(size=N)
    st.compute_returns(torch.tensor(last, dtype=torch.float32), gamma, lam)
    adv, ret = gae_reference(data["rewards"], data["values"].astype(np.float32), dones, last, gamma, lam)
    np.testing.assert_allclose(st.advantages[..., 0].numpy(), adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(st.returns[..., 0].numpy(), ret, rtol=1e-5, atol=1e-5)
    with pytest.raises(RuntimeError):
        fill(st, rng)  # full


def test_mini_batches_cover_every_transition_once_per_epoch():
    T, N = 4, 6
    st = RolloutStorage(N, T, 1, 1, 1)
    ids = torch.arange(T * N, dtype=torch.float32).view(T, N, 1)
    st.obs.copy_(ids)
    st.actions.copy_(ids * 10)
    st.step = T
    batches = list(st.mini_batch_generator(num_mini_batches=3, num_epochs=2))
    assert len(batches) == 6 and all(b.obs.shape == (8, 1) and b.advantages.shape == (8, 1) for b in batches)
    for epoch in (batches[:3], batches[3:]):
        seen = torch.cat([b.obs.view(-1) for b in epoch])
        assert sorted(seen.tolist()) == list(range(T * N))
    for b in batches:  # fields of one transition stay together
        torch.testing.assert_close(b.actions, b.obs * 10)
    assert not torch.equal(batches[0].obs, batches[3].obs)  # a fresh order per epoch


@pytest.mark.parametrize("scale", [1.0, 0.02])
def test_time_outs_bootstrap_the_value_after_the_reward_scale(scale):
    """Stored reward = reward_scale r + gamma V(s_t) 1[time-out]: the scale applies to the env's reward, not to
    the bootstrapped value (already in the learner's units)."""
    torch.manual_seed(0)
    ac = ActorCritic(2, 2, 1, SMALL)
    ppo = PPO(ac, PPOConfig(num_steps_per_env=1, gamma=0.9, reward_scale=scale), 4, 2, 2, 1)
    obs = torch.randn(4, 2)
    ppo.act(obs, obs)
    values = ac.evaluate(obs).view(-1)  # V(s_t), as act() computed it
    rewards = torch.tensor([1.0, 2.0, 3.0, 4.0])
    time_outs = torch.tensor([False, True, False, True])
    ppo.process_env_step(rewards, time_outs | torch.tensor([True, False, False, False]), time_outs)
    expected = scale * rewards + 0.9 * values * time_outs.float()
    torch.testing.assert_close(ppo.storage.rewards[0, :, 0], expected)
    assert ppo.storage.dones[0, :, 0].tolist() == [1.0, 1.0, 0.0, 1.0]


def test_gradient_norms_are_reported_per_network():
    """grad_norm_critic is the value loss's gradient alone (0 without it); grad_norm_actor matches the
    surrogate's gradient computed here by hand for the first mini-batch of a one-step update."""
    torch.manual_seed(0)
    obs = torch.randn(64, 3)
    for coef in (0.0, 1.0):
        ac = ActorCritic(3, 3, 2, SMALL)
        ref = copy.deepcopy(ac)
        ppo = PPO(ac, PPOConfig(num_steps_per_env=1, num_learning_epochs=1, num_mini_batches=1, value_loss_coef=coef,
                                entropy_coef=0.0, schedule="fixed"), 64, 3, 3, 2)
        ppo.act(obs, obs)
        ppo.process_env_step(torch.randn(64), torch.ones(64, dtype=torch.bool))
        ppo.compute_returns(obs)
        (mb,) = list(ppo.storage.mini_batch_generator(1, 1))
        info = ppo.update()
        ref.update_distribution(mb.obs, normalized=True)
        adv = mb.advantages.view(-1)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = torch.exp(ref.get_actions_log_prob(mb.actions) - mb.old_actions_log_prob.view(-1))
        surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(0.8, 1.2)).mean()
        grads = torch.autograd.grad(surrogate, [p for n, p in ref.named_parameters() if not n.startswith("critic")],
                                    allow_unused=True)
        want = torch.sqrt(sum((g.square().sum() for g in grads if g is not None), torch.tensor(0.0)))
        assert info["grad_norm_actor"] == pytest.approx(want.item(), rel=1e-4)
        if coef == 0.0:
            assert info["grad_norm_critic"] == 0.0
        else:
            assert info["grad_norm_critic"] > 0.0


# ---- adaptive schedule -----------------------------------------------------------------------------


def test_adapt_learning_rate_rule():
    ppo = PPO(ActorCritic(2, 2, 1, SMALL), PPOConfig(learning_rate=1e-3, desired_kl=0.01), 2, 2, 2, 1)
    ppo.adapt_learning_rate(0.05)
    assert ppo.learning_rate == pytest.approx(1e-3 / 1.5)
    ppo.adapt_learning_rate(0.01)  # inside [kl*/2, 2 kl*]: unchanged
    assert ppo.learning_rate == pytest.approx(1e-3 / 1.5)
    ppo.adapt_learning_rate(0.001)
    assert ppo.learning_rate == pytest.approx(1e-3)
    ppo.adapt_learning_rate(0.0)  # exactly zero: rsl_rl leaves it
    assert ppo.learning_rate == pytest.approx(1e-3)
    for _ in range(50):
        ppo.adapt_learning_rate(1.0)
    assert ppo.learning_rate == pytest.approx(1e-5, rel=1e-6)  # the floor (a float32 device tensor)
    ppo.adapt_learning_rate(torch.tensor(float("nan")))  # a device tensor, as update() passes it; NaN: unchanged
    assert ppo.learning_rate == pytest.approx(1e-5, rel=1e-6)
    for _ in range(50):
        ppo.adapt_learning_rate(torch.tensor(1e-4))
    assert ppo.learning_rate == pytest.approx(1e-2, rel=1e-6)  # the ceiling
    assert all(float(g["lr"]) == ppo.learning_rate for g in ppo.optimizer.param_groups)


def test_adam_reads_the_schedules_rate_also_after_a_checkpoint_load():
    """The rate is one device tensor shared with Adam's param groups; a loaded optimizer state must not leave a
    stale copy behind (the update would then run at the checkpoint's rate forever)."""
    cfg = PPOConfig(learning_rate=1e-3, desired_kl=0.01)
    a = PPO(ActorCritic(2, 2, 1, SMALL), cfg, 2, 2, 2, 1)
    a.adapt_learning_rate(1.0)
    b = PPO(ActorCritic(2, 2, 1, SMALL), cfg, 2, 2, 2, 1)
    b.load_state_dict(a.state_dict())
    assert b.learning_rate == pytest.approx(1e-3 / 1.5)
    b.adapt_learning_rate(1.0)
    assert all(g["lr"] is b._lr for g in b.optimizer.param_groups)
    assert float(b.optimizer.param_groups[0]["lr"]) == pytest.approx(1e-3 / 1.5**2)


@pytest.mark.parametrize("offset,factor", [(1.0, 1 / 1.5**5), (0.1, 1.0), (0.01, 1.5)])
def test_update_adapts_learning_rate_to_constructed_kl(offset, factor):
    """Old means shifted by ``offset`` from the current policy (sigma = 1, 2 action dims) give
    KL = 2 offset^2 / 2 = offset^2: 1 (> 2 kl*), 0.01 (= kl*), 1e-4 (< kl*/2). Zero advantages and
    entropy bonus keep the actor still, so the KL stays the constructed one over both mini-batches. The schedule
    decides once per update: KL 1 is 50x the band's top, so ceil(log 50 / log 2.25) = 5 factors of 1.5 down; a
    KL below the band raises the rate by one factor."""
    torch.manual_seed(0)
    N, T = 8, 4
    ac = ActorCritic(3, 3, 2, SMALL)
    cfg = PPOConfig(num_steps_per_env=T, num_learning_epochs=1, num_mini_batches=2, entropy_coef=0.0,
                    learning_rate=1e-3, desired_kl=0.01)
    ppo = PPO(ac, cfg, N, 3, 3, 2)
    for _ in range(T):
        obs = ac.normalize_obs(torch.randn(N, 3))  # the storage holds normalised inputs (see PPO.act)
        ac.update_distribution(obs, normalized=True)
        mu, sigma = ac.action_mean.detach(), ac.action_std.detach()
        ppo.storage.add(obs, obs, torch.randn(N, 2), torch.zeros(N), torch.zeros(N), torch.zeros(N),
                        torch.zeros(N), mu + offset, sigma)
    info = ppo.update()
    # + 2e-5: the estimate's log(sigma / sigma_old + 1e-5), once per action dim
    assert info["approx_kl"] == pytest.approx(offset**2 + 2e-5, rel=1e-3)
    assert ppo.learning_rate == pytest.approx(1e-3 * factor)
    assert info["learning_rate"] == ppo.learning_rate

    fixed = PPO(ActorCritic(3, 3, 2, SMALL), override(cfg, schedule="fixed"), N, 3, 3, 2)
    fixed.storage = ppo.storage
    ppo.storage.step = T
    fixed.update()
    assert fixed.learning_rate == pytest.approx(1e-3, rel=1e-7)  # unchanged (a float32 device tensor)


# ---- learning --------------------------------------------------------------------------------------


def bandit_reward(actions, targets):
    return -(actions - targets).square().sum(-1)


def test_ppo_learns_bandit():
    """One-step episodes: obs = target ~ U[-1, 1]^2, r = -||a - target||^2, optimum 0 (a = target)."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    N, T = 256, 8
    ac = ActorCritic(2, 2, 2, SMALL)
    ppo = PPO(ac, PPOConfig(num_steps_per_env=T), N, 2, 2, 2)
    draw = lambda: torch.rand(N, 2, generator=g) * 2 - 1  # noqa: E731
    done = torch.ones(N, dtype=torch.bool)
    targets, history = draw(), []
    for _ in range(40):
        rewards = []
        with torch.inference_mode():  # the rollout as a runner would run it
            for _ in range(T):
                r = bandit_reward(ppo.act(targets, targets), targets)
                rewards.append(r.mean())
                targets = draw()
                ppo.process_env_step(r, done, ~done)
            ppo.compute_returns(targets)
        info = ppo.update()
        history.append(torch.stack(rewards).mean().item())
    assert set(info) == {"value_loss", "surrogate_loss", "entropy", "approx_kl", "clip_fraction", "learning_rate",
                         "grad_norm_actor", "grad_norm_critic"}
    assert history[0] < -2.0  # sigma = 1 on 2 dims alone costs 2
    assert history[-1] > -0.1, history
    with torch.no_grad():
        test_targets = torch.rand(4096, 2, generator=g) * 2 - 1
        greedy = bandit_reward(ac.act_inference(test_targets), test_targets).mean().item()
    assert greedy > -0.01, greedy


def test_ppo_learns_point_mass():
    """x' = x + 0.25 clip(a, -1, 1), r = -||x'||^2, x0 ~ U[-1, 1]^2, 20-step episodes ended by time-outs
    (bootstrapped). The optimum is the greedy controller a = clip(-x / 0.25): full speed to the origin."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    N, T, L = 128, 16, 20
    ac = ActorCritic(2, 2, 2, override(SMALL, init_noise_std=0.5))
    # rewards here are O(1) already: unscaled (the default x 0.02 is for the env's returns of ~140); it passed on
    # 12 of 12 seeds so, on 10 of 12 with the scale
    ppo = PPO(ac, PPOConfig(num_steps_per_env=T, reward_scale=1.0), N, 2, 2, 2)
    reset = lambda n: torch.rand(n, 2, generator=g) * 2 - 1  # noqa: E731
    move = lambda x, a: x + 0.25 * a.clamp(-1, 1)  # noqa: E731

    def episode_reward(policy):
        x, total = reset(4096), 0.0
        for _ in range(L):
            x = move(x, policy(x))
            total += -x.square().sum(-1).mean().item()
        return total / L

    optimum = episode_reward(lambda x: -x / 0.25)
    with torch.no_grad():
        start = episode_reward(ac.act_inference)
    x, age = reset(N), torch.zeros(N, dtype=torch.long)
    for _ in range(30):
        with torch.inference_mode():
            for _ in range(T):
                x = move(x, ppo.act(x, x))
                r = -x.square().sum(-1)
                age += 1
                time_out = age >= L
                x = torch.where(time_out[:, None], reset(N), x)
                age = torch.where(time_out, 0, age)
                ppo.process_env_step(r, time_out, time_out)
            ppo.compute_returns(x)
        ppo.update()
    with torch.no_grad():
        final = episode_reward(ac.act_inference)
    assert start < optimum - 0.2, (start, optimum)
    assert final > optimum - 0.004, (final, optimum)


# ---- checkpoints -----------------------------------------------------------------------------------


def test_state_dict_resume_is_exact():
    rng = np.random.default_rng(3)
    N, T = 8, 6
    cfg = PPOConfig(num_steps_per_env=T)

    def one_iteration(ppo, seed):
        torch.manual_seed(seed)
        obs = torch.tensor(rng.normal(size=(T, N, 4)), dtype=torch.float32)
        for t in range(T):
            a = ppo.act(obs[t], obs[t])
            ppo.process_env_step(-(a**2).sum(-1), torch.zeros(N, dtype=torch.bool), torch.zeros(N, dtype=torch.bool))
        ppo.compute_returns(obs[-1])
        return ppo.update()

    torch.manual_seed(0)
    a = PPO(ActorCritic(4, 4, 2, SMALL), cfg, N, 4, 4, 2)
    one_iteration(a, 1)
    saved = copy.deepcopy(a.state_dict())
    assert saved["learning_rate"] != cfg.learning_rate  # the schedule moved it: resume must restore it
    torch.manual_seed(123)
    b = PPO(ActorCritic(4, 4, 2, SMALL), cfg, N, 4, 4, 2)
    b.load_state_dict(saved)
    assert b.learning_rate == a.learning_rate and b.optimizer.param_groups[0]["lr"] == a.learning_rate

    state = rng.bit_generator.state
    info_a = one_iteration(a, 2)
    rng.bit_generator.state = state
    info_b = one_iteration(b, 2)
    assert info_a == info_b
    for (k, va), vb in zip(a.actor_critic.state_dict().items(), b.actor_critic.state_dict().values()):
        assert torch.equal(va, vb), k
