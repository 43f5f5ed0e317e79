"""R2H and H2R mappers, the correspondence reward and the mapper loss (paper Sec. 4.2, Eqs. 6-8).

    mu_r2h: p_r (N, 17) -> p_h (N, 23)    robot pose -> human pose (mean of q_r2h(p_h | p_r))
    mu_h2r: p_h (N, 23) -> p_r (N, 17)    human pose -> robot pose (mean of q_h2r(p_r | p_h))

    e_r2h   = ||p_h - mu_r2h(p_r)||^2           L_r2h = E[e_r2h]               (Eq. 6, R2H's loss)
    e_cycle = ||p_r - mu_h2r(mu_r2h(p_r))||^2   L_r2r = L_r2h + E[e_cycle]     (Eq. 7, the mapper loss)
    r_cpd   = exp(-e_r2h - e_cycle)                                            (Eq. 8, the correspondence reward)

The cycle term's weight lambda (``MapperConfig.cycle_weight``) scales it in the reward alone, r_cpd = exp(-e_r2h -
lambda e_cycle): lambda = 1 is Eq. 8, lambda = 0 R2H-only's reward with CrossLoco's mapper training. Evaluation
always scores Eq. 8 as written (lambda = 1), so ACR does not move with the knob it measures.

Where the cycle loss's gradient goes (``MapperConfig.cycle_gradient``):

* "stop", the authors' released code: R2H is trained on L_r2h alone and H2R on
  ||p_r - mu_h2r(sg(mu_r2h(p_r)))||^2, sg the stop-gradient. The cycle then measures how much of p_r the human
  pose that R2H predicts explains: robot motion that no human motion causes (many robot poses mapped onto one
  human pose) cannot be reconstructed and lowers r_cpd, which is what the paper adds H2R for.
* "joint", the paper's argmin over q_r2h and q_h2r together: the cycle's gradient reaches R2H as well, which
  then learns to hide p_r in its 23 outputs so that H2R decodes it, and exp(-e_cycle) stays near 1 for any
  robot motion (docs/architecture.md, "The correspondence reward r_cpd").

The R2H-only ablation (paper Sec. 5.1) removes the cycle from the reward, r_cpd = exp(-e_r2h), and from R2H's
loss. Its H2R is still trained, on the stop-gradient cycle, as a measurement only: evaluation scores ACR with
the full Eq. 8 for every method (:data:`ACR_MODE`).

The distance (``MapperConfig.pose_distance``):

* "standardized" (the default): every pose is standardised per dimension by a running
  :class:`~crossloco.learn.networks.EmpiricalNormalization` and the squared error is the *mean* over its D dimensions
  (D = 23 human, 17 robot), i.e. ||z - z_hat||^2 with z = standardise(p) / sqrt(D). A mapper that only predicts the
  mean pose scores ~1 per term (r_cpd ~ exp(-2) in crossloco mode, exp(-1) in r2h-only), a perfect one 0. The 1/D
  acts as a temperature: a plain sum of the 23 + 17 standardised errors gives exp(-40) ~ 0 for any mapper not yet
  good, and in raw units (metres, quaternion components, radians) the pose variances are small and uneven, so a
  mean predictor already scores about exp(-0.75) and the joint angles outweigh the root (docs/architecture.md).
* "raw": Eqs. 6-8 as written, the plain sum of squared errors in raw units (preset ``crossloco-paper``).

The networks read and predict standardised poses in either case. The normaliser statistics update only in
:meth:`MapperTrainer.update` (from the iteration's pairs); the reward and the loss only read them.
"""

from __future__ import annotations

import torch
from torch import nn

from crossloco.config import CPD_MODES, CYCLE_GRADIENTS, POSE_DISTANCES, MapperConfig, NetworkConfig
from crossloco.core.distributed import average_gradients
from crossloco.motion.human import P_H_DIM
from crossloco.sim.layout import P_R_DIM

from .cuda_graph import GraphedStep, graphs_usable
from .optimizer import adam, load_adam_state
from .networks import EmpiricalNormalization, bf16_autocast, mlp

ACR_MODE = "crossloco"  # ACR scores every method with the full Eq. 8, whatever its reward


