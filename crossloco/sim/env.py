"""The batched quadruped environment: N robots on a ground plane, Newton + MuJoCo Warp, state on the device.

The robot is ``EnvConfig.robot`` (:attr:`QuadrupedEnv.robot`, crossloco/robot/embodiment.py); sizes below are for its
12 joints (``num_joints``, ``p_r_dim``, ``s_r_dim``). One policy step (50 Hz) is::

    actions (torch, N x 12) --joint_targets--> PD targets --SolverMuJoCo x decimation--> state
        --robot_observations--> p_r (N x 17), s_r (N x 47), root (N x 5)
        --ground_contacts / check_state--> termination bits; s_r, root copied as the step's final state
        --fused_reward--> r_root, r_tor, r_lim, total --reset_envs--> envs that ended start again

The learned term r_cpd is not the env's: it needs the mappers, which learn from the robot's poses, so the
runner scores it after the rollout from the recorded final states (``final_obs``); ``total`` here is
w_root r_root + w_tor r_tor + w_lim r_lim, the terms of ``ENV_TERMS`` (crossloco/sim/reward_terms.py, the
table of every term). On CUDA the step is captured once as a CUDA graph and launched on torch's current stream:
one graph launch and no host sync per step. Arrays are shared with torch zero-copy (``wp.to_torch``): the tensors returned by :meth:`step` are views of the env's buffers and are overwritten by
the next step (clone what you keep).

PD control runs inside MuJoCo as position actuators (implicit in velocity, so kd is stable at
dt = 5 ms), clipped at the joints' effort limits (``forcerange``); the torques that enter r_tor are
the actuator forces MuJoCo applied in the last physics substep (``qfrc_actuator``).

With ``cfg.randomization.enabled`` the step also randomises friction, motor strength, latency, pushes and the
policy's observation noise, all inside the same captured graph (crossloco/sim/randomization.py); off, the step runs
exactly the kernels it runs without that module. The model and solver are built by crossloco/sim/scene.py.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from crossloco.config import TORQUE_TERMS, EnvConfig
from crossloco.core.interop import launch_on_torch_stream, torch_device_of, torch_stream
from crossloco.kernels import observations as obs_k, rewards as rew_k, terminations as term_k
from crossloco.robot.embodiment import env_robot

from . import layout
from .randomization import DomainRandomization, policy_view
from .reward_terms import ENV_TERMS, TERMS
from .scene import build_scene

COUNT_NAMES = ("resets", "contact", "low_base", "nonfinite", "overflow", "timeout", "solver_iteration_limit")


@dataclass
class StepResult:
    """What :meth:`QuadrupedEnv.step` returns, as torch views on the env's device."""

    obs: dict[str, torch.Tensor]  # "s_r" (N, 47), "p_r" (N, 17), "root" (N, 5); after resets
    rewards: dict[str, torch.Tensor]  # "total" and each of reward_terms.ENV_TERMS ("r_root", "r_tor", "r_lim") (N,)
    dones: torch.Tensor  # (N,) bool: the env ended this step and has been reset (views, like the rest: the next step overwrites them)
    # "term_bits" (N,) int32; "time_outs", "falls" (FALL_BITS set), "lost" (LOST_BITS set: the solver overflowed or
    # the state went non-finite, so the step's final state and rewards are not physics; the env has reset) (N,) bool
    info: dict[str, torch.Tensor]
    final_obs: dict[str, torch.Tensor]  # "s_r", "p_r", "root" at the step's end, before any reset

    def __iter__(self):  # allows ``obs, rewards, dones, info = env.step(a)``
        return iter((self.obs, self.rewards, self.dones, self.info))


