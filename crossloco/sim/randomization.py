"""Domain randomisation of :class:`crossloco.sim.env.QuadrupedEnv` (``EnvConfig.randomization``; docs/randomization.md),
and the fixed perturbations of the robustness table (``crossloco robustness``).

What is randomised, and when (ranges: :class:`crossloco.config.RandomizationConfig`)::

    env built     trunk mass, trunk centre of mass, joint armature      Newton model -> notify (BODY_INERTIAL,
                                                                        JOINT_DOF_INERTIAL): MuJoCo's constants
    every reset   ground friction, kp / kd / effort-limit factors,      kernels write Newton's model arrays, then
                  joint damping, action latency, first push             notify (SHAPE, JOINT_DOF_FORCE), captured
    every step    pushes (base velocity kicks) when due                 joint_qd += kick, before the physics
                  latency: previous targets for the first k substeps    control.joint_target_q per substep
                  observation noise on the policy's s_r                 a second buffer: p_r, rewards stay clean

Everything per reset and per step runs inside the env's step, so on CUDA it stays one graph launch: Newton's
``SolverMuJoCo.notify_model_changed`` records only device work while a graph is captured, and for shape and
joint-force properties it is a handful of small kernels (the per-world ``geom_friction``, ``actuator_gainprm`` /
``biasprm``, ``jnt_actfrcrange``, ``dof_damping`` of MuJoCo Warp). Mass, centre of mass and armature are the
exception: MuJoCo derives constants from them (``body_subtreemass``, ``body_invweight0``, ``dof_invweight0``; the
last two set the softness of contacts and joint limits, and moved by up to 18% for +3 kg and 3 cm), and
recomputing those (``mujoco_warp.set_const_0``: a solve per DOF and per body row, hundreds of launches for every
world) each step would cost about as much as the physics. So they are drawn once per env when the env is built,
as legged_gym, IsaacLab's locomotion tasks (``mode="startup"``) and MuJoCo Playground do, and MuJoCo's constants are
recomputed exactly then; across thousands of envs the policy still sees the whole range.

Samples are reproducible: each is a hash of (seed, what, env, episode, step) (kernels/randomization.py), the seed
being the run's (``TrainConfig.seed``, offset per process) and the counters part of :meth:`QuadrupedEnv.state_dict`.
Friction: MuJoCo takes the larger of the two geoms' frictions, so the ground's is set to 0 and every shape of env i
carries env i's value. Observation noise goes on a copy of s_r that only the policy reads
(:attr:`QuadrupedEnv.policy_s_r`); p_r, the rewards, the mappers and the evaluation features see the true state.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp

import newton
from crossloco.config import RandomizationConfig
from crossloco.kernels import randomization as dr_k

__all__ = ["DomainRandomization", "NOMINAL", "PERTURBATIONS", "perturbation_overrides"]

PER_RESET = newton.ModelFlags.SHAPE_PROPERTIES | newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES
PER_ENV = newton.ModelFlags.BODY_INERTIAL_PROPERTIES | newton.ModelFlags.JOINT_DOF_INERTIAL_PROPERTIES
GAIN_COLUMNS = ("kp_scale", "kd_scale", "effort_scale", "joint_damping")  # DomainRandomization.gains[..., k]

# every quantity at the asset's own value (friction 1 is every robot asset's, and legged_gym's plane), no noise, no
# pushes: randomisation on, nothing randomised. A perturbation changes one of these.
NOMINAL = {
    "friction": (1.0, 1.0), "kp_scale": (1.0, 1.0), "kd_scale": (1.0, 1.0), "effort_scale": (1.0, 1.0),
    "joint_damping": (0.0, 0.0), "latency_s": (0.0, 0.0), "push_velocity": (0.0, 0.0), "base_mass_kg": (0.0, 0.0),
    "base_com_m": 0.0, "joint_armature": (0.0, 0.0), "noise_level": 0.0,
}  # fmt: skip

# the robustness table's conditions: name -> RandomizationConfig fields on top of NOMINAL. Pushes come every
# ``push_interval_s`` (perturbation_overrides), in a direction drawn from the run's seed.
PERTURBATIONS = {
    "push-0.5": {"push_velocity": (0.5, 0.5)},
    "push-1.0": {"push_velocity": (1.0, 1.0)},
    "friction-0.4": {"friction": (0.4, 0.4)},
    "friction-1.2": {"friction": (1.2, 1.2)},
    "latency-10ms": {"latency_s": (0.01, 0.01)},
    "latency-20ms": {"latency_s": (0.02, 0.02)},
    "payload+3kg": {"base_mass_kg": (3.0, 3.0)},
    "payload-3kg": {"base_mass_kg": (-3.0, -3.0)},
}


def perturbation_overrides(name: str, push_interval_s: float = 2.0) -> dict:
    """The :func:`crossloco.config.override` keywords of condition ``name`` ("nominal" or a key of
    :data:`PERTURBATIONS`) for a trained policy's TrainConfig: "nominal" turns randomisation off, a perturbation
    turns it on with :data:`NOMINAL` plus its own change, pushes every ``push_interval_s``."""
    if name == "nominal":
        return {"env__randomization__enabled": False}
    if name not in PERTURBATIONS:
        raise ValueError(f"unknown condition {name!r}; choose from nominal, {', '.join(PERTURBATIONS)}")
    fields = {**NOMINAL, **PERTURBATIONS[name], "push_interval_s": (push_interval_s, push_interval_s)}
    return {"env__randomization__enabled": True, **{f"env__randomization__{k}": v for k, v in fields.items()}}


def _check(cfg: RandomizationConfig, trunk_mass: float) -> None:
    """``ValueError`` naming the first range that makes no sense."""
    ranges = {"friction": 0.0, "kp_scale": 1e-6, "kd_scale": 0.0, "effort_scale": 1e-6, "joint_damping": 0.0,
              "latency_s": 0.0, "push_velocity": 0.0, "push_interval_s": 1e-6, "joint_armature": 0.0,
              "base_mass_kg": 1e-3 - trunk_mass}  # fmt: skip
    for name, minimum in ranges.items():
        lo, hi = getattr(cfg, name)
        if not (math.isfinite(lo) and math.isfinite(hi) and minimum <= lo <= hi):
            raise ValueError(f"randomization.{name} must be (low, high) with {minimum:g} <= low <= high, got {(lo, hi)}")
    for name in ("base_com_m", "noise_level", "noise_lin_vel", "noise_ang_vel", "noise_dof_pos", "noise_dof_vel",
                 "noise_orientation"):
        if not getattr(cfg, name) >= 0.0:
            raise ValueError(f"randomization.{name} must be >= 0, got {getattr(cfg, name)}")


class DomainRandomization:
    """The randomisation of one env, built by :class:`crossloco.sim.env.QuadrupedEnv` when
    ``cfg.randomization.enabled``; the env calls :meth:`on_reset`, :meth:`before_physics`, :meth:`before_substep` and
    :meth:`observe` from its step. The samples of every env are readable as torch views: ``friction`` (N,), ``gains``
    (N, 12, 4) (the factors of kp, kd and the effort limit and the joint damping, :data:`GAIN_COLUMNS`), ``latency``
    (N,) substeps, ``kick`` (N, 2) this step's push [m/s], ``mass_delta`` (N,) [kg], ``com_delta`` (N, 3) [m],
    ``armature`` (N, 12) [kg m^2]."""

    def __init__(self, env, cfg: RandomizationConfig, seed: int):
        self.env, self.cfg, self.seed = env, cfg, int(seed)
        self._check_and_convert(cfg, env.scene.trunk_mass)
        n, nj = env.num_envs, env.num_joints
        z = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
        self.episode_wp = z(n, dtype=wp.int32)  # episodes started per env (the counter of the reset samples)
        self.friction_wp, self.gains_wp, self.latency_wp = z(n), z(n, nj, 4), z(n, dtype=wp.int32)
        self.push_next_wp, self.held_targets_wp, self.kick_wp = z(n, dtype=wp.int32), z(n, nj), z(n, dtype=wp.vec2)
        self.mass_delta_wp, self.com_delta_wp, self.armature_wp = z(n), z(n, dtype=wp.vec3), z(n, nj)
        self.s_r_policy = z(n, env.s_r.shape[1]) if self.noise else env.s_r
        # the curriculum's share of the friction and push ranges (1: all of them; set_difficulty), read by the kernels
        # from the device, so that a captured step follows it
        self.difficulty_wp = wp.ones(1, dtype=float)
        sc = env.scene
        self._nominal = [wp.array(a, dtype=float) for a in (sc.kp, sc.kd, sc.effort_limit)]
        t = wp.to_torch
        for name in ("friction", "gains", "latency", "kick", "mass_delta", "com_delta", "armature"):
            setattr(self, name, t(getattr(self, f"{name}_wp")))
        m = env.model
        ground = np.flatnonzero(m.shape_body.numpy() < 0)  # the ground plane, shared by every env
        mu = m.shape_material_mu.numpy()
        mu[ground] = 0.0
        m.shape_material_mu.assign(mu)
        if cfg.base_mass_kg != (0.0, 0.0) or cfg.base_com_m > 0.0 or cfg.joint_armature != (0.0, 0.0):
            self._apply_body_params()

    def _check_and_convert(self, cfg: RandomizationConfig, trunk_mass: float) -> None:
        _check(cfg, trunk_mass)
        sim_dt, policy_dt = self.env.cfg.sim_dt, self.env.cfg.policy_dt
        self.latency_range = wp.vec2i(*(round(s / sim_dt) for s in cfg.latency_s))
        self.push_wait = wp.vec2(*(s / policy_dt for s in cfg.push_interval_s))
        self.pushes = cfg.push_velocity[1] > 0.0
        self.lags = self.latency_range[1] > 0
        # the per-reset ranges as the sampling kernel takes them (a push never due when there are no pushes)
        self._episode_ranges = [wp.vec2(*getattr(cfg, name)) for name in ("friction", *GAIN_COLUMNS)]
        self._episode_ranges += [self.latency_range, self.push_wait if self.pushes else wp.vec2(2e9, 2e9)]
        self._push_speed = wp.vec2(*cfg.push_velocity)
        lv = cfg.noise_level
        self.noise_scales = [lv * cfg.noise_orientation, lv * cfg.noise_dof_pos, lv * cfg.noise_lin_vel,
                             lv * cfg.noise_ang_vel, lv * cfg.noise_dof_vel]  # fmt: skip
        self.noise = any(s > 0.0 for s in self.noise_scales)

    def _apply_body_params(self) -> None:
        """Trunk mass, centre of mass and armature per env into Newton's model, then MuJoCo's derived constants."""
        env, cfg, sc, m = self.env, self.cfg, self.env.scene, self.env.model
        wp.launch(
            dr_k.apply_body_params,
            dim=env.num_envs,
            inputs=[
                self.seed, wp.vec2(*cfg.base_mass_kg), cfg.base_com_m, wp.vec2(*cfg.joint_armature), sc.trunk_mass,
                wp.vec3(*sc.trunk_com), wp.mat33(*sc.trunk_inertia.ravel()), sc.bodies_per_env, sc.dofs_per_env,
                env.joint_dof,
            ],
            outputs=[
                m.body_mass, m.body_inv_mass, m.body_com, m.body_inertia, m.body_inv_inertia, m.joint_armature,
                self.mass_delta_wp, self.com_delta_wp, self.armature_wp,
            ],
        )  # fmt: skip
        env.solver.notify_model_changed(PER_ENV)

    # ------------------------------------------------------------------ called from the env's step
    def on_reset(self) -> None:
        """Fresh episode samples for the envs in ``env.reset_mask``, published to the solver (every env's values:
        the others are unchanged)."""
        env = self.env
        wp.launch(
            dr_k.sample_episode_params,
            dim=env.num_envs,
            inputs=[env.reset_mask, self.seed, *self._episode_ranges, env.default_q_wp, self.difficulty_wp],
            outputs=[
                self.episode_wp, self.friction_wp, self.gains_wp, self.latency_wp, self.push_next_wp,
                self.held_targets_wp,
            ],
        )  # fmt: skip
        self.publish()

    def publish(self) -> None:
        """Every env's friction, gains, effort limits and damping into Newton's model and on to MuJoCo Warp."""
        env, sc, m = self.env, self.env.scene, self.env.model
        wp.launch(
            dr_k.write_episode_params,
            dim=env.num_envs,
            inputs=[self.friction_wp, self.gains_wp, *self._nominal, sc.shapes_per_env, sc.dofs_per_env, env.joint_dof],
            outputs=[m.shape_material_mu, m.joint_target_ke, m.joint_target_kd, m.joint_effort_limit, m.joint_damping],
        )
        env.solver.notify_model_changed(PER_RESET)

    def before_physics(self) -> None:
        """Pushes that are due, and the latency's hold of the previous targets (after ``joint_targets``)."""
        env = self.env
        if self.pushes:
            wp.launch(
                dr_k.push_bases,
                dim=env.num_envs,
                inputs=[self.seed, self._push_speed, self.push_wait, env.dofs_per_env, self.difficulty_wp,
                        self.episode_wp, env.episode_step],
                outputs=[self.push_next_wp, env.state_0.joint_qd, self.kick_wp],
            )  # fmt: skip
        if self.lags:
            wp.launch(
                dr_k.hold_targets,
                dim=(env.num_envs, env.num_joints),
                inputs=[self.latency_wp, env.coords_per_env, env.joint_coord],
                outputs=[self.held_targets_wp, env.control.joint_target_q],
            )

    def before_substep(self, substep: int) -> None:
        """Envs whose latency ends at ``substep`` (>= 1) get this step's targets."""
        if self.lags and substep > 0:
            env = self.env
            wp.launch(
                dr_k.release_targets,
                dim=(env.num_envs, env.num_joints),
                inputs=[substep, self.latency_wp, env.coords_per_env, env.joint_coord, self.held_targets_wp],
                outputs=[env.control.joint_target_q],
            )

    def observe(self) -> None:
        """The policy's noisy copy of s_r (after the step's resets and observations)."""
        if self.noise:
            env = self.env
            wp.launch(
                dr_k.observation_noise,
                dim=env.num_envs,
                inputs=[self.seed, self.episode_wp, env.episode_step, env.s_r, *self.noise_scales],
                outputs=[self.s_r_policy],
            )

    def set_difficulty(self, share: float) -> None:
        """The curriculum: pushes at ``share`` (in [0, 1]) of their sampled speed and frictions ``share`` of the way
        from 1 to their sample, from the next push and reset on (RandomizationConfig.curriculum_iterations)."""
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"a curriculum share is in [0, 1], not {share}")
        wp.to_torch(self.difficulty_wp).fill_(float(share))

    # ------------------------------------------------------------------ checkpoints
    def state_arrays(self) -> dict[str, wp.array]:
        """The per-env counters and samples the next step depends on (part of the env's state_dict)."""
        return {"dr_episode": self.episode_wp, "dr_friction": self.friction_wp, "dr_gains": self.gains_wp,
                "dr_latency": self.latency_wp, "dr_push_next": self.push_next_wp,
                "dr_held_targets": self.held_targets_wp}  # fmt: skip

    def samples(self) -> dict[str, np.ndarray]:
        """Every env's current samples as NumPy arrays (host copies), for tests and reports."""
        out = {k: getattr(self, k).detach().cpu().numpy().copy() for k in ("friction", "latency", "kick", "mass_delta",
                                                                              "com_delta", "armature")}
        gains = self.gains.detach().cpu().numpy()
        out.update({name: gains[..., k].copy() for k, name in enumerate(GAIN_COLUMNS)})
        return out


def policy_view(env) -> torch.Tensor:
    """The s_r (N, 47) the policy reads: the noisy copy with observation noise, else the env's own s_r."""
    dr = env.randomization
    return wp.to_torch(dr.s_r_policy) if dr is not None and dr.noise else env.obs["s_r"]
