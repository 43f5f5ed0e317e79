"""Rollout storage for PPO: T steps x N envs of transitions, preallocated on the device (rsl_rl's shape).

Layout: every field is (T, N, ...) with T = ``num_steps`` and N = ``num_envs``; scalars per transition
(rewards, dones, values, log-probs, returns, advantages) are (T, N, 1). ``add`` copies into row
``self.step`` without leaving the device. Time-outs are not handled here: the caller bootstraps them by
adding gamma V(s_t) to the reward (:meth:`crossloco.learn.ppo.PPO.process_env_step`), and marks them done,
which cuts the bootstrap below as for any terminal step. A lost step (:meth:`RolloutStorage.drop`: the solver
overflowed or the state went non-finite) is cut there too, as a truncation at its start state, and no mini-batch
holds it.
"""

from __future__ import annotations

from typing import Iterator, NamedTuple

import torch


def stand_ins(kept: torch.Tensor) -> torch.Tensor:
    """For flat samples ``kept`` (M,) bool: the index each one is read from, itself where kept, else a kept one (the
    (k mod m)-th of the m kept, in order), so that a batch gathered through it holds no dropped sample and keeps its
    size (no host sync: a CUDA graph replays it). Nothing kept: every index is itself."""
    k = torch.arange(kept.numel(), device=kept.device)
    order = torch.argsort((~kept).to(torch.uint8), stable=True)  # the kept ones first, in their order
    count = kept.sum()
    return torch.where(kept | (count == 0), k, order[k % count.clamp(min=1)])


class MiniBatch(NamedTuple):
    """A flat mini-batch of B transitions."""

    obs: torch.Tensor  # (B, obs_dim)
    critic_obs: torch.Tensor  # (B, critic_obs_dim)
    actions: torch.Tensor  # (B, action_dim)
    values: torch.Tensor  # (B, 1) V_old(s) at collection time
    advantages: torch.Tensor  # (B, 1) GAE A_t
    returns: torch.Tensor  # (B, 1) R_t = A_t + V_old(s_t)
    old_actions_log_prob: torch.Tensor  # (B, 1)
    old_mu: torch.Tensor  # (B, action_dim)
    old_sigma: torch.Tensor  # (B, action_dim)


