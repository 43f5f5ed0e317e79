"""Networks: an MLP builder, rsl_rl's running observation normaliser, and the PPO actor-critic.

The actor-critic follows rsl_rl's ``ActorCritic``: an MLP policy mean with a learned,
state-independent std, an MLP critic, and the distribution kept on the module between calls
(``act`` then ``get_actions_log_prob`` / ``action_mean`` / ``entropy``).

Inputs (paper Sec. 4.3): the actor sees o = [s_r, x_h], robot state s_r (N, 47) and human feature
x_h (N, 188); the critic may see more (asymmetric), hence two input sizes.

Normaliser rule (why: PPO's ratio pi/pi_old must compare the same function of the observations, so
the statistics must not drift while the update re-evaluates the batch, and deployment must be
deterministic). The running statistics are updated only by calls that pass ``update_normalizer=True``
while the module is in training mode: :meth:`ActorCritic.act` does (rollouts); :meth:`PPO.act
<crossloco.learn.ppo.PPO.act>` also passes it to :meth:`ActorCritic.evaluate`. Everything else only reads
them: :meth:`ActorCritic.update_distribution` and :meth:`ActorCritic.evaluate` by default (the PPO
update's re-evaluation), :meth:`ActorCritic.act_inference` (deployment) and ``eval()`` mode.
"""

from __future__ import annotations

import contextlib
import math

import torch
from torch import nn
from torch.distributions import Normal

from crossloco.config import NetworkConfig
from crossloco.core.distributed import global_moments

_ACTIVATIONS = {
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "selu": nn.SELU,
    "lrelu": nn.LeakyReLU,
    "tanh": nn.Tanh,
    "sigmoid": nn.Sigmoid,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
}


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation: str = "elu") -> nn.Sequential:
    """Linear -> act -> ... -> Linear: ``len(hidden)`` hidden layers, a linear output layer."""
    try:
        act = _ACTIVATIONS[activation.lower()]
    except KeyError:
        raise ValueError(f"unknown activation {activation!r}; one of {sorted(_ACTIVATIONS)}") from None
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for d_in, d_out in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(d_in, d_out), act()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return nn.Sequential(*layers)


