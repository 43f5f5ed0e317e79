"""Evaluation of a trained policy: ACR, DIV and RTR (the paper's Table 1, Sec. 5.2), the health of the motion,
per clip and per split (train / held-out).

Every clip of the motion set is played from its start (``episodes`` > 1 adds starts spread evenly over the
clip) with the deterministic policy (mean action; ``stochastic=True``: actions sampled from pi as in training,
from a seeded generator), one env per (clip, start), until the clip ends, the episode length passes or the
robot falls. An episode's planned steps are the ones it would play without a fall (to the clip's end or the
episode length); its played steps stop at a fall. Per step the env gives r_cpd (from the run's own mappers,
Eq. 8 in full for every method: ACR does not depend on what the run was rewarded with), r_root, the joint torques and the joint-limit count; per episode:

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
DIV_windows is DIV as the authors' code computes it, over the same per-step features: only the steps of whole
300-step windows of locomotion (s̄_root at >= 0.2 m/s on average over the window), S_d = 500 pairs from two
independent subsets (:mod:`crossloco.evaluation.diversity`, which defines both and where they differ).

MF (motion following, :mod:`crossloco.evaluation.following`): how the robot's forward and lateral velocity and
heading rate follow s̄_root's over the played steps (Lin's concordance, 1 = equal, 0 = unrelated), with no learned
model, so that correspondence is not judged by the mappers alone; a bootstrap interval over clips.

The reports (metrics.json, metrics.md, per_clip.csv, falls.csv, poses.npz) are written and read back by
:mod:`crossloco.evaluation.report`. Methods are compared over seeds, with the correct-rate stand-in, in
:mod:`crossloco.evaluation.compare`; the intervals come from :mod:`crossloco.evaluation.stats`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import warp as wp

from crossloco.config import LOCOMOTION_SPEED  # an episode whose s̄_root moves this fast on average is locomotion
from crossloco.learn.mappers import ACR_MODE, cpd_factors, score_pairs
from crossloco.learn.networks import action_noise
from crossloco.learn.tally import Tally
from crossloco.motion.clips import SPLITS, TRAIN
from crossloco.motion.human import P_H_DIM
from crossloco.sim.layout import S_R, S_R_JOINT_POS, S_R_LIN_VEL

from .diversity import WINDOW_STEPS, diversity, window_diversity
from .falls import FallRecorder
from .following import FOLLOW_CHANNELS, following_by_split
from .stats import BOOTSTRAP_RESAMPLES, bootstrap_interval

__all__ = ["EpisodeResult", "Evaluation", "evaluate", "diversity", "EPISODE_SUMS"]

# evaluate's per-episode sums over the played steps: r_cpd (scored after the rollout), r_root, ||tau||, joints outside
# their limits; over the played steps that did not end the episode, the planar speed of the base and of s̄_root, and
# how many such steps; the pushes the base received while the episode played
EPISODE_SUMS = ("r_cpd", "r_root", "torque", "limit_count", "base_speed", "reference_speed", "moving_steps", "pushes")

# the columns of Evaluation.follow, the root signals of crossloco.evaluation.following: the robot's, then s̄_root's
FOLLOW_COLUMNS = ("robot_forward", "robot_lateral", "robot_heading_rate", "human_forward", "human_lateral",
                  "human_heading_rate")

FALL_WINDOW_S = 1.0  # how far back a fall's diagnosis looks (torques, joint limits, the human's speed and turns)

# what Psi(s_r) is, written into every summary (a metrics.json without it has the old, standardised DIV)
DIV_FEATURES = "raw: root linear velocity, heading frame [m/s] (3) + joint angles [rad] (12)"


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
    # pushes the base received while the episode played (None: not counted, e.g. a file written before they were);
    # an episode that ends before the first push is due (a clip shorter than the push interval) receives none
    pushes: int | None = None

    @property
    def start_key(self) -> tuple[str, float]:
        """(clip, start): the same for every evaluation of one motion set that plays this episode."""
        return self.clip, round(self.start_s, 6)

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
        **_pushed(episodes),
    }  # fmt: skip


def _pushed(episodes: list[EpisodeResult]) -> dict:
    """How many episodes a push reached, and the upright rate over those alone (a push condition's row otherwise
    counts episodes that no push reached); None where the pushes were not counted or reached none."""
    if any(e.pushes is None for e in episodes):
        return {"pushed": None, "upright_pushed": None}
    hit = [e.upright for e in episodes if e.pushes > 0]
    return {"pushed": len(hit), "upright_pushed": float(np.mean(hit)) if hit else None}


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
    # per fallen episode: why and how it fell (crossloco.evaluation.falls.FALL_COLUMNS)
    falls: list = field(default_factory=list, repr=False)
    # per episode: the root signals of its played steps, (T, 6): the robot's forward and lateral velocity (m/s, in its
    # own heading frame) and heading rate (rad/s), then s̄_root's (FOLLOW_COLUMNS)
    follow: list = field(default_factory=list, repr=False)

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

    def window_div(self, split: str | None = None) -> dict:
        """DIV_windows (:func:`crossloco.evaluation.diversity.window_diversity`) over the episodes of ``split``
        (None: all), from their features and s̄_root's planar speed per step (the root signals; without them, each
        episode's mean s̄_root speed); None where the features are not one per episode (a file without them)."""
        if len(self.features) != len(self.episodes):
            return {"DIV_windows": None, "DIV_windows_std": None, "div_windows": 0, "div_window_pairs": 0}
        picked = [k for k, e in enumerate(self.episodes) if split is None or e.split == split]
        fwd, lat = FOLLOW_COLUMNS.index("human_forward"), FOLLOW_COLUMNS.index("human_lateral")
        if len(self.follow) == len(self.episodes):
            speeds = [np.hypot(self.follow[k][:, fwd], self.follow[k][:, lat]) for k in picked]
        else:
            speeds = [np.full(len(self.features[k]), self.episodes[k].ref_speed_mps) for k in picked]
        d = window_diversity([self.features[k] for k in picked], reference_speed=speeds)
        return {"DIV_windows": finite_or_none(d.mean), "DIV_windows_std": finite_or_none(d.std),
                "div_windows": d.windows, "div_window_pairs": d.pairs}

    def split_names(self) -> list[str]:
        """The splits that have episodes (:func:`ordered_splits`)."""
        return ordered_splits(e.split for e in self.episodes)

    def summary(self) -> dict:
        """The figures of the module docstring over all episodes, and per split under ``"splits"``."""
        splits = {}
        follow = following_by_split(self)  # {} without root signals
        for name in self.split_names():
            div = self.div_by_split.get(name, {})
            splits[name] = {**_step_means([e for e in self.episodes if e.split == name]), **_mf(follow.get(name)),
                            "DIV": finite_or_none(div.get("DIV", float("nan"))),
                            "DIV_std": finite_or_none(div.get("DIV_std", float("nan"))),
                            "div_subset": div.get("div_subset", 0), **self.window_div(name)}
        return {
            "method": self.method, "source": self.source, **_step_means(self.episodes), **_mf(follow.get("all")),
            "DIV": finite_or_none(self.div_mean), "DIV_std": finite_or_none(self.div_std), **self.window_div(),
            "torque_Nm": _played_mean(self.episodes, "torque_nm"),
            "limit_violations_per_s": _played_mean(self.episodes, "limit_violations_per_s"),
            "speed_ratio_locomotion": finite_or_none(self.speed_ratio()),
            "RTR_locomotion": finite_or_none(self.rtr_locomotion()),
            "div_subset": self.div_subset, "div_repeats": self.div_repeats, "div_features": DIV_FEATURES,
            "div_window_steps": WINDOW_STEPS,
            "actions": self.actions, **self.totals, "splits": splits,
        }  # fmt: skip