class RolloutStorage:
    """``RolloutStorage(num_envs, num_steps, obs_dim, critic_obs_dim, action_dim, device)``. ``critic_obs_dim=None``:
    the critic's input is the actor's (:attr:`ActorCritic.critic_sees_actor_input`), so ``critic_obs`` is ``obs``
    itself, stored and gathered once."""

    def __init__(self, num_envs: int, num_steps: int, obs_dim: int, critic_obs_dim: int | None, action_dim: int,
                 device="cpu"):
        self.num_envs, self.num_steps, self.device = num_envs, num_steps, torch.device(device)

        def buf(*shape):
            return torch.zeros(num_steps, num_envs, *shape, device=self.device)

        self.obs = buf(obs_dim)
        self.critic_obs = self.obs if critic_obs_dim is None else buf(critic_obs_dim)
        self.actions = buf(action_dim)
        self.rewards = buf(1)
        self.dones = buf(1)  # 1.0 where the episode ended after this step (terminal or time-out)
        self.values = buf(1)
        self.actions_log_prob = buf(1)
        self.mu = buf(action_dim)
        self.sigma = buf(action_dim)
        self.returns = buf(1)
        self.advantages = buf(1)
        self.lost = torch.zeros(num_steps, num_envs, dtype=torch.bool, device=self.device)  # see drop()
        self._stand_in = torch.arange(num_steps * num_envs, device=self.device)  # compute_returns sets it
        self.step = 0

    def add(self, obs, critic_obs, actions, rewards, dones, values, actions_log_prob, mu, sigma) -> None:
        """Store one transition of every env: (N, dim) tensors, scalars as (N,) or (N, 1). With ``critic_obs`` stored
        as ``obs`` (``critic_obs_dim=None``) the ``critic_obs`` given is not stored: it is the same input."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call clear() first")
        t = self.step
        self.obs[t].copy_(obs)
        if self.critic_obs is not self.obs:
            self.critic_obs[t].copy_(critic_obs)
        self.actions[t].copy_(actions)
        self.rewards[t].copy_(rewards.view(-1, 1))
        self.dones[t].copy_(dones.view(-1, 1))  # bool -> float by copy_
        self.values[t].copy_(values.view(-1, 1))
        self.actions_log_prob[t].copy_(actions_log_prob.view(-1, 1))
        self.mu[t].copy_(mu)
        self.sigma[t].copy_(sigma)
        self.step += 1

    def clear(self) -> None:
        self.step = 0
        self.lost.zero_()

    def drop(self, lost: torch.Tensor) -> None:
        """Keep the transitions ``lost`` (T, N) bool out of the update: steps whose outcome is not physics (the solver
        dropped constraint rows, or the state went non-finite; the env reset them). Each becomes a truncation at its
        start state (:meth:`compute_returns`: return V(s_t), advantage 0, nothing flows back through its reward), and
        the mini-batches read a kept transition in its place (:func:`stand_ins`). Call before compute_returns."""
        self.lost.copy_(lost)

    @torch.no_grad()
    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """GAE (Schulman et al. 2016), backwards over t = T-1 .. 0 with nonterminal_t = 1 - done_t:

        delta_t = r_t + gamma nonterminal_t V(s_{t+1}) - V(s_t)
        A_t     = delta_t + gamma lam nonterminal_t A_{t+1}
        R_t     = A_t + V(s_t)

        V(s_T) = ``last_values`` (N, 1) or (N,). A done at t means s_{t+1} is the next episode's first
        state (the env has reset), so neither the value nor the advantage flows back across it.
        """
        lost = self.lost[..., None]
        self.rewards.copy_(torch.where(lost, self.values, self.rewards))  # r_t = V(s_t) and done: A_t = 0
        self.dones.masked_fill_(lost, 1.0)
        self._stand_in = stand_ins(~self.lost.flatten())
        advantage = torch.zeros_like(self.values[0])
        next_values = last_values.view(-1, 1)
        for t in reversed(range(self.num_steps)):
            nonterminal = 1.0 - self.dones[t]
            delta = self.rewards[t] + gamma * nonterminal * next_values - self.values[t]
            advantage = delta + gamma * lam * nonterminal * advantage
            self.returns[t] = advantage + self.values[t]
            next_values = self.values[t]
        self.advantages.copy_(self.returns - self.values)

    def mini_batch_indices(self, num_mini_batches: int, num_epochs: int) -> Iterator[torch.Tensor]:
        """``num_epochs`` passes over the T*N transitions, each in a fresh random order, split into
        ``num_mini_batches`` index tensors of (T*N) // num_mini_batches each (a remainder is left out); a lost
        transition's place is taken by a kept one (:meth:`drop`)."""
        batch_size = self.num_steps * self.num_envs
        mini_batch_size = batch_size // num_mini_batches
        if mini_batch_size == 0:
            raise ValueError(f"{num_mini_batches} mini-batches for {batch_size} transitions")
        for _ in range(num_epochs):
            order = self._stand_in[torch.randperm(batch_size, device=self.device)]
            for i in range(num_mini_batches):
                yield order[i * mini_batch_size : (i + 1) * mini_batch_size]

    def mini_batch(self, idx: torch.Tensor) -> MiniBatch:
        """The transitions at flat indices ``idx`` (B,) into the T*N of the rollout (t * N + env)."""
        obs = self.obs.flatten(0, 1)[idx]
        critic_obs = obs if self.critic_obs is self.obs else self.critic_obs.flatten(0, 1)[idx]
        fields = (self.actions, self.values, self.advantages, self.returns, self.actions_log_prob, self.mu, self.sigma)
        return MiniBatch(obs, critic_obs, *(x.flatten(0, 1)[idx] for x in fields))

    def mini_batch_generator(self, num_mini_batches: int, num_epochs: int) -> Iterator[MiniBatch]:
        """The mini-batches of :meth:`mini_batch_indices`."""
        for idx in self.mini_batch_indices(num_mini_batches, num_epochs):
            yield self.mini_batch(idx)
