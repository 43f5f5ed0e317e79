"""The CrossLoco task: the robot's env playing human motion, shaped like rsl_rl's VecEnv.

``task.step(actions) -> (obs, rewards, dones, extras)``, one 50 Hz policy step of every env::

    s̄_root, p_h <- motion library, one step ahead          targets for the step's end
    env.step(a): physics, observations, r_root, r_tor, r_lim, terminations, resets (one CUDA graph)
    [deepmimic preset: r_imit from the step's final state and the engineered robot reference]
    the library advances; ended envs sample a new clip and start again

``rewards`` is the env's weighted total (plus w_imitation r_imit): everything but the learned term. r_cpd needs
the mappers, which learn from the robot's own poses, so the runner scores it after the rollout from the pairs
the task hands out in ``extras`` ("p_h", and "p_r" before any reset) and adds w_cpd r_cpd to the stored rewards
(:meth:`crossloco.learn.runner.Runner.rollout`). Evaluation and export do the same per step
(:func:`crossloco.learn.mappers.score_pairs`). The terms, their weights and who computes each are one table,
crossloco/sim/reward_terms.py; every weighted sum outside the env's kernel is its :func:`~.reward_terms.total`.

The policy input is ``[s_r (47) | x_h (188)]`` (paper Sec. 4.2), then e_root (3) with ``env.observe_root_error``
and the s_r of the last k steps with ``env.s_r_history`` = k (:func:`crossloco.sim.layout.policy_input`,
crossloco/sim/history.py); s_r's size, and the actions', follow the robot's joint count (12: 47).
Human motion is scaled to the robot's standing base height (:func:`crossloco.robot.embodiment.motion_base_height`).
"""

from __future__ import annotations

import functools

import torch
import warp as wp

from crossloco.config import TrainConfig, override
from crossloco.core import distributed as dist
from crossloco.core.interop import launch_on_torch_stream
from crossloco.kernels import imitation as imit_k
from crossloco.motion.clips import TRAIN
from crossloco.motion.human import P_H_DIM
from crossloco.robot.embodiment import motion_base_height
from crossloco.robot.retarget import retarget

from . import reward_terms
from .env import QuadrupedEnv
from .history import SRHistory
from .layout import policy_input, policy_input_dim
from .motion_library import MotionLibrary
from .privileged import PRIVILEGED_DIM, critic_input, nominal_state, privileged_state

__all__ = ["CrossLocoTask"]