def method_groups(evaluations: list[Evaluation]) -> dict[str, list[int]]:
    """The indices of each method's evaluations (its seeds), methods in the order they first come."""
    groups: dict[str, list[int]] = {}
    for k, ev in enumerate(evaluations):
        groups.setdefault(ev.method, []).append(k)
    return groups


def _mf(follow: dict | None) -> dict:
    """The summary's motion-following figures (:mod:`crossloco.evaluation.following`); none without root signals."""
    if not follow:
        return {}
    return {"MF": follow["MF"], "MF_bootstrap95": follow["MF_bootstrap95"],
            **{f"MF_{c}": follow[c] for c in FOLLOW_CHANNELS}}


def ordered_splits(labels) -> list[str]:
    """The distinct split labels, in the order of :data:`SPLITS` (others after, as they come)."""
    present = list(dict.fromkeys(labels))
    return [s for s in SPLITS if s in present] + [s for s in present if s not in SPLITS]


def finite_or_none(x):
    return x if x is not None and math.isfinite(x) else None  # JSON has no NaN


def nan_if_none(x) -> float:
    return float("nan") if x is None else float(x)


def start_frames(length: torch.Tensor, k: torch.Tensor, episodes: int, cfg) -> torch.Tensor:
    """(N,) int32: the first frame of episode ``k`` (of ``episodes`` per clip) in a clip of ``length`` frames, the
    starts spread evenly over the frames that leave ``cfg.min_remaining_s`` (a MotionConfig) of the clip; episode 0
    starts at frame 0. Every evaluator of a policy (Newton's, MuJoCo's) starts its episodes here."""
    margin = int(round(cfg.min_remaining_s * cfg.rate_hz))
    return (k * torch.clamp(length - 1 - margin, min=0) // max(episodes, 1)).int()


def evaluate(task, policy, mappers, episodes: int = 1, method: str | None = None, div_subset: int | None = None,
             div_repeats: int = 10, progress=None, observe=None, stochastic: bool = False, seed: int = 0,
             falls: bool = True, ranges: dict | None = None) -> Evaluation:
    """Play every clip of ``task.motion`` (a :class:`crossloco.sim.task.CrossLocoTask` with ``num_envs = clips x
    episodes``, e.g. from :func:`crossloco.learn.trained.load_trained`) with ``policy``, scoring r_cpd with ``mappers``,
    as described in the module docstring. ``observe(task) -> (N, task.num_obs)`` replaces the policy input (e.g. ``x_h``
    predicted from the past instead of the motion library's). ``stochastic``: a = mu(o) + sigma * eps,
    eps ~ N(0, I) from a generator seeded with ``seed``. ``falls``: diagnose every fall
    (:class:`crossloco.evaluation.falls.FallRecorder`, ``Evaluation.falls``), against ``ranges``, what the policy's
    training motions cover (``Trained.motion_ranges``; None: the training split of ``task.motion``)."""
    env, motion, cfg = task.env, task.motion, task.cfg
    n, C = env.num_envs, motion.num_clips
    if n != C * episodes:
        raise ValueError(f"the runner has {n} envs; evaluating {C} clips x {episodes} episodes needs {C * episodes}")
    splits = motion.splits or [TRAIN] * C
    dev = task.device
    clip = torch.arange(n, device=dev) % C
    k = torch.arange(n, device=dev) // C
    start = start_frames(motion.clip_len_t[clip].long(), k, episodes, motion.cfg)
    task.start_episodes(clip, start)
    planned = env.episode_limit_t.clone().long()
    T = int(planned.max())

    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = torch.zeros(n, device=dev)
    sums = Tally(EPISODE_SUMS, (n,), device=dev)
    upright = torch.zeros(n, dtype=torch.bool, device=dev)
    tau = wp.to_torch(env.tau)
    # per step, on the device (no host sync in the loop): Psi(s_r) before the step, the step's (p_r, p_h) pair
    # (p_r before resets), and which envs were still in their first episode
    feats = torch.zeros(T, n, 15, device=dev)
    p_r_log, p_h_log = torch.zeros(T, n, env.p_r_dim, device=dev), torch.zeros(T, n, P_H_DIM, device=dev)
    alive_log = torch.zeros(T, n, dtype=torch.bool, device=dev)
    follow_log = torch.zeros(T, n, len(FOLLOW_COLUMNS), device=dev)
    obs = observe(task) if observe else task.observations()
    t_end = T
    noise = action_noise(stochastic, dev, seed)
    recorder = FallRecorder(env, round(FALL_WINDOW_S / cfg.env.policy_dt)) if falls else None
    dr = env.randomization
    kick = dr.kick if dr is not None and dr.pushes else None  # (N, 2) this step's push [m/s], 0 where none
    with torch.no_grad():
        for t in range(T):
            s_r = env.obs["s_r"]
            feats[t] = torch.cat([s_r[:, S_R_LIN_VEL], s_r[:, S_R_JOINT_POS]], 1)
            alive_log[t] = alive
            obs, _, dones, info = task.step(policy.act_inference(obs, noise))
            landed = None if kick is None else kick.abs().sum(1) > 0  # (N,) a push reached the base this step
            if recorder is not None:
                recorder.record(t, alive, info, env.final_obs, kick, landed)
            if observe:
                obs = observe(task)
            p_r_log[t], p_h_log[t] = info["p_r"], info["p_h"]
            follow_log[t] = _root_signals(env.final_obs["s_r"], env.root_reference)
            a = alive.float()
            terms = info["terms"]
            limit_count = -terms["r_lim"] if not cfg.env.reward.soft_limits else (terms["r_lim"] < 0).float()
            sums["r_root"] += a * terms["r_root"]
            sums["torque"] += a * tau.norm(dim=1)
            sums["limit_count"] += a * limit_count
            # planar speeds of the base and of the step's s̄_root, over the steps that did not end the episode
            # (there the observed base is already the reset one)
            m = a * (~dones).float()
            v_base, v_ref = env.planar_speeds()
            sums["base_speed"] += m * v_base
            sums["reference_speed"] += m * v_ref
            sums["moving_steps"] += m * torch.ones_like(a)
            if landed is not None:
                sums["pushes"] += a * landed.float()
            steps += a
            upright |= alive & dones & info["time_outs"]
            alive &= ~dones
            if progress and (t % 50 == 0 or t == T - 1):
                progress(t + 1, T)
            if t % 25 == 24 and not bool(alive.any()):  # a sync every 25 steps, to stop once every episode ended
                t_end = t + 1
                break
    with torch.no_grad():
        # ACR: Eq. 8 in full for every method, whatever its reward (R2H-only's H2R is trained as a measurement)
        r_cpd, _, cpd_terms = score_pairs(mappers, p_h_log[:t_end], p_r_log[:t_end], ACR_MODE, return_terms=True)
        sums["r_cpd"].copy_((alive_log[:t_end].float() * r_cpd).sum(0))
    steps_np, sums_np = steps.cpu().numpy(), sums.numpy()
    dt = cfg.env.policy_dt
    results = []
    for i in range(n):
        s = max(steps_np[i], 1.0)
        results.append(EpisodeResult(
            clip=motion.names[int(clip[i])], start_s=float(start[i]) / motion.cfg.rate_hz, steps=int(steps_np[i]),
            planned_steps=int(planned[i]), acr_played=float(sums_np["r_cpd"][i] / s),
            rtr_played=float(sums_np["r_root"][i] / s), upright=bool(upright[i]), torque_nm=float(sums_np["torque"][i] / s),
            limit_violations_per_s=float(sums_np["limit_count"][i] / (s * dt)),
            speed_mps=float(sums_np["base_speed"][i] / max(sums_np["moving_steps"][i], 1.0)),
            ref_speed_mps=float(sums_np["reference_speed"][i] / max(sums_np["moving_steps"][i], 1.0)),
            split=splits[int(clip[i])], pushes=int(sums_np["pushes"][i]),
        ))  # fmt: skip
    live = alive_log[:t_end].cpu()
    f_all = feats[:t_end].cpu()
    features = [f_all[live[:, i], i].numpy() for i in range(n)]
    div_mean, div_std, subset = diversity(np.concatenate(features), div_subset, div_repeats)
    div_by_split = {}
    for name in ordered_splits(r.split for r in results):
        d = diversity(np.concatenate([f for f, r in zip(features, results) if r.split == name]), div_subset, div_repeats)
        div_by_split[name] = {"DIV": d[0], "DIV_std": d[1], "div_subset": d[2]}
    # the two factors of r_cpd = exp(-e_r2h) exp(-e_cycle) (Eq. 8), averaged over the evaluated steps like ACR:
    # how much of the correspondence the cycle term carries (r2h-only trains on the first factor alone)
    totals = cpd_factors(cpd_terms, alive_log[:t_end])
    p_r, p_h = p_r_log[:t_end].cpu(), p_h_log[:t_end].cpu()
    poses = [(p_r[live[:, i], i].numpy(), p_h[live[:, i], i].numpy()) for i in range(n)]
    follow_np = follow_log[:t_end].cpu()
    follow = [_with_heading_rate(follow_np[live[:, i], i].numpy(), dt) for i in range(n)]
    fall_rows = recorder.reports(motion, clip.cpu().numpy(), start.cpu().numpy(), cfg.env.contact_margin, dt,
                                 splits, ranges, pushes=sums_np["pushes"]) if recorder is not None else []
    return Evaluation(str(cfg.motion.motions or "synthetic"), method or cfg.preset, results,
                      div_mean, div_std, subset, div_repeats, totals=totals, poses=poses,
                      actions=f"sampled, seed {seed}" if stochastic else "mean", features=features,
                      div_by_split=div_by_split, falls=fall_rows, follow=follow)


def _root_signals(s_r: torch.Tensor, root_ref: torch.Tensor) -> torch.Tensor:
    """(N, 6) of one step: the base's planar velocity in its heading frame and its heading rate, from s_r (N, 47) at
    the step's end (before any reset); s̄_root's velocity rotated into its heading psi's frame and psi itself (made a
    rate by :func:`_with_heading_rate`), from the step's target (N, 5) = [x, y, vx, vy, psi]."""
    psi = root_ref[:, 4]
    c, s = torch.cos(psi), torch.sin(psi)
    vx, vy = root_ref[:, 2], root_ref[:, 3]
    v_r, w_r = s_r[:, S_R["root_lin_vel"]], s_r[:, S_R["root_ang_vel"]]
    return torch.stack([v_r[:, 0], v_r[:, 1], w_r[:, 2], c * vx + s * vy, -s * vx + c * vy, psi], dim=1)


def _with_heading_rate(signals: np.ndarray, dt: float) -> np.ndarray:
    """One episode's (T, 6) root signals with s̄_root's heading psi (last column) replaced by its rate, the wrapped
    forward difference wrap(psi_{t+1} - psi_t) / dt (the last step repeats the one before; a 1-step episode: 0)."""
    out = signals.copy()
    psi = signals[:, 5]
    rate = np.angle(np.exp(1j * np.diff(psi))) / dt if len(psi) > 1 else np.zeros(0)
    out[:, 5] = np.concatenate([rate, rate[-1:]]) if len(rate) else 0.0
    return out

