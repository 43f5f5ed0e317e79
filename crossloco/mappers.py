"""R2H and H2R mappers, the correspondence reward and the mapper loss (paper Sec. 4.2, Eqs. 5-7).

    mu_r2h: p_r (N, 17) -> p_h (N, 23)    robot pose -> human pose (mean of q_r2h(p_h | p_r))
    mu_h2r: p_h (N, 23) -> p_r (N, 17)    human pose -> robot pose (mean of q_h2r(p_r | p_h))

    L_r2r = E ||p_h - mu_r2h(p_r)||^2 + E ||p_r - mu_h2r(mu_r2h(p_r))||^2            (mapper loss, crossloco)
    r_cpd = exp(-||p_h - mu_r2h(p_r)||^2 - ||p_r - mu_h2r(mu_r2h(p_r))||^2)          (crossloco)

    The R2H-only ablation (paper Sec. 5.1) removes the cycle from both:
    L_r2h = E ||p_h - mu_r2h(p_r)||^2,  r_cpd = exp(-||p_h - mu_r2h(p_r)||^2); mu_h2r is not trained.

Normalised pose space. Every norm above is taken after mapping each pose to
z = standardise(p) / sqrt(D), D = 23 (human) or 17 (robot), with a running per-dimension
:class:`~crossloco.networks.EmpiricalNormalization`. So ||z - z_hat||^2 is the *mean* squared
standardised error over the D dimensions, and a mapper that only predicts the mean pose scores ~1 per
term (r_cpd ~ exp(-2) in crossloco mode, exp(-1) in r2h-only; exactly mean_d var_d / (std_d + eps)^2,
so a dimension whose std is not large against eps = 1e-2 counts for less). Why: in raw units the poses mix metres
(root height) with quaternion components and joint angles, so a squared distance would weigh them
arbitrarily; standardising alone would leave a sum over 23 + 17 = 40 unit-variance dims, whose exp()
is ~exp(-40) = 0 for any mapper that is not yet good, giving the policy no gradient of reward to follow.
The networks read and predict standardised poses; the 1/sqrt(D) is applied in the distance.

The normaliser statistics update only in :meth:`MapperTrainer.update` (from the iteration's pairs);
the reward and the loss only read them.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import MapperConfig, NetworkConfig
from .cuda_graph import GraphedStep, adam, graphs_usable, load_adam_state
from .distributed import average_gradients
from .networks import EmpiricalNormalization, bf16_autocast, mlp

HUMAN_POSE_DIM = 23
ROBOT_POSE_DIM = 17
CPD_MODES = ("crossloco", "r2h-only")


class Mappers(nn.Module):
    """``Mappers(cfg: NetworkConfig, human_dim=23, robot_dim=17)``: ``r2h`` and ``h2r`` MLPs
    (``cfg.mapper_hidden``, ``cfg.mapper_activation``: 3 x 512 ReLU) on standardised poses, and the
    pose normalisers ``norm_h`` / ``norm_r``."""

    def __init__(self, cfg: NetworkConfig | None = None, human_dim: int = HUMAN_POSE_DIM, robot_dim: int = ROBOT_POSE_DIM):
        super().__init__()
        cfg = cfg or NetworkConfig()
        self.human_dim, self.robot_dim = human_dim, robot_dim
        self.r2h = mlp(robot_dim, tuple(cfg.mapper_hidden), human_dim, cfg.mapper_activation)
        self.h2r = mlp(human_dim, tuple(cfg.mapper_hidden), robot_dim, cfg.mapper_activation)
        self.norm_h = EmpiricalNormalization(human_dim)
        self.norm_r = EmpiricalNormalization(robot_dim)

    def update_normalizers(self, p_h: torch.Tensor, p_r: torch.Tensor) -> None:
        """Merge p_h (M, 23) and p_r (M, 17) into the running pose statistics."""
        self.norm_h.update(p_h)
        self.norm_r.update(p_r)

    def errors(self, p_h: torch.Tensor, p_r: torch.Tensor, cycle: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Per-sample squared errors in the normalised space, each (N,):
        e_r2h = ||z_h - mu_r2h(z_r)||^2 and e_cycle = ||z_r - mu_h2r(mu_r2h(z_r))||^2 (None if not ``cycle``)."""
        y_h = self.norm_h.normalize(p_h)  # standardised, unit variance per dim
        y_r = self.norm_r.normalize(p_r)
        y_h_hat = self.r2h(y_r)
        e_r2h = (y_h - y_h_hat).square().mean(dim=-1)  # mean over D = ||(.) / sqrt(D)||^2
        if not cycle:
            return e_r2h, None
        e_cycle = (y_r - self.h2r(y_h_hat)).square().mean(dim=-1)
        return e_r2h, e_cycle

    @torch.no_grad()
    def correspondence_reward(self, p_h: torch.Tensor, p_r: torch.Tensor, mode: str = "crossloco",
                              return_terms: bool = False):
        """r_cpd (N,) for human pose p_h (N, 23) and robot pose p_r (N, 17).

        ``mode`` "crossloco": exp(-e_r2h - e_cycle); "r2h-only": exp(-e_r2h). With ``return_terms``,
        returns ``(r_cpd, {"err_r2h": (N,), "err_cycle": (N,)})`` (both terms in either mode, for logging).
        """
        if mode not in CPD_MODES:
            raise ValueError(f"mode must be one of {CPD_MODES}, not {mode!r}")
        crossloco = mode == "crossloco"
        e_r2h, e_cycle = self.errors(p_h, p_r, cycle=crossloco or return_terms)
        r_cpd = torch.exp(-(e_r2h + e_cycle)) if crossloco else torch.exp(-e_r2h)
        if return_terms:
            return r_cpd, {"err_r2h": e_r2h, "err_cycle": e_cycle}
        return r_cpd

    def loss(self, p_h: torch.Tensor, p_r: torch.Tensor, mode: str = "crossloco") -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The mapper loss for p_h (M, 23), p_r (M, 17). ``mode`` "crossloco": L_r2r = mean_batch(e_r2h + e_cycle);
        the cycle term's gradient reaches both mappers (the paper minimises L_r2r over q_r2h and q_h2r jointly).
        "r2h-only": mean_batch(e_r2h) alone; e_cycle is still measured (no gradient) for the logs.
        Returns ``(loss, {"loss_r2h", "loss_cycle"})``, the parts detached."""
        if mode not in CPD_MODES:
            raise ValueError(f"mode must be one of {CPD_MODES}, not {mode!r}")
        e_r2h, e_cycle = self.errors(p_h, p_r)
        loss_r2h, loss_cycle = e_r2h.mean(), e_cycle.mean()
        loss = loss_r2h + loss_cycle if mode == "crossloco" else loss_r2h
        return loss, {"loss_r2h": loss_r2h.detach(), "loss_cycle": loss_cycle.detach()}

    @torch.no_grad()
    def map_r2h(self, p_r: torch.Tensor) -> torch.Tensor:
        """mu_r2h in raw units: p_r (N, 17) -> p_h (N, 23) (for inspection and plots)."""
        return self.norm_h.inverse(self.r2h(self.norm_r.normalize(p_r)))

    @torch.no_grad()
    def map_h2r(self, p_h: torch.Tensor) -> torch.Tensor:
        """mu_h2r in raw units: p_h (N, 23) -> p_r (N, 17)."""
        return self.norm_r.inverse(self.h2r(self.norm_h.normalize(p_h)))


class MapperTrainer:
    """Supervised training of the mappers on L_r2r (Algorithm 1: after each PPO update, on the iteration's pairs;
    ``cfg.cpd_mode`` "r2h-only": on L_r2h, R2H alone). ``MapperTrainer(mappers, cfg: MapperConfig)``; Adam at
    ``cfg.learning_rate``."""

    def __init__(self, mappers: Mappers, cfg: MapperConfig | None = None):
        self.mappers = mappers
        self.cfg = cfg = cfg or MapperConfig()
        self.optimizer = adam(mappers.parameters(), cfg.learning_rate)
        device = next(mappers.parameters()).device
        self._step = GraphedStep(self._mini_batch_step, graphs_usable(cfg.use_cuda_graph, device),
                                 name="mapper step", config_key="mapper.use_cuda_graph")
        self._pairs: tuple[torch.Tensor, torch.Tensor] | None = None  # (M, 23), (M, 17): the batch the step reads

    def update(self, p_h: torch.Tensor, p_r: torch.Tensor) -> dict[str, float]:
        """Merge the batch into the pose normalisers, then ``num_epochs`` x ``num_mini_batches`` Adam steps
        on L_r2r over random mini-batches of p_h (M, 23), p_r (M, 17). Returns the mean loss_r2h and
        loss_cycle over the steps (an upper-bias estimate of the final loss, as the mappers improve)."""
        self.stage(p_h, p_r)
        loss_r2h, loss_cycle = self.fit().tolist()
        return {"loss_r2h": loss_r2h, "loss_cycle": loss_cycle}

    def stage(self, p_h: torch.Tensor, p_r: torch.Tensor) -> None:
        """The first half of :meth:`update`: merge the batch into the normalisers and copy it into the trainer's
        own buffers, so the caller's may be overwritten as soon as these copies have run."""
        mappers = self.mappers
        p_h, p_r = p_h.detach().reshape(-1, mappers.human_dim), p_r.detach().reshape(-1, mappers.robot_dim)
        num = p_h.shape[0]
        if p_r.shape[0] != num:
            raise ValueError(f"{num} human poses but {p_r.shape[0]} robot poses")
        if num // self.cfg.num_mini_batches == 0:
            raise ValueError(f"{self.cfg.num_mini_batches} mini-batches for {num} pairs")
        mappers.update_normalizers(p_h, p_r)
        # the step reads the pairs from buffers of its own, which a CUDA graph replay finds at the same address
        if self._pairs is None or self._pairs[0].shape != p_h.shape or self._pairs[0].device != p_h.device:
            self._pairs = (torch.empty_like(p_h), torch.empty_like(p_r))
            self._step.reset()
        self._pairs[0].copy_(p_h)
        self._pairs[1].copy_(p_r)

    def fit(self) -> torch.Tensor:
        """The second half of :meth:`update`: the Adam steps on the staged pairs. Returns (2,) on the device, the
        mean loss_r2h and loss_cycle, without a host sync (so it can run on a stream of its own)."""
        cfg = self.cfg
        num = self._pairs[0].shape[0]
        size = num // cfg.num_mini_batches
        sums = torch.zeros(2, device=self._pairs[0].device)
        for _ in range(cfg.num_epochs):
            order = torch.randperm(num, device=sums.device)  # drawn here, outside a CUDA graph
            for i in range(cfg.num_mini_batches):
                sums += self._step(order[i * size : (i + 1) * size])
        return sums / (cfg.num_epochs * cfg.num_mini_batches)

    def _mini_batch_step(self, idx: torch.Tensor) -> torch.Tensor:
        """One Adam step on L_r2r over the pairs ``idx`` (B,); returns (2,): loss_r2h, loss_cycle."""
        cfg, mappers = self.cfg, self.mappers
        p_h, p_r = self._pairs
        with bf16_autocast(cfg.amp, p_h.device):
            loss, parts = mappers.loss(p_h[idx], p_r[idx], cfg.cpd_mode)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        average_gradients(mappers.parameters())  # data-parallel: the mean over ranks, before clipping
        nn.utils.clip_grad_norm_(mappers.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        return torch.stack([parts["loss_r2h"], parts["loss_cycle"]])

    def state_dict(self) -> dict:
        """Mapper weights with the pose statistics, and the Adam state."""
        return {"mappers": self.mappers.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.mappers.load_state_dict(state["mappers"])
        load_adam_state(self.optimizer, state["optimizer"])  # new Adam state tensors: a captured step is stale
        self._step.reset()