class CrossLocoTask:
    """``CrossLocoTask(cfg, motions=None, part="train")``: env, motion library, episodes, observations and the
    imitation reward of ``cfg``. ``part``: the clips of the motion set to play, "train" (its training split) or
    "all" (evaluation and export: held-out clips too, labelled in ``motion.splits``). ``num_envs`` is this
    process's share of ``cfg.env.num_envs`` (data-parallel runs split the envs evenly). ``cfg`` is read, never
    written (``self.cfg`` is it): a training run's split is resolved before (``motion.train_clips``,
    :func:`crossloco.learn.runner.resolve_config`); without it, part "train" plays the hash rule's clips."""

    def __init__(self, cfg: TrainConfig, motions: MotionLibrary | None = None, part: str = TRAIN):
        rank, world = dist.rank(), dist.world_size()
        if cfg.env.num_envs % world:
            raise ValueError(f"{cfg.env.num_envs} envs do not split evenly over {world} processes")
        env_cfg = override(cfg.env, num_envs=cfg.env.num_envs // world)
        if world > 1 and env_cfg.device.startswith("cuda"):
            env_cfg = override(env_cfg, device=f"cuda:{rank}")
        self.env = QuadrupedEnv(cfg=env_cfg, seed=cfg.seed + 1000 * rank)  # the domain randomisation's seed
        self.device = self.env.torch_device
        self.num_envs = n = self.env.num_envs
        self.reward_weights = reward_terms.weights(cfg.env.reward)  # term -> weight
        self.imitation = self.reward_weights["r_imit"] != 0.0
        # the deepmimic preset's leg model: the robot's, from its URDF (as sim2sim and `export mjcf` read it)
        self._legs = self.env.robot.description.leg_geometry() if self.imitation or cfg.motion.retarget else None
        self.motion = motions or self._motion_library(cfg, env_cfg.device, part)
        self.cfg = cfg
        self.motion.bind(n, seed=cfg.seed + 1000 * rank)
        self.num_obs = policy_input_dim(self.motion.x_h_dim, cfg.env.observe_root_error, self.env.num_joints,
                                        cfg.env.s_r_history)
        # the s_r of the last k steps, as the policy read them
        self.history = SRHistory.starting_at(self.env.policy_s_r, cfg.env.s_r_history)
        self.num_actions = self.env.num_joints
        # the critic's input: the policy's, or with an asymmetric critic the true s_r and the privileged state
        self.num_critic_obs = self.num_obs + (PRIVILEGED_DIM if cfg.network.privileged_critic else 0)
        self._nominal_privileged = (nominal_state(n, self.device) if cfg.network.privileged_critic
                                    and self.env.randomization is None else None)  # without randomisation: constant
        self.r_imit = torch.zeros(n, device=self.device)
        self.p_h = torch.zeros(n, P_H_DIM, device=self.device)  # p_h of the step's pair (one step ahead)
        if self.imitation:
            self._setup_imitation()
        self._start_episodes()

    def _motion_library(self, cfg: TrainConfig, device: str, part: str) -> MotionLibrary:
        """The motion set of ``cfg``, scaled to the robot's base height, with the robot's reference per clip for
        the deepmimic preset (``motion.retarget``)."""
        mcfg = override(cfg.motion, robot_base_height=motion_base_height(cfg.motion, cfg.env.robot))
        reference = None
        if mcfg.retarget:
            reference = functools.partial(retarget, legs=self._legs, default_pose=self.env.robot.default_pose,
                                          smoothing_s=mcfg.root_smoothing_s, gait=mcfg.retarget_gait)
        return MotionLibrary.from_path(mcfg.motions, device, mcfg, part=part, reference=reference)

    # ------------------------------------------------------------------ episodes
    def _start_episodes(self) -> None:
        """Every env at its spawn state on a freshly sampled clip."""
        self.env.reset()
        self.motion.reset(None)
        self._sync_episode_limits(None)
        if self.history is not None:
            self.history.restart(self.env.policy_s_r)

    def reset(self) -> torch.Tensor:
        """Every env at its spawn state on a freshly sampled clip; returns the observations."""
        self._start_episodes()
        return self.observations()

    def start_episodes(self, clips, starts=None, env_ids=None) -> None:
        """Put envs ``env_ids`` (all if None) at their spawn state, playing ``clips`` (clip indices, one per env)
        from frames ``starts`` (0 if None); evaluation, export and benchmarks play chosen clips this way."""
        m, dev = self.motion, self.device
        ids = torch.arange(self.num_envs, device=dev) if env_ids is None else torch.as_tensor(env_ids, device=dev).long()
        clips = torch.as_tensor(clips, device=dev).int().expand(len(ids))
        starts = torch.zeros_like(clips) if starts is None else torch.as_tensor(starts, device=dev).int().expand(len(ids))
        m.clip_t[ids], m.anchor_t[ids], m.frame_t[ids] = clips, starts, starts
        self.env.reset(ids)
        self._sync_episode_limits(None)
        if self.history is not None:
            mask = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
            mask[ids] = True
            self.history.restart(self.env.policy_s_r, mask)

    def _sync_episode_limits(self, mask: torch.Tensor | None) -> None:
        """Episodes end at the clip's last frame, or at the episode length if that comes first."""
        steps = torch.clamp(self.motion.episode_steps(), min=1, max=self.cfg.env.max_episode_steps)
        lim = self.env.episode_limit_t
        if mask is None:
            lim.copy_(steps)
        else:
            torch.where(mask, steps, lim, out=lim)  # in place: one op per step

    # ------------------------------------------------------------------ the step
    def observations(self) -> torch.Tensor:
        """Policy and critic input (N, 235): [s_r (47) | x_h (188)], with ``env.observe_root_error`` then
        e_root (3) (N, 238), s̄_root of the current frame (after a reset, the new clip's start), and with
        ``env.s_r_history`` = k the s_r of the last k steps (N, 238 + k x 47). With the env's observation noise
        (``env.randomization``) s_r is the noisy copy, in the history too; p_r, the rewards and the mappers keep
        the true state. It reads the state and changes nothing: call it as often as needed."""
        e_root = None
        if self.cfg.env.observe_root_error:
            self.motion.reference(0)
            e_root = self.env.root_error(self.motion.root_ref_wp)
        history = None if self.history is None else self.history.flat()
        return policy_input(self.env.policy_s_r, self.motion.features(), e_root, history)  # s_r as observed (noise)

    def critic_observations(self, obs: torch.Tensor) -> torch.Tensor:
        """The critic's input (N, ``num_critic_obs``) beside the policy input ``obs`` of the same state (what
        :meth:`observations` or :meth:`step` returned last): ``obs`` itself, or with ``network.privileged_critic``
        the true s_r and the privileged state appended (crossloco/sim/privileged.py)."""
        if not self.cfg.network.privileged_critic:
            return obs
        priv = self._nominal_privileged if self._nominal_privileged is not None else privileged_state(self.env)
        return critic_input(obs, self.env.obs["s_r"], priv)

    def step(self, actions: torch.Tensor):
        """One policy step with ``actions`` (N, 12). Returns ``(obs, rewards (N,), dones (N,), extras)``; extras:
        "terms" (the unweighted terms of :data:`~.reward_terms.NAMES` but r_cpd, each (N,)), "p_h" (N, 23) and "p_r"
        (N, 17), the step's pair for r_cpd and L_r2r (p_r before any reset), "time_outs", "falls", "term_bits"
        (N,). All are views the next step overwrites."""
        root_ref, p_h = self.motion.reference(1)
        self.p_h.copy_(p_h)  # the library's buffer: observations() below overwrites it with the next frame's
        self.env.root_reference.copy_(root_ref)
        if self.history is not None:  # the s_r this step's actions answered joins the history (the step overwrites it)
            self.history.push(self.env.policy_s_r)
        result = self.env.step(actions)
        if self.history is not None:  # a new episode's history is its spawn state
            self.history.restart(self.env.policy_s_r, result.dones)
        rewards, terms = result.rewards["total"], {k: result.rewards[k] for k in reward_terms.ENV_TERMS}
        if self.imitation:  # the baseline's tracking reward, of the state before any reset
            self._imitation_reward()
            rewards = reward_terms.total({"r_imit": self.r_imit}, self.reward_weights, rewards)
            terms["r_imit"] = self.r_imit
        self.motion.advance(result.dones)
        self._sync_episode_limits(result.dones)
        extras = {"terms": terms, "p_h": self.p_h, "p_r": result.final_obs["p_r"], **result.info}
        return self.observations(), rewards, result.dones, extras

    def planar_speeds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Planar speed [m/s] of the base (as observed: a reset env's spawn state) and of the step's s̄_root, (N,) each."""
        return self.env.planar_speeds()

    # ------------------------------------------------------------------ the deepmimic preset's reward
    def _setup_imitation(self) -> None:
        ic, n = self.cfg.env.imitation, self.num_envs
        f = lambda *v: torch.tensor(v, dtype=torch.float32, device=self.device)  # noqa: E731
        self._imit_w = f(ic.w_pose, ic.w_velocity, ic.w_end_effector, ic.w_root_pose, ic.w_root_velocity)
        self._imit_k = f(ic.k_pose, ic.k_velocity, ic.k_end_effector, ic.k_root_position, ic.k_root_rotation,
                         ic.k_root_velocity)
        self.imit_terms = torch.zeros(n, 5, device=self.device)
        self._imit_nonfinite = torch.zeros(n, dtype=torch.int32, device=self.device)
        self._imit_ref = torch.zeros(n, self.motion.ref_table.shape[1], device=self.device)  # gathered each step
        t, env = wp.from_torch, self.env  # Warp views of the tensors the kernel reads and writes, wrapped once
        legs = self._legs
        with wp.ScopedDevice(env.device):
            self._imit_legs = [wp.array(legs.hip_pos, dtype=wp.vec3), wp.array(legs.thigh_offset, dtype=float),
                               float(legs.thigh_length), float(legs.calf_length)]
        self._imit_inputs = [t(env.final_obs["s_r"]), t(env.final_obs["root"]), t(env.root_reference), t(self._imit_ref),
                             t(self._imit_w), t(self._imit_k), *self._imit_legs]
        self._imit_out = [t(self.r_imit), t(self.imit_terms), t(self._imit_nonfinite)]

    def _imitation_reward(self) -> None:
        self.motion.imitation_reference(1, out=self._imit_ref)
        launch_on_torch_stream(imit_k.imitation_reward, self.num_envs, self.env.device, self._imit_inputs, self._imit_out)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        state = {"env": self.env.state_dict(), "motion": self.motion.state_dict()}
        if self.history is not None:
            state["s_r_history"] = self.history.buffer.clone()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.env.load_state_dict(state["env"])
        self.motion.load_state_dict(state["motion"])
        if self.history is not None:  # a checkpoint without one resumes as if every episode had just begun
            if "s_r_history" in state:
                self.history.buffer.copy_(state["s_r_history"])
            else:
                self.history.restart(self.env.policy_s_r)