class Mappers(nn.Module):
    """``Mappers(cfg: NetworkConfig, human_dim=23, robot_dim=17, pose_distance="standardized")``: ``r2h`` and
    ``h2r`` MLPs (``cfg.mapper_hidden``, ``cfg.mapper_activation``: 3 x 512 ReLU) on standardised poses, and the
    pose normalisers ``norm_h`` / ``norm_r``. ``pose_distance``: how errors are measured (:data:`POSE_DISTANCES`)."""

    def __init__(self, cfg: NetworkConfig | None = None, human_dim: int = P_H_DIM, robot_dim: int = P_R_DIM,
                 pose_distance: str = "standardized"):
        super().__init__()
        cfg = cfg or NetworkConfig()
        if pose_distance not in POSE_DISTANCES:
            raise ValueError(f"pose_distance must be one of {POSE_DISTANCES}, not {pose_distance!r}")
        self.human_dim, self.robot_dim, self.pose_distance = human_dim, robot_dim, pose_distance
        self.r2h = mlp(robot_dim, tuple(cfg.mapper_hidden), human_dim, cfg.mapper_activation)
        self.h2r = mlp(human_dim, tuple(cfg.mapper_hidden), robot_dim, cfg.mapper_activation)
        self.norm_h = EmpiricalNormalization(human_dim)
        self.norm_r = EmpiricalNormalization(robot_dim)

    def update_normalizers(self, p_h: torch.Tensor, p_r: torch.Tensor) -> None:
        """Merge p_h (M, 23) and p_r (M, 17) into the running pose statistics."""
        self.norm_h.update(p_h)
        self.norm_r.update(p_r)

    def errors(self, p_h: torch.Tensor, p_r: torch.Tensor, cycle: bool = True,
               stop_cycle_gradient: bool = False) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Per-sample squared errors, each (N,), in the mappers' ``pose_distance``: e_r2h = ||p_h - mu_r2h(p_r)||^2
        and e_cycle = ||p_r - mu_h2r(mu_r2h(p_r))||^2 (None if not ``cycle``). ``stop_cycle_gradient``: H2R reads
        sg(mu_r2h(p_r)), so e_cycle's gradient reaches H2R only."""
        y_h = self.norm_h.normalize(p_h)  # standardised, unit variance per dim
        y_r = self.norm_r.normalize(p_r)
        y_h_hat = self.r2h(y_r)
        e_r2h = self._distance(y_h, y_h_hat, self.norm_h)
        if not cycle:
            return e_r2h, None
        y_r_cycle = self.h2r(y_h_hat.detach() if stop_cycle_gradient else y_h_hat)
        return e_r2h, self._distance(y_r, y_r_cycle, self.norm_r)

    def _distance(self, y: torch.Tensor, y_hat: torch.Tensor, norm: EmpiricalNormalization) -> torch.Tensor:
        """||p - p_hat||^2 of standardised poses y, y_hat (N, D): the mean over D of the standardised errors, or
        ("raw") the sum over D in raw units, p - p_hat = (y - y_hat) (std + eps)."""
        if self.pose_distance == "raw":
            return ((y - y_hat) * (norm.std + norm.eps)).square().sum(dim=-1)
        return (y - y_hat).square().mean(dim=-1)

    @torch.no_grad()
    def correspondence_reward(self, p_h: torch.Tensor, p_r: torch.Tensor, mode: str = "crossloco",
                              return_terms: bool = False, cycle_weight: float = 1.0):
        """r_cpd (N,) for human pose p_h (N, 23) and robot pose p_r (N, 17).

        ``mode`` "crossloco": exp(-e_r2h - lambda e_cycle), lambda = ``cycle_weight``; "r2h-only": exp(-e_r2h). With ``return_terms``,
        returns ``(r_cpd, {"err_r2h": (N,), "err_cycle": (N,)})`` (both terms in either mode, for logging).
        """
        if mode not in CPD_MODES:
            raise ValueError(f"mode must be one of {CPD_MODES}, not {mode!r}")
        crossloco = mode == "crossloco"
        e_r2h, e_cycle = self.errors(p_h, p_r, cycle=crossloco or return_terms)
        r_cpd = torch.exp(-(e_r2h + cycle_weight * e_cycle)) if crossloco else torch.exp(-e_r2h)
        if return_terms:
            return r_cpd, {"err_r2h": e_r2h, "err_cycle": e_cycle}
        return r_cpd

    def loss(self, p_h: torch.Tensor, p_r: torch.Tensor, mode: str = "crossloco",
             cycle_gradient: str = "stop") -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The mapper loss L_r2r = mean_batch(e_r2h) + mean_batch(e_cycle) (Eq. 7) for p_h (M, 23), p_r (M, 17).
        ``cycle_gradient`` "stop": e_cycle's gradient reaches H2R only, so R2H minimises L_r2h alone (the authors'
        code); "joint": it reaches both mappers. ``mode`` "r2h-only" always stops it: H2R is then a measurement
        (for ACR) that never shapes R2H. Returns ``(loss, {"loss_r2h", "loss_cycle"})``, the parts detached."""
        if mode not in CPD_MODES:
            raise ValueError(f"mode must be one of {CPD_MODES}, not {mode!r}")
        if cycle_gradient not in CYCLE_GRADIENTS:
            raise ValueError(f"cycle_gradient must be one of {CYCLE_GRADIENTS}, not {cycle_gradient!r}")
        stop = cycle_gradient == "stop" or mode == "r2h-only"
        e_r2h, e_cycle = self.errors(p_h, p_r, stop_cycle_gradient=stop)
        loss_r2h, loss_cycle = e_r2h.mean(), e_cycle.mean()
        return loss_r2h + loss_cycle, {"loss_r2h": loss_r2h.detach(), "loss_cycle": loss_cycle.detach()}

    @torch.no_grad()
    def map_r2h(self, p_r: torch.Tensor) -> torch.Tensor:
        """mu_r2h in raw units: p_r (N, 17) -> p_h (N, 23) (for inspection and plots)."""
        return self.norm_h.inverse(self.r2h(self.norm_r.normalize(p_r)))

    @torch.no_grad()
    def map_h2r(self, p_h: torch.Tensor) -> torch.Tensor:
        """mu_h2r in raw units: p_h (N, 23) -> p_r (N, 17)."""
        return self.norm_r.inverse(self.h2r(self.norm_h.normalize(p_h)))


class MapperTrainer:
    """Supervised training of the mappers on L_r2r (Algorithm 1: after each PPO update, on the iteration's pairs),
    the cycle's gradient routed by ``cfg.cycle_gradient`` (:meth:`Mappers.loss`). ``MapperTrainer(mappers, cfg:
    MapperConfig)``; Adam at ``cfg.learning_rate``, gradients clipped per mapper."""

    def __init__(self, mappers: Mappers, cfg: MapperConfig | None = None):
        self.mappers = mappers
        self.cfg = cfg = cfg or MapperConfig()
        if cfg.cpd_mode not in CPD_MODES or cfg.cycle_gradient not in CYCLE_GRADIENTS:
            raise ValueError(f"mapper.cpd_mode must be one of {CPD_MODES} and mapper.cycle_gradient one of "
                             f"{CYCLE_GRADIENTS}, not {cfg.cpd_mode!r} and {cfg.cycle_gradient!r}")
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
            loss, parts = mappers.loss(p_h[idx], p_r[idx], cfg.cpd_mode, cfg.cycle_gradient)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        average_gradients(mappers.parameters())  # data-parallel: the mean over ranks, before clipping
        for net in (mappers.r2h, mappers.h2r):  # each its own norm: two losses, as two optimisers would see them
            nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        return torch.stack([parts["loss_r2h"], parts["loss_cycle"]])

    def state_dict(self) -> dict:
        """Mapper weights with the pose statistics, and the Adam state."""
        return {"mappers": self.mappers.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.mappers.load_state_dict(state["mappers"])
        load_adam_state(self.optimizer, state["optimizer"])  # new Adam state tensors: a captured step is stale
        self._step.reset()


def score_pairs(mappers: Mappers, p_h: torch.Tensor, p_r: torch.Tensor, mode: str, return_terms: bool = False,
                cycle_weight: float = 1.0):
    """r_cpd (Eq. 8, the cycle term weighted by ``cycle_weight``) of pairs p_h (..., 23), p_r (..., 17) with
    ``mappers``, and how many were non-finite: those
    score 0 (a NaN would poison the returns of every env it reaches through the value function). With
    ``return_terms``, also ``{"err_r2h", "err_cycle"}`` (...) from the same pass (:func:`cpd_factors`)."""
    shape = p_h.shape[:-1]
    out = mappers.correspondence_reward(p_h.reshape(-1, p_h.shape[-1]), p_r.reshape(-1, p_r.shape[-1]), mode,
                                        return_terms=return_terms, cycle_weight=cycle_weight)
    r_cpd, terms = out if return_terms else (out, None)
    r_cpd = r_cpd.view(shape)
    finite = torch.isfinite(r_cpd)
    scored = torch.where(finite, r_cpd, torch.zeros_like(r_cpd)), finite.logical_not().sum()
    return (*scored, {k: v.view(shape) for k, v in terms.items()}) if return_terms else scored


def cpd_factors(terms: dict[str, torch.Tensor], mask: torch.Tensor | None = None) -> dict[str, float]:
    """The two factors of r_cpd = exp(-e_r2h) exp(-e_cycle), each averaged over the pairs (those of ``mask``) of
    ``terms`` (:func:`score_pairs` with ``return_terms``): how much of the correspondence the cycle term carries."""
    pick = (lambda e: e[mask]) if mask is not None else (lambda e: e)
    return {"r2h_factor": float(torch.exp(-pick(terms["err_r2h"])).mean()),
            "cycle_factor": float(torch.exp(-pick(terms["err_cycle"])).mean())}