class EmpiricalNormalization(nn.Module):
    """y = (x - mean) / (std + eps) with running mean / var over every sample seen (rsl_rl's).

    Merging a batch of n samples (mean m_b, biased var v_b) into (mean m, var v, count c):
    c' = c + n, rate = n / c', m' = m + rate (m_b - m), v' = v + rate (v_b - v + (m_b - m)(m_b - m')),
    which equals the biased variance of all samples so far. Statistics are buffers, so they are saved
    in ``state_dict`` and move with ``.to(device)``; updates are in place, so no host sync and they are
    safe under ``torch.inference_mode``.
    """

    def __init__(self, shape: int | tuple[int, ...], eps: float = 1e-2):
        super().__init__()
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        self.eps = eps
        self.register_buffer("mean", torch.zeros(1, *shape))
        self.register_buffer("var", torch.ones(1, *shape))
        self.register_buffer("std", torch.ones(1, *shape))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` (B, *shape); in training mode, first merge ``x`` into the statistics."""
        if self.training:
            self.update(x)
        return self.normalize(x)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise with the current statistics, never updating them."""
        return (x - self.mean) / (self.std + self.eps)

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        """x = y (std + eps) + mean: back to raw units."""
        return y * (self.std + self.eps) + self.mean

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the batch ``x`` (B, *shape) into the running statistics (in place, on the device)."""
        x = x.reshape(-1, *self.mean.shape[1:]).to(self.mean.dtype)
        n = x.shape[0]
        if n == 0:
            return
        var_b, mean_b = torch.var_mean(x, dim=0, unbiased=False, keepdim=True)  # one pass over the batch
        n, mean_b, var_b = global_moments(n, mean_b, var_b)  # every rank's batch (data-parallel training)
        self.count += n
        rate = n / self.count  # a device tensor: no host sync
        delta = mean_b - self.mean
        # the merge above as lerps (m + rate (t - m)): each op is a kernel of the rollout's graph, so the merge is
        # written in few of them
        self.mean.lerp_(mean_b, rate)
        self.var.lerp_(torch.addcmul(var_b, delta, mean_b - self.mean), rate)
        torch.sqrt(self.var, out=self.std)


def action_noise(stochastic: bool, device, seed: int = 0) -> torch.Generator | None:
    """The generator :meth:`ActorCritic.act_inference` samples pi with (``stochastic``), else None: the mean."""
    return torch.Generator(device=torch.device(device)).manual_seed(seed) if stochastic else None


def bf16_autocast(mode: str, device: torch.device):
    """The context for an update's network passes: bf16 autocast if ``mode == "bf16"`` on CUDA, else a no-op."""
    if mode == "bf16" and torch.device(device).type == "cuda":
        # no weight-cast cache: each weight is cast once per pass anyway, and a CUDA graph capture needs it off
        return torch.autocast("cuda", dtype=torch.bfloat16, cache_enabled=False)
    return contextlib.nullcontext()


def _normalizer(dim: int, enabled: bool) -> EmpiricalNormalization | None:
    return EmpiricalNormalization(dim) if enabled else None


# The actor's output layer starts with its (PyTorch default) weights x 0.01 and zero bias, as Andrychowicz et al.
# recommend ("What Matters in On-Policy RL?", ICLR 2021): the first action means are ~0 for every observation,
# and the first Adam steps (each parameter moves by ~lr, whatever its gradient) reach the action mean through a
# small layer. At full scale one step at lr 1e-3 moved the 3 x 512 policy by KL 0.5 on the CPU defaults, and the
# first update by KL 1.6 (0.05 with this gain).
ACTOR_OUTPUT_GAIN = 0.01


class ActorCritic(nn.Module):
    """Gaussian policy pi(a | o) = N(mu(o), diag(sigma^2)) and value function V(o_c).

    ``ActorCritic(num_obs, num_critic_obs, num_actions, cfg)``: actor ``cfg.actor_hidden``, critic
    ``cfg.critic_hidden`` (3 x 512 ELU by default, paper Sec. 4.3), the actor's last layer scaled by
    :data:`ACTOR_OUTPUT_GAIN`. sigma is state independent and learned as log sigma (init log
    ``cfg.init_noise_std``): rsl_rl's plain std parameter can be pushed below zero by a large step, which makes
    the distribution invalid; log sigma cannot.
    """

    def __init__(self, num_obs: int, num_critic_obs: int, num_actions: int, cfg: NetworkConfig | None = None):
        super().__init__()
        cfg = cfg or NetworkConfig()
        self.actor = mlp(num_obs, tuple(cfg.actor_hidden), num_actions, cfg.activation)
        with torch.no_grad():  # see ACTOR_OUTPUT_GAIN
            self.actor[-1].weight.mul_(ACTOR_OUTPUT_GAIN)
            self.actor[-1].bias.zero_()
        self.critic = mlp(num_critic_obs, tuple(cfg.critic_hidden), 1, cfg.activation)
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(cfg.init_noise_std)))
        self.obs_normalizer = _normalizer(num_obs, cfg.normalize_observations)
        # Without a privileged critic the critic's input is the actor's (Task.critic_observations), so both see the
        # same statistics: one normaliser under both names (state_dict keeps both keys, as files written with two
        # identical copies have), updated once per batch, not twice.
        self.critic_sees_actor_input = not cfg.privileged_critic and num_critic_obs == num_obs
        self.critic_obs_normalizer = (self.obs_normalizer if self.critic_sees_actor_input
                                      else _normalizer(num_critic_obs, cfg.normalize_observations))
        self.distribution: Normal | None = None

    def _normalize(self, norm: EmpiricalNormalization | None, x: torch.Tensor, update: bool) -> torch.Tensor:
        if norm is None:
            return x
        if update and self.training:
            norm.update(x)
        return norm.normalize(x)

    @property
    def std(self) -> torch.Tensor:
        """sigma (num_actions,)."""
        return self.log_std.exp()

    def normalize_obs(self, obs: torch.Tensor, update: bool = False) -> torch.Tensor:
        """The actor's input normalisation (updating the statistics if ``update`` in training mode)."""
        return self._normalize(self.obs_normalizer, obs, update)

    def normalize_critic_obs(self, critic_obs: torch.Tensor, update: bool = False) -> torch.Tensor:
        """The critic's input normalisation. A shared normaliser (:attr:`critic_sees_actor_input`) is never updated here:
        :meth:`normalize_obs` merged the same batch into it."""
        return self._normalize(self.critic_obs_normalizer, critic_obs, update and not self.critic_sees_actor_input)

    def update_distribution(self, obs: torch.Tensor, update_normalizer: bool = False, normalized: bool = False) -> None:
        """Set ``self.distribution`` = pi(. | obs) for ``obs`` (N, num_obs) (already normalised if ``normalized``)."""
        mean = self.actor(obs if normalized else self._normalize(self.obs_normalizer, obs, update_normalizer))
        # validate_args=False: validation checks scale > 0 on the host, a sync every step
        self.distribution = Normal(mean, self.std.expand_as(mean), validate_args=False)

    def update_distribution_from(self, mean: torch.Tensor) -> None:
        """Set ``self.distribution`` = N(mean, sigma^2) for a given action mean (N, num_actions)."""
        self.distribution = Normal(mean, self.std.expand_as(mean), validate_args=False)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Sample a ~ pi(. | obs), (N, num_actions); the rollout call, so it updates the normaliser."""
        self.update_distribution(obs, update_normalizer=True)
        # rsample (mu + sigma eps), not sample(): torch.normal(mu, sigma) checks sigma >= 0 on the host
        with torch.no_grad():
            return self.distribution.rsample()

    def sample_with_log_prob(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(a, log pi(a | o)) for a ~ pi(. | o) of the last distribution, (N, num_actions) and (N,).

        a = mu + sigma eps with eps ~ N(0, I), and log pi(a | o) = -|eps|^2 / 2 - sum_j log sigma_j - (d / 2) log 2 pi:
        the Gaussian's log-density at a, from eps itself rather than from a (the same number as
        ``get_actions_log_prob(a)`` in half the kernels of a rollout step)."""
        mu = self.distribution.mean
        eps = torch.empty_like(mu).normal_()  # Normal.rsample's draw: a seed gives the same actions as rsample()
        actions = torch.addcmul(mu, self.distribution.stddev, eps)
        log_norm = 0.5 * mu.shape[-1] * math.log(2.0 * math.pi)
        log_prob = torch.add(-log_norm - self.log_std.sum(), eps.square().sum(dim=-1), alpha=-0.5)
        return actions, log_prob

    def act_inference(self, obs: torch.Tensor, noise: torch.Generator | None = None) -> torch.Tensor:
        """The policy mean mu(obs), (N, num_actions), for deployment; statistics untouched. With a ``noise``
        generator (:func:`action_noise`): a sample mu + sigma eps, eps ~ N(0, I) from it, i.e. pi as in training,
        reproducibly."""
        mu = self.actor(self._normalize(self.obs_normalizer, obs, False))
        if noise is None:
            return mu
        return mu + self.std * torch.randn(mu.shape, generator=noise, device=mu.device, dtype=mu.dtype)

    def evaluate(self, critic_obs: torch.Tensor, update_normalizer: bool = False, normalized: bool = False) -> torch.Tensor:
        """V(critic_obs), (N, 1) (``critic_obs`` already normalised if ``normalized``)."""
        if not normalized:
            critic_obs = self.normalize_critic_obs(critic_obs, update_normalizer)
        return self.critic(critic_obs)

    def get_actions_log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a | o) of the last distribution, summed over action dims: (N,)."""
        return self.distribution.log_prob(actions).sum(dim=-1)

    @property
    def action_mean(self) -> torch.Tensor:
        return self.distribution.mean

    @property
    def action_std(self) -> torch.Tensor:
        return self.distribution.stddev

    @property
    def entropy(self) -> torch.Tensor:
        """H[pi(. | o)] per sample, (N,)."""
        return self.distribution.entropy().sum(dim=-1)
