"""Evaluation of a trained policy: ACR, DIV and RTR (the paper's Table 1, Sec. 5.2), the health of the motion,
and the comparison of methods over seeds.

Every clip of the motion set is played from its start (``episodes`` > 1 adds starts spread evenly over the
clip) with the deterministic policy (mean action; ``stochastic=True``: actions sampled from pi as in training,
from a seeded generator), one env per (clip, start), until the clip ends, the episode length passes or the
robot falls. An episode's planned steps are the ones it would play without a fall (to the clip's end or the
episode length); its played steps stop at a fall. Per step the env gives r_cpd (from the run's own mappers),
r_root, the joint torques and the joint-limit count; per episode:

* ACR: the sum of r_cpd over the played steps divided by the planned steps, so every step after a fall counts
  0; RTR likewise with r_root (paper Sec. 5.2, falls counted). These are the primary figures.
  ACR_played, RTR_played: the same sums over the played steps only (what a policy scores while it stands).
* upright: the episode ended by clip end or time-out, not by a fall; completion: played / planned steps.
* torque: mean ||tau|| [N m]; limit violations: joints outside their limits, summed over steps, per second;
  both over the played steps (a fallen robot spends no effort, which is no merit).
* speed, s̄_root speed: mean planar speed of the base and of the reference it tracks [m/s]. Over the
  locomotion episodes (s̄_root at >= 0.2 m/s on average) their ratio of distances says whether the robot walks
  or stands while s̄_root walks away, which RTR alone does not tell apart from a slow, accurate gait.
* split: "train" or "held-out", the clip's part of the motion set (``MotionLibrary.splits``; "train" for
  every clip of a library without one). Every summary is given over all episodes and per split.

Totals weight every step equally (so long clips count more, as in the paper's per-step averages): ACR =
sum_i sum_{t < T_i} r_cpd / sum_i P_i with T_i the played and P_i the planned steps of episode i, hence
ACR = ACR_played * sum_i T_i / sum_i P_i.

DIV (the paper's Sec. 5.2 definition, after Shafir et al. 2023 and Guo et al. 2020): the features
Psi(s_r) = [root linear velocity (3, heading frame, s_r[17:20], m/s), joint angles (12, s_r[5:17], rad)] of
every evaluated step, in raw units, form the pool of generated motion; two random subsets of S_d =
``div_subset`` steps are drawn (without replacement) and DIV = 1/S_d sum_i ||Psi(s_i) - Psi(s'_i)||;
repeated ``div_repeats`` times, reported as mean +- std. S_d defaults to 300 (Guo et al. use 200-300) or half
the pool if smaller. A pool of one repeated state scores 0, and DIV has the units of its features.

Seeds and uncertainty (:func:`method_rows`, :func:`compare_table`): evaluations with the same method name are
seeds of one method. Per method: the mean over seeds with a 95% t interval, mean +- t_{0.975, n-1} s / sqrt(n)
(s: the seeds' sample standard deviation), and for ACR and RTR a 95% percentile bootstrap interval over
episodes (:func:`bootstrap_interval`).

Correct rate (:func:`correct_rate`): an automatic stand-in for the paper's user study, in its direction (one
human clip, four robot motions of one method), judged by a mapper never trained on the method's own rollouts.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import warp as wp

from .config import LOCOMOTION_SPEED  # an episode whose s̄_root moves this fast on average is locomotion
from .io import atomic_output, write_text_atomic
from .networks import action_noise

__all__ = ["EpisodeResult", "Evaluation", "evaluate", "diversity", "correct_rate", "write_report", "load_evaluation",
           "compare_table", "method_rows", "summary_line", "t_quantile", "seed_interval", "bootstrap_interval", "SPLITS"]

SPLITS = ("train", "held-out")  # the labels of MotionLibrary.splits
# what Psi(s_r) is, written into every summary (a metrics.json without it has the old, standardised DIV)
DIV_FEATURES = "raw: root linear velocity, heading frame [m/s] (3) + joint angles [rad] (12)"
BOOTSTRAP_RESAMPLES = 1000


@dataclass
class EpisodeResult:
    clip: str
    start_s: float
    steps: int  # played
    planned_steps: int  # to the clip's end or the episode length, had it not fallen
    acr_played: float  # mean r_cpd over the played steps
    rtr_played: float  # mean r_root over the played steps
    upright: bool
    torque_nm: float
    limit_violations_per_s: float
    # mean planar speed of the base and of s̄_root over the episode [m/s] (NaN: written before they were kept)
    speed_mps: float = float("nan")
    ref_speed_mps: float = float("nan")
    split: str = "train"  # the clip's part of the motion set ("train" for files written before the split)

    @property
    def completion(self) -> float:
        return self.steps / max(self.planned_steps, 1)

    @property
    def acr(self) -> float:
        """ACR over the planned steps, the unplayed ones counting 0."""
        return self.acr_played * self.completion

    @property
    def rtr(self) -> float:
        """RTR over the planned steps, the unplayed ones counting 0."""
        return self.rtr_played * self.completion


def _planned_mean(episodes: list[EpisodeResult], key: str) -> float:
    """sum_i T_i x_i / sum_i P_i for x = ``key`` (a per-played-step mean): the mean over the planned steps."""
    planned = sum(e.planned_steps for e in episodes)
    return float(sum(getattr(e, key) * e.steps for e in episodes) / planned) if planned > 0 else float("nan")


def _played_mean(episodes: list[EpisodeResult], key: str) -> float:
    """sum_i T_i x_i / sum_i T_i: the mean over the played steps."""
    steps = sum(e.steps for e in episodes)
    return float(sum(getattr(e, key) * e.steps for e in episodes) / steps) if steps > 0 else float("nan")


def _step_means(episodes: list[EpisodeResult], resamples: int = BOOTSTRAP_RESAMPLES) -> dict:
    """The per-step figures of a set of episodes (all of them, or one split's), with the bootstrap intervals."""
    return {
        "episodes": len(episodes), "steps": int(sum(e.steps for e in episodes)),
        "planned_steps": int(sum(e.planned_steps for e in episodes)),
        "ACR": _planned_mean(episodes, "acr_played"), "RTR": _planned_mean(episodes, "rtr_played"),
        "ACR_played": _played_mean(episodes, "acr_played"), "RTR_played": _played_mean(episodes, "rtr_played"),
        "ACR_bootstrap95": list(bootstrap_interval([episodes], "acr_played", resamples)),
        "RTR_bootstrap95": list(bootstrap_interval([episodes], "rtr_played", resamples)),
        "upright": float(np.mean([e.upright for e in episodes])),
        "completion": float(np.mean([e.completion for e in episodes])),
    }  # fmt: skip


@dataclass
class Evaluation:
    source: str
    method: str
    episodes: list[EpisodeResult]
    div_mean: float
    div_std: float
    div_subset: int
    div_repeats: int
    # mean factors of r_cpd over the evaluated steps: r2h_factor = exp(-e_r2h), cycle_factor = exp(-e_cycle)
    totals: dict = field(default_factory=dict)
    # per episode: the (p_r (T, 17), p_h (T, 23)) pairs of its steps, for the Correct Rate stand-in
    poses: list = field(default_factory=list, repr=False)
    actions: str = "mean"  # "mean" (deployment) or "sampled, seed S" (pi's noise, as in training)
    # per episode: Psi(s_r) (T, 15) of its played steps, the DIV features
    features: list = field(default_factory=list, repr=False)
    # per split present: {"DIV", "DIV_std", "div_subset"} over that split's steps
    div_by_split: dict = field(default_factory=dict)

    def locomotion(self, min_ref_speed: float = LOCOMOTION_SPEED) -> list[EpisodeResult]:
        """The episodes whose s̄_root moves at ``min_ref_speed`` m/s or more on average."""
        return [e for e in self.episodes if e.ref_speed_mps >= min_ref_speed]

    def speed_ratio(self, min_ref_speed: float = LOCOMOTION_SPEED) -> float:
        """How much ground the robot covers on locomotion: the base's distance over s̄_root's, summed over the
        locomotion episodes (NaN if there are none)."""
        loco = self.locomotion(min_ref_speed)
        ref = sum(e.ref_speed_mps * e.steps for e in loco)
        return float(sum(e.speed_mps * e.steps for e in loco) / ref) if ref > 0 else float("nan")

    def rtr_locomotion(self, min_ref_speed: float = LOCOMOTION_SPEED) -> float:
        """RTR over the locomotion episodes' planned steps, falls counted like the primary RTR (NaN if there are
        none): in-place clips, where standing still tracks s̄_root, do not lift it."""
        return _planned_mean(self.locomotion(min_ref_speed), "rtr_played")

    def split_names(self) -> list[str]:
        """The splits that have episodes (:func:`_ordered_splits`)."""
        return _ordered_splits(e.split for e in self.episodes)

    def summary(self) -> dict:
        """The figures of the module docstring over all episodes, and per split under ``"splits"``."""
        splits = {}
        for name in self.split_names():
            div = self.div_by_split.get(name, {})
            splits[name] = {**_step_means([e for e in self.episodes if e.split == name]),
                            "DIV": _finite_or_none(div.get("DIV", float("nan"))),
                            "DIV_std": _finite_or_none(div.get("DIV_std", float("nan"))),
                            "div_subset": div.get("div_subset", 0)}
        return {
            "method": self.method, "source": self.source, **_step_means(self.episodes),
            "DIV": _finite_or_none(self.div_mean), "DIV_std": _finite_or_none(self.div_std),
            "torque_Nm": _played_mean(self.episodes, "torque_nm"),
            "limit_violations_per_s": _played_mean(self.episodes, "limit_violations_per_s"),
            "speed_ratio_locomotion": _finite_or_none(self.speed_ratio()),
            "RTR_locomotion": _finite_or_none(self.rtr_locomotion()),
            "div_subset": self.div_subset, "div_repeats": self.div_repeats, "div_features": DIV_FEATURES,
            "actions": self.actions, **self.totals, "splits": splits,
        }  # fmt: skip


def _ordered_splits(labels) -> list[str]:
    """The distinct split labels, in the order of :data:`SPLITS` (others after, as they come)."""
    present = list(dict.fromkeys(labels))
    return [s for s in SPLITS if s in present] + [s for s in present if s not in SPLITS]


def _finite_or_none(x):
    return x if x is not None and math.isfinite(x) else None  # JSON has no NaN


def _nan_if_none(x) -> float:
    return float("nan") if x is None else float(x)


def diversity(features: np.ndarray, subset: int | None = None, repeats: int = 10, seed: int = 0):
    """DIV (Sec. 5.2) of a pool of features Psi (M, D), in their own units: two disjoint random subsets of
    S_d = ``subset`` rows, DIV = 1/S_d sum_i ||Psi_i - Psi'_i||, over ``repeats`` draws.
    Returns ``(mean, std, S_d)``; ``(nan, nan, 0)`` for a pool of fewer than 2."""
    m = len(features)
    if m < 2:
        return float("nan"), float("nan"), 0
    subset = min(subset or 300, m // 2)
    f = np.asarray(features, dtype=np.float64)
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(repeats):
        idx = rng.choice(m, size=2 * subset, replace=False)
        vals.append(np.linalg.norm(f[idx[:subset]] - f[idx[subset:]], axis=1).mean())
    return float(np.mean(vals)), float(np.std(vals)), subset


def evaluate(runner, episodes: int = 1, method: str | None = None, div_subset: int | None = None,
             div_repeats: int = 10, progress=None, observe=None, stochastic: bool = False, seed: int = 0) -> Evaluation:
    """Play every clip of ``runner.motion`` (a :class:`crossloco.runner.Runner`, e.g. from ``Runner.from_policy``
    with ``num_envs = clips x episodes``) as described in the module docstring. ``observe(runner) -> (N, 235)``
    replaces the policy input (e.g. ``x_h`` predicted from the past instead of the motion library's).
    ``stochastic``: a = mu(o) + sigma * eps, eps ~ N(0, I) from a generator seeded with ``seed``."""
    env, motion = runner.env, runner.motion
    n, C = env.num_envs, motion.num_clips
    if n != C * episodes:
        raise ValueError(f"the runner has {n} envs; evaluating {C} clips x {episodes} episodes needs {C * episodes}")
    splits = list(getattr(motion, "splits", None) or [SPLITS[0]] * C)
    dev = runner.device
    clip = torch.arange(n, device=dev) % C
    k = torch.arange(n, device=dev) // C
    length = motion.clip_len_t[clip].long()
    margin = int(round(motion.cfg.min_remaining_s * motion.cfg.rate_hz))
    start = (k * torch.clamp(length - 1 - margin, min=0) // max(episodes, 1)).int()
    runner.start_episodes(clip, start)
    planned = env.episode_limit_t.clone().long()
    T = int(planned.max())

    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = torch.zeros(n, device=dev)
    sums = torch.zeros(n, 7, device=dev)  # r_cpd, r_root, |tau|, limit count; base and s̄_root speed, their steps
    upright = torch.zeros(n, dtype=torch.bool, device=dev)
    tau = wp.to_torch(env.tau)
    # per step, on the device (no host sync in the loop): Psi(s_r) before the step, the (p_r, p_h) pair the
    # runner's hook captured before resets, and which envs were still in their first episode
    feats = torch.zeros(T, n, 15, device=dev)
    p_r_log, p_h_log = torch.zeros(T, n, 17, device=dev), torch.zeros(T, n, 23, device=dev)
    alive_log = torch.zeros(T, n, dtype=torch.bool, device=dev)
    runner._step = 0
    obs = observe(runner) if observe else runner.observations()
    t_end = T
    noise = action_noise(stochastic, dev, seed)
    with torch.no_grad():
        for t in range(T):
            s_r = env.obs["s_r"]
            feats[t] = torch.cat([s_r[:, 17:20], s_r[:, 5:17]], 1)
            alive_log[t] = alive
            obs, rewards, dones, info = runner.step(runner.policy.act_inference(obs, noise))
            if observe:
                obs = observe(runner)
            p_r_log[t], p_h_log[t] = runner.pairs_r[runner._step], runner.pairs_h[runner._step]
            a = alive.float()
            limit_count = -rewards["r_lim"] if not runner.cfg.env.reward.soft_limits else (rewards["r_lim"] < 0).float()
            sums[:, :4] += a[:, None] * torch.stack([rewards["r_cpd"], rewards["r_root"], tau.norm(dim=1), limit_count], 1)
            # planar speeds of the base and of the step's s̄_root, over the steps that did not end the episode
            # (there the observed base is already the reset one)
            m = (a * (~dones).float())[:, None]
            sums[:, 4:] += m * torch.stack([*env.planar_speeds(), torch.ones_like(a)], 1)
            steps += a
            upright |= alive & dones & info["time_outs"]
            alive &= ~dones
            if progress and (t % 50 == 0 or t == T - 1):
                progress(t + 1, T)
            if t % 25 == 24 and not bool(alive.any()):  # a sync every 25 steps, to stop once every episode ended
                t_end = t + 1
                break
    steps_np, sums_np = steps.cpu().numpy(), sums.cpu().numpy()
    dt = runner.cfg.env.policy_dt
    results = []
    for i in range(n):
        s = max(steps_np[i], 1.0)
        results.append(EpisodeResult(
            clip=motion.names[int(clip[i])], start_s=float(start[i]) / motion.cfg.rate_hz, steps=int(steps_np[i]),
            planned_steps=int(planned[i]), acr_played=float(sums_np[i, 0] / s), rtr_played=float(sums_np[i, 1] / s),
            upright=bool(upright[i]), torque_nm=float(sums_np[i, 2] / s),
            limit_violations_per_s=float(sums_np[i, 3] / (s * dt)),
            speed_mps=float(sums_np[i, 4] / max(sums_np[i, 6], 1.0)), ref_speed_mps=float(sums_np[i, 5] / max(sums_np[i, 6], 1.0)),
            split=splits[int(clip[i])],
        ))  # fmt: skip
    live = alive_log[:t_end].cpu()
    f_all = feats[:t_end].cpu()
    features = [f_all[live[:, i], i].numpy() for i in range(n)]
    div_mean, div_std, subset = diversity(np.concatenate(features), div_subset, div_repeats)
    div_by_split = {}
    for name in _ordered_splits(r.split for r in results):
        d = diversity(np.concatenate([f for f, r in zip(features, results) if r.split == name]), div_subset, div_repeats)
        div_by_split[name] = {"DIV": d[0], "DIV_std": d[1], "div_subset": d[2]}
    # the two factors of r_cpd = exp(-e_r2h) exp(-e_cycle) (Eq. 6), averaged over the evaluated steps like ACR:
    # how much of the correspondence the cycle term carries (r2h-only trains on the first factor alone)
    with torch.no_grad():
        live_dev = alive_log[:t_end]
        e_r2h, e_cycle = runner.mappers.errors(p_h_log[:t_end][live_dev], p_r_log[:t_end][live_dev])
        totals = {"r2h_factor": float(torch.exp(-e_r2h).mean()), "cycle_factor": float(torch.exp(-e_cycle).mean())}
    p_r, p_h = p_r_log[:t_end].cpu(), p_h_log[:t_end].cpu()
    poses = [(p_r[live[:, i], i].numpy(), p_h[live[:, i], i].numpy()) for i in range(n)]
    return Evaluation(str(runner.cfg.motion.motions or "synthetic"), method or runner.cfg.preset, results,
                      div_mean, div_std, subset, div_repeats, totals=totals, poses=poses,
                      actions=f"sampled, seed {seed}" if stochastic else "mean", features=features,
                      div_by_split=div_by_split)


# --- uncertainty ---------------------------------------------------------------------------------------------


def _t_abs_cdf(t: float, df: int) -> float:
    """P(|T| <= t) for Student's t with integer ``df`` degrees of freedom, in closed form (Abramowitz & Stegun
    26.7.3-4): with theta = atan(t / sqrt(df)), a finite series in cos^2 theta."""
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 0:  # sin(theta) (1 + 1/2 c2 + 1*3/(2*4) c2^2 + ... up to c2^((df-2)/2))
        term = total = 1.0
        for k in range(1, df // 2):
            term *= (2 * k - 1) / (2 * k) * c2
            total += term
        return s * total
    if df == 1:
        return 2 * theta / math.pi
    c = math.sqrt(c2)  # odd: 2/pi (theta + sin(theta) (cos + 2/3 cos^3 + ... up to cos^(df-2)))
    term = total = c
    for k in range(1, (df - 1) // 2):
        term *= 2 * k / (2 * k + 1) * c2
        total += term
    return 2 / math.pi * (theta + s * total)


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (p in (0.5, 1)) of Student's t with integer ``df`` >= 1, e.g. t_{0.975,1} = 12.706:
    the exact CDF (:func:`_t_abs_cdf`) inverted by bisection (no SciPy)."""
    if not 0.5 < p < 1 or df < 1 or int(df) != df:
        raise ValueError(f"t_quantile needs 0.5 < p < 1 and an integer df >= 1, not p={p}, df={df}")
    target, lo, hi = 2 * p - 1, 0.0, 1.0
    while _t_abs_cdf(hi, int(df)) < target:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_abs_cdf(mid, int(df)) < target else (lo, mid)
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def seed_interval(values, level: float = 0.95) -> tuple[float, float]:
    """Mean over seeds and the half width of its ``level`` t interval, t_{(1+level)/2, n-1} s / sqrt(n) with s
    the sample standard deviation (ddof 1); the half width is NaN for one seed. NaN values are left out."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return float("nan"), float("nan")
    if len(v) == 1:
        return float(v[0]), float("nan")
    return float(v.mean()), t_quantile((1 + level) / 2, len(v) - 1) * float(v.std(ddof=1)) / math.sqrt(len(v))


def bootstrap_interval(groups: list[list[EpisodeResult]], key: str = "acr_played",
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval over episodes of the primary (planned-step) mean of ``key``, averaged over
    ``groups`` (the seeds of one method). Each resample draws, within every group, as many episodes as it has
    (with replacement) and takes sum T_i x_i / sum P_i; the statistic is the mean of the groups' values, like
    the mean over seeds it brackets. Seeded (``numpy.random.default_rng(seed)``); (nan, nan) without episodes."""
    groups = [g for g in groups if g]
    if not groups:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    stat = np.zeros(resamples)
    for g in groups:
        num = np.array([getattr(e, key) * e.steps for e in g], dtype=float)
        den = np.array([e.planned_steps for e in g], dtype=float)
        idx = rng.integers(0, len(g), size=(resamples, len(g)))
        stat += num[idx].sum(1) / np.maximum(den[idx].sum(1), 1.0)
    stat /= len(groups)
    lo, hi = np.percentile(stat, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


# --- correct rate --------------------------------------------------------------------------------------------


class _Judge:
    """An evaluator R2H mapper mu(p_r) -> p_h, in the pose statistics of the rollouts it was trained on."""

    def __init__(self, net, mu_r, sd_r, mu_h, sd_h):
        self.net, self.mu_r, self.sd_r, self.mu_h, self.sd_h = net, mu_r, sd_r, mu_h, sd_h

    def human(self, p_h: np.ndarray) -> np.ndarray:
        """Human poses, standardised (the space the judge compares in)."""
        return (p_h - self.mu_h) / self.sd_h

    def __call__(self, p_r: np.ndarray) -> np.ndarray:
        """The predicted human poses of robot poses (T, 17), standardised like :meth:`human`."""
        with torch.no_grad():
            return self.net(torch.as_tensor((p_r - self.mu_r) / self.sd_r, dtype=torch.float32)).numpy()


def _fit_judge(p_r: np.ndarray, p_h: np.ndarray, epochs: int, seed: int) -> _Judge:
    """Train an evaluator R2H mapper (3 x 256 ReLU, the paper's mapper size) on pairs (p_r (M, 17), p_h (M, 23)),
    both standardised by their own statistics: Adam 1e-3, mini-batches of 4096, ``epochs`` passes."""
    from .networks import mlp

    mu_r, sd_r, mu_h, sd_h = p_r.mean(0), p_r.std(0) + 1e-6, p_h.mean(0), p_h.std(0) + 1e-6
    x = torch.as_tensor((p_r - mu_r) / sd_r, dtype=torch.float32)
    y = torch.as_tensor((p_h - mu_h) / sd_h, dtype=torch.float32)
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = mlp(p_r.shape[1], (256, 256, 256), p_h.shape[1], "relu")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=gen).split(4096):
            loss = (net(x[idx]) - y[idx]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return _Judge(net.eval(), mu_r, sd_r, mu_h, sd_h)


def correct_rate(evaluations: list[Evaluation], candidates: int = 4, epochs: int = 200, seed: int = 0) -> list[dict]:
    """An automatic stand-in for the paper's user study (Correct Rate, Sec. 5.2), in the paper's direction:
    given one human clip, which of ``candidates`` robot motions of the same method (the one played from that
    clip and ``candidates - 1`` from other clips, drawn at random from the same evaluation; chance =
    1 / candidates) was made from it?

    The judge is an evaluator R2H mapper (3 x 256 ReLU on standardised poses, :func:`_fit_judge`). The judge of
    method M is trained on the pooled (p_r, p_h) pairs of every other method's rollouts (leave one method out;
    evaluations with the same ``method`` are seeds of one method and are all left out), so it never saw M's
    robot motion and cannot reward M for what M's own mappers learned to decode. Each candidate's robot poses are
    mapped to human poses and compared with the given clip's over their common span (the first frames, as many
    as the shortest of the clip and the four motions); the lowest mean squared error in the human pose space is
    the judge's pick, a tie shared (1/k credit for a k-way tie that includes the true motion, so a method whose
    robot motion is the same for every clip scores exactly chance). Each episode is one trial.

    Why R2H rather than H2R: the comparison then happens in the human pose space, the same clips in the same
    units for every method, so a method with small robot motions gets no smaller errors; and a user faced with
    four robot motions asks of each whether it could come from the given human motion, which is the R2H question.

    What it measures: whether a pose map learned from the other methods' robot motion can tell the method's robot
    motions apart by their human source. What it does not: human judgement (the paper's 15 subjects), or the
    quality of a transfer that differs from the other methods' correspondence (it depends on the pool of other
    methods). With one method there are no other methods: NaN.

    Returns, per evaluation, ``{"all": rate, <split>: rate, ...}`` (the trials whose human clip is in that split).
    """
    methods = list(dict.fromkeys(ev.method for ev in evaluations))
    out = [{"all": float("nan")} for _ in evaluations]
    if len(methods) < 2:
        return out
    rng = np.random.default_rng(seed)
    for m, method in enumerate(methods):
        pool = [ev for ev in evaluations if ev.method != method and ev.poses]
        if not pool:
            continue
        judge = _fit_judge(np.concatenate([p for ev in pool for p, _ in ev.poses]),
                           np.concatenate([h for ev in pool for _, h in ev.poses]), epochs, seed + m)
        for k, ev in enumerate(evaluations):
            if ev.method == method:
                out[k] = _identify(ev, judge, candidates, rng)
    return out


def _identify(ev: Evaluation, judge: _Judge, candidates: int, rng) -> dict:
    """The trials of :func:`correct_rate` on one evaluation: accuracy over all trials and per split."""
    played = [i for i, (p, _) in enumerate(ev.poses) if len(p)]
    preds = {i: judge(ev.poses[i][0]) for i in played}
    credit: dict[str, list[float]] = {"all": []}
    for i in played:
        others = [j for j in played if ev.episodes[j].clip != ev.episodes[i].clip]
        if len(others) < candidates - 1:
            continue
        shown = [i, *rng.choice(others, candidates - 1, replace=False)]
        span = min(len(ev.poses[i][1]), *(len(preds[j]) for j in shown))
        human = judge.human(ev.poses[i][1][:span])
        err = np.array([((human - preds[j][:span]) ** 2).mean() for j in shown])
        best = np.isclose(err, err.min(), rtol=1e-9, atol=0.0)
        c = float(best[0]) / best.sum()
        credit["all"].append(c)
        credit.setdefault(ev.episodes[i].split, []).append(c)
    return {k: float(np.mean(v)) if v else float("nan") for k, v in credit.items()}


# --- reports -------------------------------------------------------------------------------------------------


def _f(x, spec: str = ".3f") -> str:
    """A number for a table; "–" where there is none."""
    return "–" if x is None or not math.isfinite(x) else format(x, spec)


def _interval(iv, spec: str = ".3f") -> str:
    return "–" if iv is None or not all(v is not None and math.isfinite(v) for v in iv) else f"[{iv[0]:{spec}}, {iv[1]:{spec}}]"


def summary_line(summary: dict) -> str:
    """The console line of one evaluation: the primary ACR / RTR, the played-step ones, DIV, and the splits."""
    s = summary
    line = (f"{s['method']}: ACR {_f(s['ACR'])}  RTR {_f(s['RTR'])} (falls counted; played steps only: ACR "
            f"{_f(s['ACR_played'])}, RTR {_f(s['RTR_played'])})  DIV {_f(s['DIV'], '.2f')} ± {_f(s['DIV_std'], '.2f')}  "
            f"upright {s['upright']:.0%}  completion {s['completion']:.0%}"
            + (f"  locomotion distance {loco:.0%}" if (loco := s.get("speed_ratio_locomotion")) is not None else ""))
    parts = [f"{name} ({p['episodes']} episodes): ACR {_f(p['ACR'])}  RTR {_f(p['RTR'])}  DIV {_f(p['DIV'], '.2f')}  "
             f"upright {p['upright']:.0%}  completion {p['completion']:.0%}" for name, p in s.get("splits", {}).items()]
    return line + ("\n  " + "  |  ".join(parts) if parts else "")


def write_report(ev: Evaluation, out_dir: str | Path) -> dict:
    """``metrics.json``, ``metrics.md`` and ``per_clip.csv`` in ``out_dir`` (each written atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = ev.summary()
    write_text_atomic(out / "metrics.json", json.dumps({"summary": summary, "episodes": [
        asdict(e) | {"completion": e.completion, "acr": e.acr, "rtr": e.rtr} for e in ev.episodes]}, indent=2) + "\n")
    parts = {"all clips": summary, **summary["splits"]}
    rows = [("ACR", lambda p: f"{_f(p['ACR'])} {_interval(p['ACR_bootstrap95'])}"),
            ("DIV", lambda p: f"{_f(p['DIV'], '.2f')} ± {_f(p['DIV_std'], '.2f')}"),
            ("RTR", lambda p: f"{_f(p['RTR'])} {_interval(p['RTR_bootstrap95'])}"),
            ("ACR, played steps", lambda p: _f(p["ACR_played"])), ("RTR, played steps", lambda p: _f(p["RTR_played"])),
            ("upright", lambda p: f"{p['upright']:.0%}"), ("completion", lambda p: f"{p['completion']:.0%}"),
            ("episodes", lambda p: str(p["episodes"])), ("steps played / planned", lambda p: f"{p['steps']} / {p['planned_steps']}")]
    lines = [
        f"# Evaluation: {ev.method}", "", f"Motions: {ev.source}; {summary['episodes']} episodes, {summary['steps']} of "
        f"{summary['planned_steps']} planned steps played "
        f"({'deterministic policy' if ev.actions == 'mean' else 'actions ' + ev.actions + ', as in training'}).", "",
        "ACR, RTR: means over the planned steps, the steps after a fall counting 0, with a 95% bootstrap interval "
        f"over episodes ({BOOTSTRAP_RESAMPLES} resamples); \"played steps\": over the steps played only. DIV: "
        f"features in raw units ({DIV_FEATURES}), subset S_d = {ev.div_subset} (over all clips), "
        f"{ev.div_repeats} repetitions, mean ± s.d. Definitions: crossloco/evaluate.py.", "",
        "| | " + " | ".join(parts) + " |", "|---|" + "---|" * len(parts),
        *[f"| {label} | " + " | ".join(cell(p) for p in parts.values()) + " |" for label, cell in rows], "",
        f"Over the played steps of all clips: torque {summary['torque_Nm']:.1f} N m, "
        f"{summary['limit_violations_per_s']:.3f} joint-limit violations / s.", "",
        *([f"r_cpd = exp(-e_r2h) · exp(-e_cycle) (Eq. 6): mean factors {summary['r2h_factor']:.3f} and "
           f"{summary['cycle_factor']:.3f} over the evaluated steps.", ""] if "cycle_factor" in summary else []),
        (f"Locomotion (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average, {len(ev.locomotion())} episodes): RTR "
         f"{summary['RTR_locomotion']:.3f}, and the base covers {summary['speed_ratio_locomotion']:.0%} of s̄_root's distance."
         if summary["speed_ratio_locomotion"] is not None else
         f"No locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average)."), "",
        "| clip | split | start [s] | steps / planned | ACR | RTR | ACR, played | RTR, played | upright | torque | limits / s | speed / s̄_root [m/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for e in ev.episodes:
        lines.append(f"| {e.clip} | {e.split} | {e.start_s:.1f} | {e.steps} / {e.planned_steps} | {e.acr:.3f} | {e.rtr:.3f} | "
                     f"{e.acr_played:.3f} | {e.rtr_played:.3f} | {'yes' if e.upright else 'no'} | {e.torque_nm:.1f} | "
                     f"{e.limit_violations_per_s:.3f} | {e.speed_mps:.2f} / {e.ref_speed_mps:.2f} |")
    write_text_atomic(out / "metrics.md", "\n".join(lines) + "\n")
    if ev.poses:
        with atomic_output(out / "poses.npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, p_r=np.concatenate([p for p, _ in ev.poses]), p_h=np.concatenate([h for _, h in ev.poses]),
                                    lengths=np.array([len(p) for p, _ in ev.poses]), clips=np.array([e.clip for e in ev.episodes]))
    with atomic_output(out / "per_clip.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["clip", "split", "start_s", "steps", "planned_steps", "completion", "acr", "rtr", "acr_played",
                        "rtr_played", "upright", "torque_nm", "limit_violations_per_s", "speed_mps", "ref_speed_mps"])
            for e in ev.episodes:
                w.writerow([e.clip, e.split, e.start_s, e.steps, e.planned_steps, f"{e.completion:.4f}", f"{e.acr:.5f}",
                            f"{e.rtr:.5f}", f"{e.acr_played:.5f}", f"{e.rtr_played:.5f}", int(e.upright),
                            f"{e.torque_nm:.3f}", f"{e.limit_violations_per_s:.4f}", f"{e.speed_mps:.4f}",
                            f"{e.ref_speed_mps:.4f}"])
    return summary


# the per-split figures of the comparison (mean over seeds, t interval) and the extras over all clips
ROW_KEYS = ("ACR", "DIV", "RTR", "ACR_played", "RTR_played", "upright", "completion")
EXTRA_KEYS = ("torque_Nm", "limit_violations_per_s", "cycle_factor", "RTR_locomotion", "speed_ratio_locomotion")


def method_rows(evaluations: list[Evaluation], correct_rates: list[dict] | None = None,
                resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> list[dict]:
    """One row per method (evaluations with the same ``method`` are its seeds, in the order they first come):
    ``{"method", "seeds", "splits": {split: {"episodes", KEY: {"mean", "ci95", ...}}}, "extras": {...}}`` with
    split "all" and each split present. Each KEY of :data:`ROW_KEYS` (and "correct_rate" when given) has the mean
    over seeds and ``ci95``, its 95% t interval over seeds (None for one seed); ACR and RTR also have
    ``bootstrap95`` (:func:`bootstrap_interval` over the episodes of every seed); DIV also ``sd_repeats``, the mean
    s.d. over its subset repetitions."""
    groups: dict[str, list[int]] = {}
    for k, ev in enumerate(evaluations):
        groups.setdefault(ev.method, []).append(k)
    rows = []
    for method, ks in groups.items():
        evs = [evaluations[k] for k in ks]
        summaries = [ev.summary() for ev in evs]
        names = ["all", *_ordered_splits(s for ev in evs for s in ev.split_names())]
        splits = {}
        for name in names:
            parts = [s if name == "all" else s["splits"].get(name) for s in summaries]
            seeds = [p for p in parts if p]
            cell = {"episodes": int(sum(p["episodes"] for p in seeds)), "seeds": len(seeds)}
            keys = ROW_KEYS + (("correct_rate",) if correct_rates else ())
            for key in keys:
                vals = ([correct_rates[k].get(name, float("nan")) for k, p in zip(ks, parts) if p] if key == "correct_rate"
                        else [_nan_if_none(p[key]) for p in seeds])
                mean, half = seed_interval(vals)
                cell[key] = {"mean": _finite_or_none(mean),
                             "ci95": [mean - half, mean + half] if math.isfinite(half) else None}
            for key, attr in (("ACR", "acr_played"), ("RTR", "rtr_played")):
                eps = [[e for e in ev.episodes if name == "all" or e.split == name] for ev in evs]
                cell[key]["bootstrap95"] = list(bootstrap_interval(eps, attr, resamples, seed))
            cell["DIV"]["sd_repeats"] = _finite_or_none(seed_interval([_nan_if_none(p["DIV_std"]) for p in seeds])[0])
            splits[name] = cell
        extras = {key: _finite_or_none(seed_interval([_nan_if_none(s.get(key)) for s in summaries])[0]) for key in EXTRA_KEYS}
        rows.append({"method": method, "seeds": len(evs), "splits": splits, "extras": extras})
    return rows


def _cell(c: dict, spec: str = ".3f", pct: bool = False) -> str:
    """mean ± t half width (several seeds) [bootstrap interval] for one figure of :func:`method_rows`."""
    scale, spec = (100.0, ".0f") if pct else (1.0, spec)
    unit = "%" if pct else ""
    if c["mean"] is None:
        return "–"
    s = f"{c['mean'] * scale:{spec}}{unit}"
    if c.get("ci95"):
        s += f" ± {(c['ci95'][1] - c['mean']) * scale:{spec}}{unit}"
    elif c.get("sd_repeats") is not None:
        s += f" (s.d. {c['sd_repeats']:{spec}})"
    if c.get("bootstrap95") and all(math.isfinite(v) for v in c["bootstrap95"]):
        s += " " + _interval(c["bootstrap95"], spec)
    return s


def compare_table(evaluations: list[Evaluation], out_dir: str | Path, correct_rates: list[dict] | None = None,
                  resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[Path, Path]:
    """The paper's layout (rows: methods, one per split; columns: ACR, DIV, RTR, then the extras) over seeds
    (:func:`method_rows`) as ``compare.md``, the same numbers as ``compare.json``, and a bar chart with the 95%
    intervals ``compare.png`` in ``out_dir``. Returns the paths of the table and the chart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = method_rows(evaluations, correct_rates, resamples, seed)
    cr = bool(correct_rates)
    lines = ["| method | clips | seeds | ACR | DIV | RTR |" + (" correct rate* |" if cr else "")
             + " ACR, played | RTR, played | upright | completion | episodes |",
             "|---|---|---|---|---|---|" + ("---|" if cr else "") + "---|---|---|---|---|"]
    for row in rows:
        for name, c in row["splits"].items():
            if name == "all":
                continue  # every episode is in one split; compare.json keeps the figures over all clips
            lines.append(f"| {row['method']} | {name} | {c['seeds']} | {_cell(c['ACR'])} | "
                         f"{_cell(c['DIV'], '.2f')} | {_cell(c['RTR'])} |" + (f" {_cell(c['correct_rate'], pct=True)} |" if cr else "")
                         + f" {_cell(c['ACR_played'])} | {_cell(c['RTR_played'])} | {_cell(c['upright'], pct=True)} | "
                         f"{_cell(c['completion'], pct=True)} | {c['episodes']} |")
    extras = [k for k in EXTRA_KEYS if all(row["extras"][k] is not None for row in rows)]
    labels = {"torque_Nm": "torque [N m]", "limit_violations_per_s": "limit violations / s", "cycle_factor": "exp(-e_cycle)",
              "RTR_locomotion": "RTR, locomotion†", "speed_ratio_locomotion": "locomotion distance†"}
    if extras:
        lines += ["", "All clips, mean over seeds:", "", "| method | " + " | ".join(labels[k] for k in extras) + " |",
                  "|---|" + "---|" * len(extras)]
        fmt = {"torque_Nm": ".1f", "speed_ratio_locomotion": ".0%"}
        lines += [f"| {row['method']} | " + " | ".join(format(row["extras"][k], fmt.get(k, ".3f")) for k in extras) + " |"
                  for row in rows]
    lines += ["", "ACR, RTR: means over the planned steps of each episode, the steps after a fall counting 0 (\"played\": "
              "over the played steps only). DIV: mean paired distance of the raw features (root velocity [m/s], joint "
              "angles [rad]) of two random subsets of steps (crossloco/evaluate.py). Each cell: the mean over seeds; "
              "± the half width of its 95% t interval over seeds (mean ± t_{0.975,n-1} s/√n, with several seeds); in "
              f"brackets a 95% percentile bootstrap interval over episodes ({resamples} resamples); DIV with one seed: "
              "(s.d.) over its subset repetitions. clips: train = the clips the policy trained on, held-out = never "
              "trained on."]
    if any(k in extras for k in ("RTR_locomotion", "speed_ratio_locomotion")):
        lines += ["", f"† on the locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average): RTR over their "
                  "planned steps, and the base's distance over s̄_root's (Evaluation.rtr_locomotion, Evaluation.speed_ratio)."]
    if cr:
        lines += ["", "\\* automatic stand-in for the paper's user study, in its direction: given one human clip, the share "
                  "of trials in which an evaluator R2H mapper picks the robot motion played from it among 4 robot "
                  "motions of the same method (the other 3 from other clips; chance 25%). The judge of each method is "
                  "trained only on the other methods' rollouts (leave one method out). It measures whether a pose map "
                  "learned from the other methods' robot motion tells this method's robot motions apart by their human "
                  "source; it is not human judgement, and it depends on the pool of other methods (undefined, –, with "
                  "one method). crossloco/evaluate.py `correct_rate`."]
    md = out / "compare.md"
    write_text_atomic(md, "\n".join(lines) + "\n")
    write_text_atomic(out / "compare.json", json.dumps({"methods": rows}, indent=2) + "\n")
    png = out / "compare.png"
    _compare_chart(rows, png, plt)
    return md, png


def _compare_chart(rows: list[dict], png: Path, plt) -> None:
    """ACR, DIV, RTR per method, one bar per split; error bars: the 95% t interval over seeds (several seeds),
    else the bootstrap interval over episodes (ACR, RTR) or the s.d. over subset repetitions (DIV)."""
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), constrained_layout=True)
    splits = [s for s in dict.fromkeys(n for row in rows for n in row["splits"]) if s != "all"] or ["all"]
    x = np.arange(len(rows))
    width = 0.8 / len(splits)
    for ax, key in zip(axes, ("ACR", "DIV", "RTR")):
        for j, name in enumerate(splits):
            means, lo, hi = [], [], []
            for row in rows:
                c = row["splits"].get(name, {}).get(key, {"mean": None})
                m = c["mean"] if c["mean"] is not None else float("nan")
                iv = c.get("ci95") or c.get("bootstrap95")
                if iv is None and c.get("sd_repeats") is not None:
                    iv = [m - c["sd_repeats"], m + c["sd_repeats"]]
                iv = iv if iv is not None else [m, m]
                means.append(m)
                lo.append(max(m - iv[0], 0.0) if math.isfinite(m) else 0.0)
                hi.append(max(iv[1] - m, 0.0) if math.isfinite(m) else 0.0)
            ax.bar(x + (j - (len(splits) - 1) / 2) * width, means, width, yerr=[lo, hi], capsize=3,
                   label=name, color=plt.cm.tab10(j % 10), hatch="//" if name == "held-out" else None)
        ax.set_title(key)
        ax.set_xticks(x, [f"{row['method']} (n={row['seeds']})" for row in rows], rotation=20)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("95% intervals: t over seeds (n ≥ 2), else bootstrap over episodes (DIV: s.d. over repetitions)", fontsize=9)
    with atomic_output(png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _episode_from_json(e: dict) -> EpisodeResult:
    """An episode of metrics.json; files written before the falls were counted have "acr"/"rtr" as the
    played-step means, and none has a split (all clips were training clips then)."""
    names = {f.name for f in fields(EpisodeResult)}
    e = dict(e)
    if "acr_played" not in e:
        e["acr_played"], e["rtr_played"] = e.pop("acr"), e.pop("rtr")
    return EpisodeResult(**{k: v for k, v in e.items() if k in names})


def load_evaluation(out_dir: str | Path) -> Evaluation:
    """An :class:`Evaluation` back from the folder :func:`write_report` wrote (episodes, DIV, poses). A
    metrics.json from before DIV was measured in raw units gets DIV NaN and keeps its number as
    ``DIV_standardised`` (a different quantity, see the module docstring)."""
    out = Path(out_dir)
    data = json.loads((out / "metrics.json").read_text())
    summ = data["summary"]
    episodes = [_episode_from_json(e) for e in data["episodes"]]
    poses = []
    if (out / "poses.npz").is_file():
        z = np.load(out / "poses.npz")
        cuts = np.cumsum(z["lengths"])[:-1]
        poses = list(zip(np.split(z["p_r"], cuts), np.split(z["p_h"], cuts)))
    totals = {k: summ[k] for k in ("r2h_factor", "cycle_factor") if k in summ}
    if "div_features" in summ:
        div_mean, div_std = _nan_if_none(summ["DIV"]), _nan_if_none(summ["DIV_std"])
        div_by_split = {name: {"DIV": _nan_if_none(p["DIV"]), "DIV_std": _nan_if_none(p["DIV_std"]),
                               "div_subset": p["div_subset"]} for name, p in summ.get("splits", {}).items()}
    else:
        div_mean = div_std = float("nan")
        div_by_split = {}
        totals["DIV_standardised"] = summ["DIV"]
    return Evaluation(summ["source"], summ["method"], episodes, div_mean, div_std, summ["div_subset"],
                      summ["div_repeats"], totals=totals, poses=poses, actions=summ.get("actions", "mean"),
                      div_by_split=div_by_split)