class QuadrupedEnv:
    """``QuadrupedEnv(num_envs, device="cpu" | "cuda:0", cfg=EnvConfig(...), seed=0)``: ``cfg.robot``'s robot
    (``robot``: a :class:`crossloco.robot.embodiment.EnvRobot`; its asset, joints, default pose, gains, action scale,
    spawn height, trunk and termination bodies, each overridable in ``cfg``).

    Joint order everywhere (actions, ``p_r``, ``s_r``): the description's, FR, FL, RR, RL x hip, thigh, calf
    (``joint_names``), whatever order Newton's importer gives its DOFs. ``seed`` seeds the domain randomisation
    (``randomization``: a :class:`crossloco.sim.randomization.DomainRandomization`, or None when
    ``cfg.randomization.enabled`` is off); ``policy_s_r`` is the s_r the policy reads (with observation noise, a
    noisy copy of ``obs["s_r"]``, else the same tensor).
    """

    def __init__(self, num_envs: int | None = None, device: str | None = None, cfg: EnvConfig | None = None,
                 seed: int = 0):
        cfg = cfg or EnvConfig()  # read, never written: the arguments give a copy
        given = {"num_envs": num_envs, "device": device}
        cfg = dataclasses.replace(cfg, **{k: v for k, v in given.items() if v is not None})
        if cfg.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {cfg.num_envs}")
        if cfg.reward.torque_term not in TORQUE_TERMS:
            raise ValueError(f"reward.torque_term must be one of {', '.join(TORQUE_TERMS)}, not {cfg.reward.torque_term!r}")
        self.cfg = cfg
        self.robot = robot = env_robot(cfg)
        if robot.num_joints != obs_k.NUM_JOINTS:  # the descriptions require it; the kernels are written for it
            raise ValueError(f"{robot.name} has {robot.num_joints} joints; the env's kernels drive {obs_k.NUM_JOINTS}")
        self.joint_names, self.num_joints = robot.joint_names, robot.num_joints
        self.p_r_dim, self.s_r_dim = layout.p_r_dim(self.num_joints), layout.s_r_dim(self.num_joints)
        self.num_envs = cfg.num_envs
        self.device = wp.get_device(cfg.device)
        self.torch_device = torch_device_of(self.device)
        with wp.ScopedDevice(self.device):
            self.scene = sc = build_scene(cfg, robot, self.num_envs)
            self.model, self.solver, self.observables = sc.model, sc.solver, sc.observables
            self.coords_per_env, self.dofs_per_env = sc.coords_per_env, sc.dofs_per_env
            self.shapes_per_env, self.bodies_per_env = sc.shapes_per_env, sc.bodies_per_env
            self.default_q, self.joint_lower, self.joint_upper = sc.default_q, sc.joint_lower, sc.joint_upper
            self.effort_limit, self.kp, self.kd = sc.effort_limit, sc.kp, sc.kd
            self._joint_coord, self._joint_dof, self._watched = sc.joint_coord, sc.joint_dof, sc.watched
            self.watched_bodies = sc.watched_bodies  # the body of each shape whose ground contact ends an episode
            self._root_com = wp.vec3(*sc.trunk_com)
            self._capacity_bits, self._iteration_bits = sc.capacity_bits, sc.iteration_bits
            self.nconmax, self.njmax = sc.nconmax, sc.njmax  # contact slots and constraint rows per world
            self._allocate()
            # domain randomisation (EnvConfig.randomization), seeded with ``seed``; None: off, the step untouched
            self.randomization = DomainRandomization(self, cfg.randomization, seed) if cfg.randomization.enabled else None
        self.policy_s_r = policy_view(self)  # the s_r the policy reads: with observation noise, a noisy copy
        self._graph = None
        self.reset()

    def _allocate(self) -> None:
        n, m = self.num_envs, self.model
        self.state_0, self.state_1 = m.state(), m.state()
        self.control = m.control()
        self.init_q = wp.clone(m.joint_q)
        self.init_target_q = wp.array(m.joint_target_q.numpy()[: self.coords_per_env], dtype=float)
        q0 = self.init_q.numpy().reshape(n, self.coords_per_env)
        self.env_origin = wp.array(q0[:, :3] - np.array([0.0, 0.0, self.robot.spawn_height]), dtype=wp.vec3)

        self.joint_coord = wp.array(self._joint_coord, dtype=int)
        self.joint_dof = wp.array(self._joint_dof, dtype=int)
        self.watched_shapes = wp.array(self._watched, dtype=int)
        self.default_q_wp = wp.array(self.default_q, dtype=float)
        self.lower_wp = wp.array(self.joint_lower, dtype=float)
        self.upper_wp = wp.array(self.joint_upper, dtype=float)

        z = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
        nj = self.num_joints
        self.actions = z(n, nj)  # the policy's raw actions, copied in from torch each step
        self.prev_action = z(n, nj)  # clipped actions of the last step (part of s_r)
        self.s_r = z(n, self.s_r_dim)
        self.root = z(n, obs_k.ROOT_DIM)
        self.s_r_final, self.root_final = z(n, self.s_r_dim), z(n, obs_k.ROOT_DIM)  # before the step's resets
        self.root_ref = z(n, obs_k.ROOT_DIM)  # s̄_root: written by the motion library (default: stand still)
        self.e_root = z(n, obs_k.ROOT_ERROR_DIM)  # the optional observation e_root (root_error)
        self.clearance = z(n, len(self._watched))  # watched_clearance's output, written on demand
        self.tau = z(n, nj)
        # what r_tor's norm is taken of: the clipped action (the paper's -||a_t||) or the applied torque
        self._r_tor_of = self.prev_action if self.cfg.reward.torque_term == "action" else self.tau
        # fused_reward's r_cpd input: r_cpd is scored after the step (reward_terms: "mappers"), so it stays 0, with
        # weight 0 in the env's total
        self._no_r_cpd = z(n)
        for name in ENV_TERMS:  # the kernel's outputs, one array per term of the table (self.r_root, ...)
            setattr(self, name, z(n))
        self._term_arrays = [getattr(self, name) for name in ENV_TERMS]
        # fused_reward's weights (w_cpd, w_root, w_tor, w_lim): the env's terms' from the config, 0 for the others;
        # built once, as the config is never rewritten
        self._fused_weights = wp.vec4(*(getattr(self.cfg.reward, t.weight) if t.source == "env" else 0.0
                                        for t in TERMS if t.paper))
        self.total = z(n)
        self.reward_nonfinite = z(n, dtype=wp.int32)
        self.bad_action = z(n, dtype=wp.int32)
        self.overflow = z(n, dtype=wp.int32)
        self.term = z(n, dtype=wp.int32)
        self.reset_mask = z(n, dtype=wp.int32)
        # the step's flags, from term; lost: the step's outcome is not physics (solver overflow, non-finite state)
        self.done, self.time_out, self.fall, self.lost = (z(n, dtype=wp.bool) for _ in range(4))
        self.episode_step = z(n, dtype=wp.int32)
        # per-env time-out in policy steps: the episode length, lowered by the motion library to the steps
        # left in each env's clip (episodes end at the clip's end)
        self.episode_limit = wp.full(n, self.cfg.max_episode_steps, dtype=wp.int32)
        self.counts_array = z(len(COUNT_NAMES), dtype=wp.int64)
        self.bad_action_count = z(1, dtype=wp.int64)
        self.root_distance_count = z(1, dtype=wp.int64)  # TERM_ROOT_DISTANCE terminations

        # p_r is the first p_r_dim (17) columns of s_r (paper: s_r contains p_r): views, no second copy per step
        self.p_r_joints = self.s_r[:, 5 : self.p_r_dim]  # (N, 12) joint angles (the end of p_r), input of r_lim
        t = wp.to_torch
        self._torch = {
            "actions": t(self.actions),
            "s_r": t(self.s_r),
            "root": t(self.root),
            "root_ref": t(self.root_ref),
            "e_root": t(self.e_root),
            "term": t(self.term),
            "done": t(self.done),
            "time_out": t(self.time_out),
            "fall": t(self.fall),
            "lost": t(self.lost),
        }
        s_r = self._torch["s_r"]
        self.obs = {"s_r": s_r, "p_r": s_r[:, : self.p_r_dim], "root": self._torch["root"]}
        s_r_final = t(self.s_r_final)
        self.final_obs = {"s_r": s_r_final, "p_r": s_r_final[:, : self.p_r_dim], "root": t(self.root_final)}
        self.rewards = {"total": t(self.total), **{name: t(getattr(self, name)) for name in ENV_TERMS}}
        self.root_reference = self._torch["root_ref"]
        self.episode_limit_t = t(self.episode_limit)  # (N,) int32, writable from torch
        self.episode_step_t = t(self.episode_step)  # (N,) int32, steps since each env's last reset

    # ------------------------------------------------------------------ the step
    def _step(self) -> None:
        """The whole step (captured on CUDA as one graph)."""
        self._physics_and_observe()
        self._reward_and_reset()

    def _physics_and_observe(self) -> None:
        """Targets, physics substeps, observations (kept as the final state) and ground contacts."""
        n, cfg = self.num_envs, self.cfg
        self.bad_action.zero_()
        wp.launch(
            obs_k.joint_targets,
            dim=(n, self.num_joints),
            inputs=[self.actions, self.default_q_wp, self.robot.action_scale, cfg.action_clip, self.coords_per_env,
                    self.joint_coord],
            outputs=[self.prev_action, self.control.joint_target_q, self.bad_action],
        )
        dr = self.randomization
        if dr is not None:
            dr.before_physics()  # pushes that are due; the latency's hold of the previous targets
        self.overflow.zero_()
        for substep in range(cfg.decimation):
            if dr is not None:
                dr.before_substep(substep)
            self.solver.step(self.state_0, self.state_1, self.control, None, cfg.sim_dt, observables=self.observables)
            self.state_0, self.state_1 = self.state_1, self.state_0
            wp.launch(term_k.accumulate_overflow, dim=n, inputs=[self.observables.overflow], outputs=[self.overflow])
        if cfg.decimation % 2 == 1:
            # keep state_0 the same object after every step, so captured graphs and Python agree
            self.state_1.assign(self.state_0)
            self.state_0, self.state_1 = self.state_1, self.state_0
        self._observe()
        wp.copy(self.s_r_final, self.s_r)
        wp.copy(self.root_final, self.root)
        self.term.zero_()
        m = self.model
        wp.launch(
            term_k.ground_contacts,
            dim=(n, len(self._watched)),
            inputs=[
                self.state_0.body_q, m.shape_body, m.shape_transform, m.shape_type, m.shape_scale,
                self.shapes_per_env, self.watched_shapes, 0.0, cfg.contact_margin,
            ],
            outputs=[self.term],
        )
        wp.launch(
            obs_k.gather_joint_dofs,
            dim=(n, self.num_joints),
            inputs=[self.observables.qfrc_actuator, self.dofs_per_env, self.joint_dof],
            outputs=[self.tau],
        )

    def _observe(self) -> None:
        wp.launch(
            obs_k.robot_observations,
            dim=self.num_envs,
            inputs=[
                self.state_0.joint_q, self.state_0.joint_qd, self.coords_per_env, self.dofs_per_env,
                self.joint_coord, self.joint_dof, self._root_com, self.env_origin, self.prev_action,
            ],
            outputs=[self.s_r, self.root],
        )

    def _reward_and_reset(self) -> None:
        """Rewards, final termination bits, resets and fresh observations of reset envs."""
        n, cfg, rc = self.num_envs, self.cfg, self.cfg.reward
        wp.launch(
            rew_k.fused_reward,
            dim=n,
            inputs=[
                self.root, self.root_ref, self._r_tor_of, self.p_r_joints,
                self.lower_wp, self.upper_wp, rc.soft_limit_ratio, int(rc.soft_limits),
                int(rc.torque_term == "torque_squared"), self._no_r_cpd, self._fused_weights,
            ],
            outputs=[*self._term_arrays, self.total, self.reward_nonfinite],
        )
        if cfg.max_root_distance > 0.0:  # before check_state, which counts every env with a bit set as a reset
            wp.launch(
                term_k.root_distance,
                dim=n,
                inputs=[self.root, self.root_ref, cfg.max_root_distance],
                outputs=[self.term, self.root_distance_count],
            )
        wp.launch(
            term_k.check_state,
            dim=n,
            inputs=[
                self.state_0.joint_q, self.state_0.joint_qd, self.coords_per_env, self.dofs_per_env, self.overflow,
                self._capacity_bits, self._iteration_bits, self.reward_nonfinite, self.episode_step, self.episode_limit, self.robot.min_base_height,
            ],
            outputs=[self.term, self.counts_array],
        )
        wp.launch(term_k.count_flags, dim=n, inputs=[self.bad_action], outputs=[self.bad_action_count])
        wp.launch(term_k.flags_from_term, dim=n, inputs=[self.term],
                  outputs=[self.reset_mask, self.done, self.time_out, self.fall, self.lost])
        self._reset_masked()

    def _reset_masked(self) -> None:
        wp.launch(
            term_k.reset_envs,
            dim=self.num_envs,
            inputs=[self.reset_mask, self.init_q, self.coords_per_env, self.dofs_per_env],
            outputs=[
                self.state_0.joint_q, self.state_0.joint_qd, self.control.joint_target_q, self.init_target_q,
                self.solver.mjw_data.qacc_warmstart, self.prev_action, self.episode_step,
            ],
        )
        if self.randomization is not None:
            self.randomization.on_reset()
        self._observe()
        if self.randomization is not None:
            self.randomization.observe()

    # ------------------------------------------------------------------ public API
    def step(self, actions: torch.Tensor) -> StepResult:
        """Advance every env by one policy step (``decimation`` physics steps) with ``actions`` (N, 12)."""
        a = self._torch["actions"]
        if actions.shape != a.shape:
            raise ValueError(f"actions must have shape {tuple(a.shape)}, got {tuple(actions.shape)}")
        a.copy_(actions)
        if self.device.is_cuda and torch.cuda.is_current_stream_capturing():
            # inside a caller's CUDA graph (the runner's rollout): the step's kernels go into that graph, since a
            # graph cannot be launched on a stream that is capturing
            # (and no stream switch that waits on the previous stream: that would join uncaptured work)
            stream = self._torch_stream()
            with wp.ScopedStream(stream, sync_enter=False, sync_exit=False), \
                    wp.ScopedCapture(stream=stream, external=True, capture_mode=wp.CaptureMode.GLOBAL):
                self._step()
        elif self._use_graphs():
            wp.capture_launch(self._graph, stream=self._torch_stream() if self.device.is_cuda else None)
        else:
            with self._scope():
                self._step()
        tt = self._torch  # the flags are views that the next step overwrites, as the observations are
        info = {"term_bits": tt["term"], "time_outs": tt["time_out"], "falls": tt["fall"], "lost": tt["lost"]}
        return StepResult(self.obs, self.rewards, tt["done"], info, self.final_obs)

    def pd_targets(self, actions: torch.Tensor) -> torch.Tensor:
        """The PD position targets (N, 12) [rad] that ``actions`` (N, 12) command, joint order: default_pose +
        action_scale clip(a, -action_clip, action_clip), what ``kernels/observations.joint_targets`` writes."""
        a = actions.clamp(-self.cfg.action_clip, self.cfg.action_clip)
        return wp.to_torch(self.default_q_wp) + self.robot.action_scale * a  # the kernel's own default pose

    def watched_clearance(self) -> torch.Tensor:
        """(N, S) height [m] above the ground of the lowest point of each watched shape (``watched_bodies``) in the
        last simulated state: after a step, for an env that ended it, the state it ended in (resets rewrite the
        joint coordinates, not the body poses). A view the next call overwrites."""
        m = self.model
        launch_on_torch_stream(
            term_k.watched_clearance, (self.num_envs, len(self._watched)), self.device,
            [self.state_0.body_q, m.shape_body, m.shape_transform, m.shape_type, m.shape_scale, self.shapes_per_env,
             self.watched_shapes, 0.0],
            [self.clearance],
        )  # fmt: skip
        return wp.to_torch(self.clearance)

    def root_error(self, root_ref: wp.array) -> torch.Tensor:
        """e_root (N, 3) of the base against ``root_ref`` (N, 5), s̄_root in the layout of ``root``
        (``kernels/observations.root_error``): a view the next call overwrites."""
        launch_on_torch_stream(obs_k.root_error, self.num_envs, self.device, [self.root, root_ref], [self.e_root])
        return self._torch["e_root"]

    def planar_speeds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Planar speed [m/s] of the base and of s̄_root, each (N,), after a step: the base as observed (for an env
        that ended the step, its reset state), s̄_root the step's target."""
        return self.obs["root"][:, 2:4].norm(dim=1), self.root_reference[:, 2:4].norm(dim=1)

    def reset(self, env_ids: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Reset ``env_ids`` (all if None) to the spawn state; other envs are untouched. Returns obs."""
        mask = wp.to_torch(self.reset_mask)
        if env_ids is None:
            mask.fill_(1)
        else:
            mask.zero_()
            mask[torch.as_tensor(env_ids, device=self.torch_device, dtype=torch.long)] = 1
        with self._scope():
            self._reset_masked()
        return self.obs

    def _scope(self):
        """Eager Warp launches go on torch's current stream, so they are ordered with torch's ops."""
        if self.device.is_cuda:
            return wp.ScopedStream(self._torch_stream())
        return wp.ScopedDevice(self.device)

    def _torch_stream(self) -> wp.Stream:
        return torch_stream(self.device)

    def _state_arrays(self) -> dict[str, wp.array]:
        return {
            "joint_q": self.state_0.joint_q, "joint_qd": self.state_0.joint_qd,
            "joint_target_q": self.control.joint_target_q, "prev_action": self.prev_action,
            "episode_step": self.episode_step, "episode_limit": self.episode_limit,
            "qacc_warmstart": self.solver.mjw_data.qacc_warmstart, "counts": self.counts_array,
            "bad_action_count": self.bad_action_count, "root_distance_count": self.root_distance_count,
            **(self.randomization.state_arrays() if self.randomization is not None else {}),
        }  # fmt: skip

    # absent from checkpoints written before they existed, or without randomisation: kept as they are
    _OPTIONAL_STATE = ("root_distance_count", "dr_episode", "dr_friction", "dr_gains", "dr_latency", "dr_push_next",
                       "dr_held_targets")

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything the next step depends on (for checkpoints that resume bit-for-bit), on the CPU."""
        return {k: wp.to_torch(a).detach().cpu().clone() for k, a in self._state_arrays().items()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for k, a in self._state_arrays().items():
            if k not in state and k in self._OPTIONAL_STATE:
                continue
            dst = wp.to_torch(a)
            if tuple(state[k].shape) != tuple(dst.shape):
                raise ValueError(f"env state {k!r} has shape {tuple(state[k].shape)}, this env {tuple(dst.shape)}")
            dst.copy_(state[k])
        with self._scope():
            if self.randomization is not None:
                self.randomization.publish()  # the loaded samples into the model and the solver
            self._observe()
            if self.randomization is not None:
                self.randomization.observe()

    def counts(self) -> dict[str, int]:
        """Totals since construction: resets and each termination reason, plus non-finite actions (host sync)."""
        c = self.counts_array.numpy()
        out = dict(zip(COUNT_NAMES, (int(v) for v in c)))
        out["nonfinite_actions"] = int(self.bad_action_count.numpy()[0])
        out["root_distance"] = int(self.root_distance_count.numpy()[0])
        return out

    # ------------------------------------------------------------------ the step as a graph (CUDA, or Warp's CPU graphs)
    def _use_graphs(self) -> bool:
        if not (self.cfg.use_cuda_graph if self.device.is_cuda else self.cfg.cpu_graph):
            return False
        if self._graph is None:
            self._capture()
        return True

    def discard_graph(self) -> None:
        """Forget the captured step; the next step captures again (after changing what a step does)."""
        self._graph = None

    def _capture(self) -> None:
        saved = self.state_dict()
        with self._scope():
            # one eager step loads every module (capture cannot compile), then back to the state before it
            # (not a reset: a resumed run's envs must continue where the checkpoint left them)
            self._step()
        self.load_state_dict(saved)
        wp.synchronize_device(self.device)
        with wp.ScopedDevice(self.device):  # capture on Warp's own stream (torch's default one cannot capture)
            with wp.ScopedCapture() as capture:
                self._step()
        self._graph = capture.graph

