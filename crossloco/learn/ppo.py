"""PPO (Schulman et al. 2017) in rsl_rl's shape: ``act`` / ``process_env_step`` per step, then
``compute_returns`` and ``update`` per iteration (paper Algorithm 1, line "update pi and V using PPO").

Loss per mini-batch, with ratio rho = pi(a|o) / pi_old(a|o) and the advantage A normalised over the
mini-batch:

    L = -mean(min(rho A, clip(rho, 1-eps, 1+eps) A))
        + c_v mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2))
        - c_H mean(H[pi])

then one Adam step with the global gradient norm clipped at ``max_grad_norm``.

Adaptive learning rate: rsl_rl's rule (KL > 2 kl* -> lr / 1.5, KL < kl* / 2 -> lr x 1.5), applied once per
update to the update's KL, KL(pi_old || pi) of the whole rollout after the last mini-batch. rsl_rl applies it
at every mini-batch to the KL so far; that KL starts at 0 in each update and only grows, so the early
mini-batches always raise the rate and, once one step overshoots, every remaining mini-batch divides it again
although its own steps add nothing: on the CPU defaults (20 mini-batches, 192 samples each) the rate sat at
its 1e-5 floor from the first update on, with a saw-tooth inside every update.

Everything stays on the device: the schedule changes the learning rate as a device tensor that Adam reads;
``update`` syncs once, at its end, for its statistics. On one GPU the mini-batch step is replayed as a CUDA
graph (``cfg.use_cuda_graph``, crossloco/learn/cuda_graph.py).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.profiler import record_function

from crossloco.config import PPOConfig
from crossloco.core.distributed import average_gradients, global_mean_std, mean_over_ranks

from .cuda_graph import GraphedStep, graphs_usable
from .optimizer import adam, load_adam_state
from .networks import ActorCritic, bf16_autocast
from .storage import RolloutStorage

MIN_LR, MAX_LR = 1e-5, 1e-2  # bounds of rsl_rl's adaptive schedule
# an update whose KL overshoots the band cuts the rate by up to 1.5^8 = 26x at once (a 1e-3 start on the CPU
# defaults is ~15x above the rate the schedule settles at); the rate climbs back one factor 1.5 per update
MAX_STEPS_DOWN = 8


def gaussian_kl(old_mu: torch.Tensor, old_sigma: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """KL(N(old_mu, old_sigma^2) || N(mu, sigma^2)) of diagonal Gaussians, summed over the last dim (rsl_rl's
    estimate, with its 1e-5 inside the log)."""
    return (torch.log(sigma / old_sigma + 1e-5) + (old_sigma.square() + (old_mu - mu).square()) / (2.0 * sigma.square())
            - 0.5).sum(-1)


class PPO:
    """``PPO(actor_critic, cfg, num_envs, obs_dim, critic_obs_dim, action_dim, device)``; the storage holds
    ``cfg.num_steps_per_env`` steps."""

    def __init__(self, actor_critic: ActorCritic, cfg: PPOConfig | None, num_envs: int, obs_dim: int,
                 critic_obs_dim: int, action_dim: int, device="cpu"):
        self.cfg = cfg = cfg or PPOConfig()
        if cfg.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"schedule must be 'adaptive' or 'fixed', not {cfg.schedule!r}")
        self.device = torch.device(device)
        self.actor_critic = actor_critic.to(self.device)
        # the learning rate lives on the device, where the adaptive schedule sets it from the KL without a host
        # sync; the fused Adam (CPU and CUDA alike, so the tests run the training path) reads it as a tensor
        self._lr = torch.tensor(float(cfg.learning_rate), device=self.device)
        self.optimizer = adam(self.actor_critic.parameters(), self._lr)
        # for the gradient-norm statistics: the critic's share of the one global clip
        self._critic_params = list(self.actor_critic.critic.parameters())
        ids = {id(p) for p in self._critic_params}
        self._actor_params = [p for p in self.actor_critic.parameters() if id(p) not in ids]
        shared = self.actor_critic.critic_sees_actor_input  # then the critic's stored input is the actor's
        self.storage = RolloutStorage(num_envs, cfg.num_steps_per_env, obs_dim, None if shared else critic_obs_dim,
                                      action_dim, self.device)
        self._pending: tuple | None = None  # the half transition between act() and process_env_step()
        self._step = GraphedStep(self._mini_batch_step, graphs_usable(cfg.use_cuda_graph, self.device),
                                 name="PPO mini-batch step", config_key="ppo.use_cuda_graph")

    # ---- rollout -----------------------------------------------------------------------------------

    @torch.no_grad()
    def act(self, obs: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        """Sample actions (N, action_dim) for ``obs`` (N, obs_dim) and remember the transition's first
        half (V(s), log pi, mu, sigma). Updates the observation normalisers (training mode)."""
        ac = self.actor_critic
        # Normalise once, here, and store the normalised inputs (as rsl_rl's runner does): the update then
        # re-evaluates exactly the inputs the actions were sampled from. Re-normalising raw observations
        # with the statistics of the end of the rollout would shift pi_old and inflate the KL (early on,
        # when the statistics move fast, past 1 in the first update).
        obs_n = ac.normalize_obs(obs, update=True)
        # the critic's input is the actor's (ActorCritic.critic_sees_actor_input): its normalised copy too
        critic_n = obs_n if ac.critic_sees_actor_input else ac.normalize_critic_obs(critic_obs, update=True)
        ac.update_distribution(obs_n, normalized=True)
        mu, sigma = ac.action_mean, ac.action_std
        actions, log_prob = ac.sample_with_log_prob()  # mu + sigma eps: no host-side check of sigma (networks.py)
        values = ac.evaluate(critic_n, normalized=True)
        # the normalised tensors are new tensors, not views of the env's buffers (which its next step overwrites)
        self._pending = (obs_n if obs_n is not obs else obs.clone(), critic_n if critic_n is not critic_obs else critic_obs.clone(),
                         actions, values, log_prob, mu, sigma)
        return actions

    def bootstrap_time_outs(self, rewards: torch.Tensor, values: torch.Tensor, time_outs: torch.Tensor) -> torch.Tensor:
        """r + gamma V(s_t) 1[time-out], (N,): a time-out is not a terminal state of the MDP, so the return
        after it is estimated by the value. V(s_t) stands in for V(s_{t+1}) (rsl_rl's approximation:
        s_{t+1} was overwritten by the reset)."""
        return torch.addcmul(rewards, values.view(-1), time_outs.view(-1).to(values.dtype), value=self.cfg.gamma)

    def process_env_step(self, rewards: torch.Tensor, dones: torch.Tensor, time_outs: torch.Tensor | None = None) -> None:
        """Complete the transition with ``rewards`` (N,), ``dones`` (N,) (terminal or time-out, the env
        has reset) and ``time_outs`` (N,) bool, and store it. The stored reward is ``reward_scale`` times
        the env's (values and returns are in those units; the policy gradient does not depend on them)."""
        if self._pending is None:
            raise RuntimeError("process_env_step() without a preceding act()")
        obs, critic_obs, actions, values, log_prob, mu, sigma = self._pending
        rewards = rewards.detach().view(-1).to(values.dtype) * self.cfg.reward_scale  # the learner's units
        if time_outs is not None:
            rewards = self.bootstrap_time_outs(rewards, values, time_outs)
        self.storage.add(obs, critic_obs, actions, rewards, dones, values, log_prob, mu, sigma)
        self._pending = None

    @torch.no_grad()
    def add_rewards(self, rewards: torch.Tensor) -> None:
        """Add ``rewards`` (T, N) in the env's units to the stored rollout's, scaled as :meth:`process_env_step`
        scales them: a reward term scored after the rollout (r_cpd), before :meth:`compute_returns`."""
        self.storage.rewards += (rewards.view(self.storage.rewards.shape) * self.cfg.reward_scale).to(self.storage.rewards.dtype)

    @torch.no_grad()
    def compute_returns(self, last_critic_obs: torch.Tensor) -> None:
        """GAE over the stored rollout, bootstrapped with V(``last_critic_obs``) (N, critic_obs_dim)."""
        last_values = self.actor_critic.evaluate(last_critic_obs)  # current statistics, not updated
        self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam)

    # ---- update ------------------------------------------------------------------------------------

    @property
    def learning_rate(self) -> float:
        return float(self._lr)  # a host sync: read it per update, not per mini-batch

    @learning_rate.setter
    def learning_rate(self, value: float) -> None:
        self._lr.fill_(float(value))

    def adapt_learning_rate(self, kl_mean: torch.Tensor | float, max_steps_down: int = 1) -> None:
        """rsl_rl's adaptive schedule: kl > 2 kl* -> lr / 1.5 (>= 1e-5); 0 < kl < kl* / 2 -> lr * 1.5 (<= 1e-2);
        else (NaN included) unchanged. With ``max_steps_down`` > 1, a KL far above the band divides the rate by
        as many factors of 1.5 (up to that many) as bring it back into the band if the KL scales with lr^2 (the
        small-step regime): ceil(log(kl / 2 kl*) / log(1.5^2)). On the device: ``kl_mean`` may be a tensor,
        nothing waits for the host."""
        kl = torch.as_tensor(kl_mean, dtype=self._lr.dtype, device=self._lr.device)
        target, lr = self.cfg.desired_kl, self._lr
        down = torch.ceil(torch.log(kl / (2.0 * target)) / math.log(1.5**2)).clamp(1, max(1, max_steps_down))
        higher = torch.where((kl > 0.0) & (kl < 0.5 * target), (lr * 1.5).clamp(max=MAX_LR), lr)
        lr.copy_(torch.where(kl > 2.0 * target, (lr / 1.5**down).clamp(min=MIN_LR), higher))

    def _set_lr(self) -> None:
        for group in self.optimizer.param_groups:  # Adam reads the one device tensor the schedule writes
            group["lr"] = self._lr

    def update(self) -> dict[str, float]:
        """``num_learning_epochs`` x ``num_mini_batches`` PPO steps on the stored rollout, then the adaptive
        schedule on the update's KL, then clears the rollout. Returns means over the steps: value_loss,
        surrogate_loss, entropy, clip_fraction, the actor's and the critic's gradient norms before the clip
        (grad_norm_actor, grad_norm_critic); approx_kl, the KL of the update (what the schedule reads); and the
        learning rate after the update."""
        cfg = self.cfg
        sums = torch.zeros(6, device=self.device)  # value, surrogate, entropy, clip fraction, grad norms
        for idx in self.storage.mini_batch_indices(cfg.num_mini_batches, cfg.num_learning_epochs):
            sums += self._step(idx)  # the order is drawn here, outside a CUDA graph
        steps = max(cfg.num_mini_batches * cfg.num_learning_epochs, 1)
        with record_function("ppo.kl_schedule"):  # the named ranges: bench_update --breakdown
            kl = mean_over_ranks(self.rollout_kl())  # the same rate on every rank
            if cfg.schedule == "adaptive" and cfg.desired_kl is not None:
                self.adapt_learning_rate(kl, max_steps_down=MAX_STEPS_DOWN)
        self.storage.clear()
        with record_function("ppo.host_sync"):
            *means, kl, lr = torch.cat([sums / steps, kl.view(1), self._lr.view(1)]).tolist()  # the update's one sync
        keys = ("value_loss", "surrogate_loss", "entropy", "clip_fraction", "grad_norm_actor", "grad_norm_critic")
        return {**dict(zip(keys, means)), "approx_kl": kl, "learning_rate": lr}

    @torch.no_grad()
    def rollout_kl(self) -> torch.Tensor:
        """Mean KL(pi_old || pi) over the stored rollout, pi_old as sampled and pi the current policy (a device
        scalar); in mini-batch-sized chunks, so memory stays that of one mini-batch. Draws no random numbers."""
        st, ac = self.storage, self.actor_critic
        obs, mu_old, sigma_old = (x.flatten(0, 1) for x in (st.obs, st.mu, st.sigma))
        total = torch.zeros((), device=self.device)
        chunk = -(-len(obs) // max(self.cfg.num_mini_batches, 1))
        for lo in range(0, len(obs), chunk):
            ac.update_distribution(obs[lo:lo + chunk], normalized=True)  # reads the normalisers, never updates them
            total += gaussian_kl(mu_old[lo:lo + chunk], sigma_old[lo:lo + chunk], ac.action_mean, ac.action_std).sum()
        ac.distribution = None
        return total / max(len(obs), 1)

    def _mini_batch_step(self, idx: torch.Tensor) -> torch.Tensor:
        """One PPO step on the stored transitions ``idx`` (B,): the loss above, backward, the clip, Adam.
        Returns (6,): value loss, surrogate, entropy, clip fraction, actor and critic gradient norms. Its parts are
        named profiler ranges (``ppo.*``: benchmarks/bench_update.py --breakdown)."""
        cfg, ac = self.cfg, self.actor_critic
        with record_function("ppo.gather"):
            mb = self.storage.mini_batch(idx)
        with record_function("ppo.forward_loss"):
            loss, value_loss, surrogate, entropy, ratio = self._loss(mb)
        with record_function("ppo.backward"):
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            average_gradients(ac.parameters())  # data-parallel: the mean over ranks, before clipping
        with record_function("ppo.clip_adam"):
            with torch.no_grad():  # the two networks' norms, and from them the global one the clip uses
                g_actor, g_critic = (nn.utils.get_total_norm([p.grad for p in ps if p.grad is not None])
                                     for ps in (self._actor_params, self._critic_params))
                nn.utils.clip_grads_with_norm_(ac.parameters(), cfg.max_grad_norm, torch.hypot(g_actor, g_critic))
            self.optimizer.step()
        # drop the distribution: it would keep this step's autograd graph, and with it the parameters' gradient
        # accumulators and the stream they were made on, alive into the next step (a capture then fails)
        ac.distribution = None
        with torch.no_grad():
            clip_frac = ((ratio - 1.0).abs() > cfg.clip_param).float().mean()
            return torch.stack([value_loss, surrogate, entropy, clip_frac, g_actor, g_critic]).detach()

    def _loss(self, mb) -> tuple[torch.Tensor, ...]:
        """The mini-batch ``mb``'s loss (module docstring) and its parts: (loss, value loss, surrogate, mean entropy,
        the ratios rho (B,))."""
        cfg, ac = self.cfg, self.actor_critic
        # re-evaluation: reads the normalisers, never updates them (see networks.py)
        with bf16_autocast(self.cfg.amp, self.device):
            ac.update_distribution(mb.obs, normalized=True)  # the stored inputs are normalised (see act)
            values = ac.evaluate(mb.critic_obs, normalized=True).float()
        ac.update_distribution_from(ac.action_mean.float())  # the distribution's math in fp32
        log_prob = ac.get_actions_log_prob(mb.actions)
        entropy = ac.entropy.mean()

        adv = mb.advantages.view(-1)
        adv_mean, adv_std = global_mean_std(adv)
        adv = (adv - adv_mean) / (adv_std + 1e-8)
        ratio = torch.exp(log_prob - mb.old_actions_log_prob.view(-1))
        surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - cfg.clip_param, 1.0 + cfg.clip_param)).mean()

        if cfg.use_clipped_value_loss:
            values_clipped = mb.values + (values - mb.values).clamp(-cfg.clip_param, cfg.clip_param)
            value_loss = torch.max((values - mb.returns).square(), (values_clipped - mb.returns).square()).mean()
        else:
            value_loss = (values - mb.returns).square().mean()
        loss = surrogate + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy
        return loss, value_loss, surrogate, entropy, ratio

    # ---- checkpoints -------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Actor-critic (with normaliser statistics), Adam state and the current learning rate."""
        return {
            "actor_critic": self.actor_critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "learning_rate": self.learning_rate,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor_critic.load_state_dict(state["actor_critic"])
        load_adam_state(self.optimizer, state["optimizer"])  # new Adam state tensors: a captured step is stale
        self._step.reset()
        self.learning_rate = float(state["learning_rate"])
        self._set_lr()  # the loaded param groups carry a copy of the rate; point them back at the schedule's

