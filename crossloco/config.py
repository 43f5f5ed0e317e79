"""Configuration as data: one dataclass per concept, defaults from the paper and CrossLoco's Aliengo setup.

Sources: CrossLoco (ICLR 2024) Sec. 4.3 for the reward weights; EasyPaperSniper/CrossLoco's Isaac Gym
config (`aliengo_config.py`, summarised in shared/assets/aliengo/PARAMETERS.md sections 6-8) for the
decimation. What belongs to a robot (its asset, joints, standing pose, PD gains, action scale, spawn height,
termination bodies, standing base height) comes from its description (``EnvConfig.robot``,
crossloco/robot/description.py, resolved by crossloco/robot/embodiment.py): the fields here that name those are None
unless set to override the robot's. Override any field with :func:`override`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path


REPO_ROOT = Path(__file__).resolve().parent.parent


@dataclass
class SolverConfig:
    """MuJoCo Warp (``newton.solvers.SolverMuJoCo``) settings."""

    solver: str = "newton"
    iterations: int = 10
    ls_iterations: int = 20  # 10 hits the limit in falling robots; 20 costs nothing measurable (RESULTS.md)
    # Contact slots and constraint rows per world; None: the robot's worst case, every collision shape under the ground
    # (crossloco/sim/scene.py contact_budget; the Aliengo 92 and 380, the Go2 113 and 464), which no world can exceed.
    # MuJoCo Warp's contacts are one pool of nconmax x worlds; its rows are per world. Each row costs ~150 B per world
    # and each slot ~156 B (Aliengo 106 KiB of solver arrays per world, 6.6 GiB at 65,536 envs; 96 / 320, the sizes
    # before, 98 KiB and 6.1 GiB). Smaller values can overflow: that world is reset before the learner sees its step.
    nconmax: int | None = None
    njmax: int | None = None
    cone: str = "pyramidal"
    # MuJoCo contact time constant [s] (solref = (timeconst, 1)); 0 keeps Newton's 0.02. 0.01 (= 2 dt, the
    # stiffest MuJoCo allows) halves foot penetration, which decides whether the sagging rear knees touch.
    contact_timeconst: float = 0.01


@dataclass
class RewardConfig:
    """r = w_cpd r_cpd + w_root r_root + w_tor r_tor + w_lim r_lim (paper Sec. 4.3)."""

    w_cpd: float = 1.0
    w_root: float = 1.0
    w_tor: float = 1e-4
    w_lim: float = 5.0
    w_imitation: float = 0.0  # the DeepMimic baseline's tracking reward (preset "deepmimic"; ImitationConfig)
    # What r_tor penalises: "torque", -||tau_t|| of the applied joint torque [N m] (the default: the term is a torque
    # penalty in legged_gym, where the paper takes it from); "action", -||a_t|| as the paper's text writes it (preset
    # crossloco-paper; an action is a target offset, so it penalises pose, not effort); "torque_squared", -||tau||^2.
    torque_term: str = "torque"
    soft_limits: bool = False  # False: the paper's -sum 1[q outside limits]; True: legged_gym's distance
    soft_limit_ratio: float = 0.9  # soft limits = midpoint +- ratio * half range (legged_gym)

    @property
    def weights(self) -> tuple[float, float, float, float]:
        return (self.w_cpd, self.w_root, self.w_tor, self.w_lim)


TORQUE_TERMS = ("action", "torque", "torque_squared")  # RewardConfig.torque_term


@dataclass
class ImitationConfig:
    """DeepMimic-style tracking of the retargeted reference (crossloco/robot/retarget.py): each term exp(-k * error).

    Weights and scales from Peng et al., "Learning Agile Robotic Locomotion Skills by Imitating Animals" (RSS 2020,
    Sec. V-A: DeepMimic on a quadruped): w_pose exp(-k_pose sum dq^2), and so on for joint velocity, feet, root
    pose (position and rotation) and root velocity."""

    w_pose: float = 0.5
    w_velocity: float = 0.05
    w_end_effector: float = 0.2
    w_root_pose: float = 0.15
    w_root_velocity: float = 0.1
    k_pose: float = 5.0
    k_velocity: float = 0.1
    k_end_effector: float = 40.0
    k_root_position: float = 20.0
    k_root_rotation: float = 10.0
    k_root_velocity: float = 2.0


@dataclass
class RandomizationConfig:
    """Domain randomisation of the env, off by default (crossloco/sim/randomization.py; docs/randomization.md).

    Ranges are (low, high), sampled uniformly per env; a range (x, x) fixes the quantity, as the robustness table's
    perturbations do (:data:`crossloco.sim.randomization.PERTURBATIONS`). Sources of the ranges: legged_gym
    (``LeggedRobotCfg.domain_rand`` and ``noise``), unitree_rl_gym (Go2/G1 configs), MuJoCo Playground (Go1
    ``randomize.py``), walk-these-ways (Kp/Kd factors) and IsaacLab's ``randomize_actuator_gains``.
    """

    enabled: bool = False
    # sampled again at every reset of an env, inside the captured step
    friction: tuple[float, float] = (0.3, 1.25)  # foot/ground friction (legged_gym 0.5-1.25, unitree_rl_gym 0.1-1.25)
    kp_scale: tuple[float, float] = (0.8, 1.2)  # x PD stiffness, per joint (walk-these-ways 0.8-1.3, IsaacLab)
    kd_scale: tuple[float, float] = (0.8, 1.2)  # x PD damping, per joint
    effort_scale: tuple[float, float] = (0.8, 1.2)  # x effort limit (motor strength), per joint
    joint_damping: tuple[float, float] = (0.0, 0.1)  # passive viscous damping [N m s/rad], per joint (kd is 2)
    latency_s: tuple[float, float] = (0.0, 0.02)  # PD targets lag by this, in whole physics substeps (5 ms)
    push_velocity: tuple[float, float] = (0.0, 1.0)  # planar base kick [m/s], random direction; (0, 0): no pushes
    push_interval_s: tuple[float, float] = (5.0, 10.0)  # between pushes (unitree_rl_gym 5, legged_gym 15)
    # sampled once per env when the env is built (MuJoCo then recomputes its mass-dependent constants)
    base_mass_kg: tuple[float, float] = (-1.0, 3.0)  # added to the trunk's mass (Aliengo 12.23 kg; unitree_rl_gym -1..3)
    base_com_m: float = 0.03  # trunk centre of mass moved by U(-c, c) per axis [m] (Playground 0.05)
    joint_armature: tuple[float, float] = (0.0, 0.02)  # reflected rotor inertia [kg m^2], per joint (nominal 0)
    # uniform noise on the s_r the policy sees, scale * noise_level * U(-1, 1) (legged_gym's noise_scales, raw units)
    noise_level: float = 1.0
    noise_lin_vel: float = 0.1  # [m/s]
    noise_ang_vel: float = 0.2  # [rad/s]
    noise_dof_pos: float = 0.01  # [rad]
    noise_dof_vel: float = 1.5  # [rad/s]
    noise_orientation: float = 0.05  # rotation-vector components [rad] (legged_gym's projected-gravity 0.05)
    # a curriculum on the pushes and the friction: over the first this many training iterations, push speeds grow
    # linearly from 0 and frictions from 1 towards their full ranges (0: the full ranges from the start)
    curriculum_iterations: int = 0


@dataclass
class EnvConfig:
    """The batched quadruped environment. The robot's own numbers come from its description (``robot``); each field
    below that is None by default takes the robot's value (crossloco.robot.embodiment.env_robot), a value overrides
    it."""

    num_envs: int = 16
    device: str = "cpu"
    robot: str = "aliengo"  # a shipped robot (crossloco/robot/descriptions/<name>.toml) or a robot description .toml (docs/robots.md)
    asset: str | None = None  # None: the robot's assets/<name>.usda (a user's .toml: built into ~/.cache/crossloco/assets)
    sim_dt: float = 0.005  # physics step [s]
    decimation: int = 4  # physics steps per policy step: the policy runs at 1 / (0.005 * 4) = 50 Hz
    action_scale: float | None = None  # target = default_pose + action_scale * action; None: the robot's
    action_clip: float = 100.0  # legged_gym's clip_actions
    # the PD target at action 0 [rad]: one value per joint (the robot's joint order), or 3 = hip, thigh, calf of every
    # leg (what checkpoints saved before per-joint poses hold); None: the robot's default_joint_pos
    default_pose: tuple[float, ...] | None = None
    stiffness: float | None = None  # PD kp [N*m/rad]; None: the asset's drive (the robot's kp)
    damping: float | None = None  # PD kd [N*m*s/rad]; None: the asset's drive (the robot's kd)
    spawn_height: float | None = None  # base height at reset [m]; None: the robot's
    env_spacing: float = 2.0  # distance between robots on the ground plane [m]
    episode_length_s: float = 20.0
    min_base_height: float | None = None  # terminate below this base height [m]; None: the robot's
    # end an episode when the planar root is farther than this from s̄_root [m], as CrossLoco's code does (1.73 m);
    # 0: never (the paper's text). Evaluation, export and drive run without it (docs/RESULTS.md: why).
    max_root_distance: float = 1.0
    # append e_root (3: s̄_root in the robot's heading frame, heading error) to the policy and critic input, 235 ->
    # 238. Not in the paper, whose inputs do not say where the reference is (docs/RESULTS.md: without it, no walking)
    observe_root_error: bool = True
    # append the s_r of the last k policy steps (k x 47, newest first, as the policy read them) to the policy and
    # critic input, after e_root: a short history from which the actor can infer what one s_r does not show (a
    # push, a slip, the payload). 0: none (the paper). legged_gym's and rsl_rl's robust policies read one
    s_r_history: int = 0
    # bodies whose ground contact ends an episode: a body counts when its name contains one of these; None: the robot's
    termination_bodies: tuple[str, ...] | None = None
    contact_margin: float = 0.0  # a watched shape at or below the ground plus this counts as touching [m]
    use_cuda_graph: bool = True  # capture the step on CUDA devices
    # replay the step as a Warp CPU graph too: on the CPU, Warp's launches from Python are most of a step's time
    cpu_graph: bool = True
    solver: SolverConfig = field(default_factory=SolverConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)

    @property
    def policy_dt(self) -> float:
        return self.sim_dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        return max(1, round(self.episode_length_s / self.policy_dt))


LOCOMOTION_SPEED = 0.2  # [m/s] s̄_root moving at least this fast is locomotion (the locomotion-distance metrics)


# Fields that came after the first checkpoints, with the value a checkpoint saved before them ran with. A saved
# config that lacks one of them gets this value, not today's default (config_from_checkpoint).
VALUE_BEFORE_FIELD: dict[tuple[str, str], object] = {
    ("EnvConfig", "robot"): "aliengo",  # the only robot before descriptions (its numbers are in those configs)
    ("EnvConfig", "max_root_distance"): 0.0,
    ("EnvConfig", "observe_root_error"): False,
    ("PPOConfig", "reward_scale"): 1.0,
    ("PPOConfig", "amp"): "none",
    ("MapperConfig", "amp"): "none",
    ("MotionConfig", "holdout_fraction"): 0.0,  # runs before the split trained on every clip
    ("MapperConfig", "cycle_gradient"): "joint",  # the only path before the choice (an r2h-only run's H2R: untrained)
    ("MapperConfig", "pose_distance"): "standardized",
    ("MotionConfig", "retarget_gait"): "trot",
}


class ConfigError(TypeError, ValueError):
    """A configuration value the run cannot use, in one line naming its key (``ppo.learning_rate``), the value and what
    is allowed. A ``TypeError`` and a ``ValueError`` both, which is what callers caught before it existed."""


def _type_name(tp) -> str:
    return tp.__name__ if isinstance(tp, type) else str(tp)


def _coerce(key: str, value, tp):
    """``value`` as the field's annotated type ``tp`` (int -> float, list -> tuple, path -> str), or
    :class:`ConfigError`: ``--set env.observe_root_error=False`` must not arrive as the (truthy) string "False"."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        for a in sorted(args, key=lambda a: a is type(None)):  # None last: "a | None" tries a first
            try:
                return _coerce(key, value, a)
            except TypeError:
                pass
    elif tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if _is_bool(value):
            return bool(value)
    elif tp is int:
        if isinstance(value, numbers.Integral) and not _is_bool(value):
            return int(value)
    elif tp is float:
        if isinstance(value, numbers.Real) and not _is_bool(value):
            return float(value)
    elif tp is str:
        if isinstance(value, (str, os.PathLike)):
            return os.fspath(value)
    elif origin is tuple:
        if isinstance(value, (tuple, list)):
            items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
            if len(items) == len(value):
                return tuple(_coerce(key, v, a) for v, a in zip(value, items))
    else:  # dataclasses and anything else: as given
        return value
    raise ConfigError(f"{key} must be {_type_name(tp)}, not {value!r}")


def _fields_of(cfg) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cfg)}


def _leaf_keys(cfg, prefix: str = "") -> list[str]:
    """Every settable key under ``cfg``, dotted (``ppo.learning_rate``)."""
    out = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out += _leaf_keys(value, f"{prefix}{f.name}.") if dataclasses.is_dataclass(value) else [prefix + f.name]
    return out


def _unknown(prefix: str, key: str, cfg) -> ConfigError:
    """The error for a key that names no field, with the nearest keys (difflib): what a typo or a missing section
    (``w_root`` for ``env.reward.w_root``) needs."""
    import difflib

    full = prefix + key.replace("__", ".")
    keys = _leaf_keys(cfg, prefix)
    near = difflib.get_close_matches(full, keys, n=3, cutoff=0.6)
    last = full.rsplit(".", 1)[-1]
    near += [k for k in keys if k.rsplit(".", 1)[-1] == last and k not in near]
    if near:
        hint = f"did you mean {' or '.join(near[:3])}?"
    else:
        hint = f"the keys{' under ' + prefix.rstrip('.') if prefix else ''} are {', '.join(f.name for f in dataclasses.fields(cfg))}"
    return ConfigError(f"unknown configuration key {full!r}: {hint}")


def _override(cfg, changes: dict, prefix: str):
    nested: dict[str, dict] = {}
    flat = {}
    fields = _fields_of(cfg)
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if section not in fields:
            raise _unknown(prefix, key, cfg)
        if sub:
            if not dataclasses.is_dataclass(getattr(cfg, section)):
                raise ConfigError(f"{prefix}{section} is a value, not a section: no key {prefix}{section}.{sub.replace('__', '.')}")
            nested.setdefault(section, {})[sub] = value
        else:
            flat[key] = value
    for section, sub in nested.items():
        if section in flat:
            raise ConfigError(f"{prefix}{section} is a section: set its keys, as {prefix}{section}.KEY=VALUE")
        flat[section] = _override(getattr(cfg, section), sub, f"{prefix}{section}.")
    hints = typing.get_type_hints(type(cfg))
    for k, v in list(flat.items()):
        if k in nested:
            continue
        if dataclasses.is_dataclass(getattr(cfg, k)) and not dataclasses.is_dataclass(v):
            raise ConfigError(f"{prefix}{k} is a section: set its keys, as {prefix}{k}.KEY=VALUE")
        flat[k] = _checked(type(cfg), k, _coerce(prefix + k, v, hints[k]), prefix + k)
    return dataclasses.replace(cfg, **flat)


def override(cfg, **changes):
    """A copy of ``cfg`` with ``changes`` applied; nested fields use dotted names via ``section__field``
    (``override(EnvConfig(), num_envs=64, solver__iterations=20)``). Every value is checked against :data:`RULES`:
    unknown names (with the nearest field names), values not of the field's type (after int -> float and list ->
    tuple) and values outside the field's range raise :class:`ConfigError`, one line naming the key."""
    return _override(cfg, changes, "")


@dataclass
class MotionConfig:
    """Human motion: the clips, their skeleton, the paper's feature vectors and the held-out split."""

    motions: str | None = None  # a BVH file, a folder of them, or a .txt list; None: data/synthetic
    skeleton_map: str | None = None  # JSON skeleton map; None: auto-detect from joint names
    rate_hz: float = 50.0  # the policy rate the clips are resampled to
    # x_h looks 1, 2, 10 and 30 frames ahead at the dataset's 30 fps (paper Sec. 4.3)
    future_offsets_s: tuple[float, ...] = (1 / 30, 2 / 30, 10 / 30, 30 / 30)
    # numerator of the root scale (robot base height / human hip height) [m]; None: the robot's standing base height
    robot_base_height: float | None = None
    min_remaining_s: float = 1.0  # episodes never start in a clip's last second
    # Gaussian low-pass of the root trajectory the robot tracks [s] (std); 0 tracks the raw pelvis, which
    # sways and yaws at every human step (HumanClip.trajectory)
    retarget: bool = False  # also build the DeepMimic baseline's robot reference per clip (crossloco/robot/retarget.py)
    root_smoothing_s: float = 0.4  # attenuates a 1 Hz (stride) sway 25x: exp(-2 pi^2 f^2 sigma^2)
    # the retargeted gait: "tripod" (the paper's; one leg swings at a time) or "trot" (diagonal pairs swing together)
    retarget_gait: str = "tripod"
    cache_dir: str | None = None  # parsed clips as .npz; None: ~/.cache/crossloco/motions
    # Held-out split (crossloco.motion.clips.held_out): this share of the clips, chosen by a hash of each clip's
    # name (the same clips in every run), is never trained on; evaluation reports it beside the training clips.
    holdout_fraction: float = 0.2
    holdout_clips: tuple[str, ...] = ()  # explicit held-out clip names; replaces the hash rule when given
    # set when a run's config is resolved (crossloco.learn.runner.resolve_config), before anything is built: the clips
    # the run trains on, its record of the split (evaluation labels a clip "train" only if it is listed here; () for
    # runs saved before the split, see VALUE_BEFORE_FIELD)
    train_clips: tuple[str, ...] = ()
    # more varied human motion in training (crossloco/motion/augment.py): each training clip's mirror image, and every
    # clip played at these speeds (e.g. (0.8, 1.25)); evaluation plays the clips as recorded
    mirror: bool = False
    speed_scales: tuple[float, ...] = ()
    # episodes that start within fast_turn_window_s before the human turns faster than fast_turn_dps are drawn
    # (1 + fast_turn_boost) times as often (MotionLibrary.reset); 0: every clip, then every start, uniformly
    fast_turn_boost: float = 0.0
    fast_turn_dps: float = 200.0
    fast_turn_window_s: float = 2.0


@dataclass
class NetworkConfig:
    """Policy, critic and mappers: 3 hidden layers of 512 (paper Sec. 4.3 "Network Structure")."""

    actor_hidden: tuple[int, ...] = (512, 512, 512)
    critic_hidden: tuple[int, ...] = (512, 512, 512)
    mapper_hidden: tuple[int, ...] = (512, 512, 512)
    activation: str = "elu"  # policy and critic
    mapper_activation: str = "relu"
    # the policy's initial action std, σ0; rsl_rl's 1.0 left policies whose mean action fell where sampled actions
    # did not (docs/RESULTS.md, "Why the mean action falls"); a deployed robot runs the mean
    init_noise_std: float = 0.5
    normalize_observations: bool = True  # running mean / std of every network input
    # an asymmetric critic (legged_gym, rsl_rl): the critic also reads the true s_r and what the actor cannot observe,
    # the episode's friction, motor factors, latency, payload and this step's push (crossloco/sim/privileged.py)
    privileged_critic: bool = False


@dataclass
class PPOConfig:
    """PPO with rsl_rl's conventions (the defaults legged-robot practitioners expect)."""

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    # rsl_rl's 0.01 let the action std grow once r_cpd saturated (benchmarks/RESULTS.md)
    entropy_coef: float = 0.003
    learning_rate: float = 1e-3
    schedule: str = "adaptive"  # "adaptive" (KL-driven, rsl_rl) or "fixed"
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0
    # rewards are multiplied by this before PPO stores them; legged_gym (and CrossLoco's code) scale every reward
    # by the policy dt (0.02 s), which keeps returns O(1), the range the value clip (clip_param) and
    # max_grad_norm are tuned for. 1.0 is the paper's text.
    reward_scale: float = 0.02
    # "bf16": the update's forward/backward under bf16 autocast (CUDA only; the CPU runs fp32); "none": fp32/TF32.
    # Same curves as TF32, faster updates (docs/RESULTS.md).
    amp: str = "bf16"
    # replay each mini-batch step as a CUDA graph (one GPU only; same arithmetic, no launches from Python)
    use_cuda_graph: bool = True
    # the rollout's T policy steps (actor, sampling, env step, storage, statistics) as one CUDA graph (one GPU only;
    # the same actions as eager for a seed: tests/test_cuda_graph.py); the host then launches a rollout once
    rollout_cuda_graph: bool = True


@dataclass
class MapperConfig:
    """R2H / H2R mappers, trained after each PPO update on the iteration's (p_h, p_r) pairs."""

    learning_rate: float = 1e-3
    num_epochs: int = 5
    num_mini_batches: int = 4
    max_grad_norm: float = 1.0
    # what r_cpd rewards: "crossloco", exp(-e_r2h - e_cycle) (Eq. 8); "r2h-only" (the paper's ablation), exp(-e_r2h),
    # with H2R trained beside it as a measurement only (crossloco/learn/mappers.py)
    cpd_mode: str = "crossloco"
    # where the cycle loss's gradient goes: "stop", to H2R only (R2H learns L_r2h alone; the authors' code), or
    # "joint", to both mappers (then R2H hides p_r in its outputs and the cycle term stays near 1: docs/architecture.md)
    cycle_gradient: str = "stop"
    # how e_r2h and e_cycle are measured: "standardized", the mean squared error over standardised dimensions (a
    # temperature of 1/D); "raw", the sum in raw units as Eqs. 6-8 write it (crossloco/learn/mappers.py)
    pose_distance: str = "standardized"
    # lambda, the cycle term's weight in the reward of cpd_mode "crossloco": r_cpd = exp(-e_r2h - lambda e_cycle);
    # 1 is Eq. 8, 0 rewards R2H alone while the mappers still train on L_r2r (the mapper loss does not change)
    cycle_weight: float = 1.0
    amp: str = "bf16"  # "bf16": the mapper update under bf16 autocast (CUDA only); "none": fp32/TF32; r_cpd is always fp32
    use_cuda_graph: bool = True  # replay each mini-batch step as a CUDA graph (one GPU only), as PPOConfig.use_cuda_graph
    # one GPU: the mapper update of iteration k on a second CUDA stream, beside the rollout of k+1 (same result)
    overlap_rollout: bool = True


@dataclass
class TrainConfig:
    """Everything one training run needs; ``crossloco train`` builds it from a preset plus overrides."""

    preset: str = "crossloco"
    num_iterations: int = 1500
    seed: int = 1
    save_interval: int = 50
    tf32: bool = True  # TF32 matmuls on CUDA
    env: EnvConfig = field(default_factory=EnvConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)


# the paper's text literally: no e_root in the input, rewards unscaled, no early termination on root distance
# (each is a default of ours beyond the paper, see the fields above), r_tor = -||a_t||, Eqs. 6-8 in raw units summed
# and minimised over both mappers jointly. What the text leaves open, and the value taken: docs/architecture.md
PAPER_LITERAL = {"env__observe_root_error": False, "env__max_root_distance": 0.0, "ppo__reward_scale": 1.0,
                 "env__reward__torque_term": "action", "mapper__pose_distance": "raw", "mapper__cycle_gradient": "joint"}

# preset -> config overrides (``override`` syntax)
PRESETS: dict[str, dict] = {
    "crossloco": {},
    # the cycle loss's gradient also reaching R2H (the ablation of MapperConfig.cycle_gradient)
    "crossloco-joint": {"mapper__cycle_gradient": "joint"},
    "crossloco-paper": PAPER_LITERAL,
    "task-only": {"env__reward__w_cpd": 0.0},  # mappers still co-trained (as measurement) so ACR can be measured
    "r2h-only": {"mapper__cpd_mode": "r2h-only"},
    # the baseline: track an engineered retargeting (crossloco/robot/retarget.py) with DeepMimic's reward plus the
    # same regularisers; its root terms replace r_root; mappers co-trained (like task-only) for ACR
    "deepmimic": {"env__reward__w_cpd": 0.0, "env__reward__w_root": 0.0, "env__reward__w_imitation": 1.0,
                  "motion__retarget": True},
    # ours with domain randomisation (friction, mass, motor strength, latency, noise, pushes: RandomizationConfig)
    "crossloco-dr": {"env__randomization__enabled": True},
    # the shipped policies' recipe (data/checkpoints/README.md): crossloco-dr with each training clip's mirror image
    # and the clips at 0.8 and 1.25 times their speed, pushes of up to 1.5 m/s every 2-5 s, and a 200-iteration
    # curriculum on the pushes and the friction; the Go2's file is the same with env.robot=go2
    "crossloco-robust": {"env__randomization__enabled": True, "motion__mirror": True, "motion__speed_scales": (0.8, 1.25),
                         "env__randomization__push_velocity": (0.0, 1.5), "env__randomization__push_interval_s": (2.0, 5.0),
                         "env__randomization__curriculum_iterations": 200},
}


# ------------------------------------------------------------------ what each field allows
# The one place a value is judged: override() checks every value it sets against its field's rule here, so a preset,
# a --set, a --config file and a saved config all pass the same test before anything is built. A float must be finite
# everywhere; a field with no rule below takes any value of its type (names, paths, switches).

SOLVERS = ("newton", "cg")  # SolverConfig.solver (MuJoCo's)
CONES = ("pyramidal", "elliptic")  # SolverConfig.cone
ACTIVATIONS = ("elu", "relu", "selu", "lrelu", "tanh", "sigmoid", "gelu", "silu")  # crossloco.learn.networks.mlp
SCHEDULES = ("adaptive", "fixed")  # PPOConfig.schedule
AMP_MODES = ("bf16", "none")  # PPOConfig.amp, MapperConfig.amp
# MapperConfig.cpd_mode (what r_cpd rewards), .cycle_gradient, .pose_distance (crossloco/learn/mappers.py)
CPD_MODES = ("crossloco", "r2h-only")
CYCLE_GRADIENTS = ("stop", "joint")
POSE_DISTANCES = ("standardized", "raw")
GAITS = ("tripod", "trot")  # MotionConfig.retarget_gait (crossloco/robot/retarget.py)


@dataclass(frozen=True)
class Range:
    """A number (or each number of a tuple) in [lo, hi]; ``open_lo`` / ``open_hi`` exclude the end."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    pair: bool = False  # a (low, high) range: low <= high too
    nonempty: bool = False  # a tuple that must hold at least one number
    max_len: int | None = None  # a tuple of at most this many numbers

    def problem(self, value) -> str | None:
        items = value if isinstance(value, tuple) else (value,)
        if self.nonempty and not items:
            return "must not be empty"
        if self.max_len is not None and isinstance(value, tuple) and len(items) > self.max_len:
            return f"must hold at most {self.max_len} numbers, each {self.text()}"
        if self.pair and items[0] > items[1]:
            return "must be a (low, high) range with low <= high"
        for x in items:
            if (self.lo is not None and (x < self.lo or (self.open_lo and x == self.lo))) or \
               (self.hi is not None and (x > self.hi or (self.open_hi and x == self.hi))):
                return f"must be {self.text()}"
        return None

    def text(self) -> str:
        lo, hi = _bound(self.lo), _bound(self.hi)
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.open_lo else '['}{lo}, {hi}{')' if self.open_hi else ']'}"
        if self.lo is not None:
            return f"{'>' if self.open_lo else '>='} {lo}"
        return f"{'<' if self.open_hi else '<='} {hi}"


def _bound(x) -> str:
    """A range's end as the user types it: whole numbers exactly (1048576, not 1.04858e+06), others as %g."""
    return str(int(x)) if x is not None and float(x).is_integer() and abs(x) < 1e16 else f"{x:g}" if x is not None else ""


@dataclass(frozen=True)
class OneOf:
    choices: tuple[str, ...]

    def problem(self, value) -> str | None:
        return None if value in self.choices else f"must be one of {', '.join(self.choices)}{did_you_mean(value, self.choices)}"


def did_you_mean(value, choices) -> str:
    """``" (did you mean 'crossloco'?)"`` for the choice nearest ``value`` where one is close, else ``""``."""
    import difflib

    close = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


@dataclass(frozen=True)
class Pattern:
    regex: str
    text: str

    def problem(self, value) -> str | None:
        import re

        return None if re.fullmatch(self.regex, value) else f"must be {self.text}"


POSITIVE = Range(0, open_lo=True)  # counts, sizes, learning rates, time steps
NON_NEGATIVE = Range(0)
PROBABILITY = Range(0, 1)
SHARE = Range(0, 1, open_hi=True)
LAYERS = Range(1, nonempty=True)  # hidden layer widths
LAYERS_8x8192 = Range(1, 8192, nonempty=True, max_len=8)  # at most 8 hidden layers, each 1..8192 wide
NON_NEGATIVE_RANGE = Range(0, pair=True)
POSITIVE_RANGE = Range(0, open_lo=True, pair=True)

# Upper bounds: what a run can survive, not what is sensible. Without them a value such as a 1e9-wide layer, 1e9 envs
# or a 1e300 s episode passes the rules and ends in a traceback or a hang after the envs are built.
COUNT_1000 = Range(1, 1000)  # epochs, mini-batches, solver iterations: the defaults are 4 to 20
MAX_ENVS = 2**20  # 1,048,576 worlds: 16x the largest run measured (65,536 on one H200, ~7 GiB of solver arrays)

RULES: dict[str, dict[str, object]] = {
    "SolverConfig": {"solver": OneOf(SOLVERS), "iterations": COUNT_1000, "ls_iterations": COUNT_1000,
                     # slots and rows per world: the worst case is 113 / 464 (Go2); 1e5 is ~15 MB per world already
                     "nconmax": Range(1, 100_000), "njmax": Range(1, 100_000), "cone": OneOf(CONES),
                     "contact_timeconst": Range(0, 1)},  # [s]; Newton's is 0.02, ours 0.01: 1 s is no contact
    "RewardConfig": {"w_cpd": NON_NEGATIVE, "w_root": NON_NEGATIVE, "w_tor": NON_NEGATIVE, "w_lim": NON_NEGATIVE,
                     "w_imitation": NON_NEGATIVE, "torque_term": OneOf(TORQUE_TERMS), "soft_limit_ratio": Range(0, 1, open_lo=True)},
    "ImitationConfig": {f.name: NON_NEGATIVE for f in dataclasses.fields(ImitationConfig)},
    "RandomizationConfig": {
        "friction": NON_NEGATIVE_RANGE, "kp_scale": POSITIVE_RANGE, "kd_scale": NON_NEGATIVE_RANGE,
        "effort_scale": POSITIVE_RANGE, "joint_damping": NON_NEGATIVE_RANGE,
        "latency_s": Range(0, 1, pair=True),  # [s] a per-env buffer of latency / sim_dt substeps: 1 s is 200 of them
        "push_velocity": NON_NEGATIVE_RANGE, "push_interval_s": POSITIVE_RANGE, "base_mass_kg": Range(pair=True),
        "base_com_m": NON_NEGATIVE, "joint_armature": NON_NEGATIVE_RANGE, "noise_level": NON_NEGATIVE,
        "noise_lin_vel": NON_NEGATIVE, "noise_ang_vel": NON_NEGATIVE, "noise_dof_pos": NON_NEGATIVE,
        "noise_dof_vel": NON_NEGATIVE, "noise_orientation": NON_NEGATIVE, "curriculum_iterations": NON_NEGATIVE},
    "EnvConfig": {"num_envs": Range(1, MAX_ENVS), "device": Pattern(r"cpu|cuda(:\d+)?", "cpu, cuda or cuda:N"),
                  "robot": Pattern(r".*\S.*", "a robot name or a description .toml"),
                  "sim_dt": Range(1e-4, 0.05),  # [s] 0.1 ms .. 50 ms (10x the 5 ms default either way): 1e-300 hung
                  "decimation": Range(1, 100),  # physics steps per policy step: 100 x 5 ms is a 2 Hz policy
                  "action_scale": Range(0, 10, open_lo=True),  # [rad per unit action]
                  "action_clip": POSITIVE,
                  "stiffness": NON_NEGATIVE, "damping": NON_NEGATIVE,
                  "spawn_height": Range(0, 10, open_lo=True),  # [m]; a 1e308 m drop is no reset
                  "env_spacing": Range(0, 1000),  # [m]; world positions stay float32-exact
                  # [s] 1e6 (what drive runs with: an episode that does not end); the step count must fit int32 too,
                  # which check_config tests with sim_dt and decimation
                  "episode_length_s": Range(0, 1e6, open_lo=True),
                  "min_base_height": Range(0, 10),  # [m]
                  "max_root_distance": NON_NEGATIVE,
                  "contact_margin": Range(0, 1),  # [m]
                  "s_r_history": Range(0, 100)},  # k x 47 more inputs per network: 100 is 4,700
    "MotionConfig": {"rate_hz": Range(1, 1000),  # [Hz] the clips are resampled to this: 1e7 was a traceback
                     # [s] x_h's look-ahead; beyond 10 s it looks past most clips (1e300 was accepted)
                     "future_offsets_s": Range(0, 10, open_lo=True, nonempty=True, max_len=64),
                     "robot_base_height": Range(0, 10, open_lo=True),  # [m]
                     "min_remaining_s": Range(0, 3600),  # [s]
                     "root_smoothing_s": Range(0, 60),  # [s] a Gaussian's std: its kernel is ~8 std of frames
                     "retarget_gait": OneOf(GAITS), "holdout_fraction": SHARE,
                     # x clip speed: 1e-9 makes a clip 1e9 times longer (a traceback)
                     "speed_scales": Range(0.1, 10, max_len=16),
                     "fast_turn_boost": NON_NEGATIVE, "fast_turn_dps": POSITIVE,
                     "fast_turn_window_s": Range(0, 3600)},  # [s]
    # each hidden layer 1..8192 wide, at most 8 of them (the paper's 3 x 512): [1000000000] was a traceback
    "NetworkConfig": {"actor_hidden": LAYERS_8x8192, "critic_hidden": LAYERS_8x8192, "mapper_hidden": LAYERS_8x8192,
                      "activation": OneOf(ACTIVATIONS), "mapper_activation": OneOf(ACTIVATIONS),
                      "init_noise_std": Range(0, 100, open_lo=True)},  # an action std in action units
    "PPOConfig": {"num_steps_per_env": Range(1, 10_000),  # the rollout buffer: num_envs x this x ~600 floats
                  "num_learning_epochs": COUNT_1000, "num_mini_batches": COUNT_1000,
                  "gamma": PROBABILITY, "lam": PROBABILITY, "clip_param": POSITIVE, "value_loss_coef": NON_NEGATIVE,
                  "entropy_coef": NON_NEGATIVE,
                  "learning_rate": Range(0, 1, open_lo=True),  # the defaults are 1e-3; above 1 is no training
                  "schedule": OneOf(SCHEDULES),
                  "desired_kl": POSITIVE, "max_grad_norm": POSITIVE,
                  "reward_scale": Range(0, 1e6, open_lo=True),  # float32 returns: 1e300 x a reward is inf
                  "amp": OneOf(AMP_MODES)},
    "MapperConfig": {"learning_rate": Range(0, 1, open_lo=True),  # as PPOConfig.learning_rate
                     "num_epochs": COUNT_1000, "num_mini_batches": COUNT_1000,
                     "max_grad_norm": POSITIVE, "cpd_mode": OneOf(CPD_MODES), "cycle_gradient": OneOf(CYCLE_GRADIENTS),
                     "pose_distance": OneOf(POSE_DISTANCES), "cycle_weight": NON_NEGATIVE,
                     "amp": OneOf(AMP_MODES)},
    "TrainConfig": {"preset": OneOf(tuple(PRESETS)), "num_iterations": POSITIVE, "seed": Range(0, 2**32 - 1),
                    "save_interval": POSITIVE},
}


def _finite(value) -> bool:
    items = value if isinstance(value, tuple) else (value,)
    return all(not isinstance(x, float) or math.isfinite(x) for x in items)


def _is_bool(value) -> bool:
    """A Python or NumPy bool. NumPy is not imported for this: a NumPy bool exists only where NumPy is loaded, and
    the CLI's help reads this module without it."""
    np = sys.modules.get("numpy")
    return isinstance(value, bool) or (np is not None and isinstance(value, np.bool_))


def _checked(owner: type, name: str, value, key: str):
    """``value`` if field ``name`` of ``owner`` allows it, else :class:`ConfigError` naming ``key``, the value and what
    is allowed. None (a field's "take the robot's") passes; floats must be finite."""
    if value is None or dataclasses.is_dataclass(value):
        return value
    if not _finite(value):
        raise ConfigError(f"{key}={value!r}: must be a finite number")
    rule = RULES.get(owner.__name__, {}).get(name)
    problem = rule.problem(value) if rule is not None else None
    if problem:
        raise ConfigError(f"{key}={value!r}: {problem}")
    return value


def check_config(cfg, prefix: str = ""):
    """``cfg`` (any config dataclass) if every field passes :func:`override`'s checks, else :class:`ConfigError`: for
    a config that did not come through :func:`override` (one read from a file)."""
    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            check_config(value, f"{prefix}{f.name}.")
        else:
            _checked(type(cfg), f.name, _coerce(prefix + f.name, value, hints[f.name]), prefix + f.name)
    if isinstance(cfg, EnvConfig) and cfg.episode_length_s / cfg.policy_dt > 2**31 - 1:  # the env counts in int32
        raise ConfigError(f"{prefix}episode_length_s={cfg.episode_length_s!r}: more than 2^31-1 policy steps of "
                          f"{prefix}sim_dt x {prefix}decimation = {cfg.policy_dt:g} s; must be <= {(2**31 - 1) * cfg.policy_dt:g}")
    if isinstance(cfg, TrainConfig):  # what one field cannot say alone: a mini-batch must hold a sample
        samples = cfg.env.num_envs * cfg.ppo.num_steps_per_env
        for key, n in (("ppo.num_mini_batches", cfg.ppo.num_mini_batches), ("mapper.num_mini_batches", cfg.mapper.num_mini_batches)):
            if n > samples:
                raise ConfigError(f"{key}={n}: more mini-batches than the {samples} samples of an iteration "
                                  f"(env.num_envs x ppo.num_steps_per_env)")
    return cfg


def parse_sets(items) -> dict:
    """``["ppo.entropy_coef=0.005", "network.actor_hidden=[256,256]"]`` -> ``{"ppo__entropy_coef": 0.005,
    "network__actor_hidden": (256, 256)}``: the :func:`override` keywords of ``KEY=VALUE`` strings (``crossloco
    train --set``). Values are parsed as JSON where they are JSON (lists become tuples), else kept as strings;
    :func:`override` then checks them against the fields' types and ranges. :class:`ConfigError` for an item without
    "=" or a key given two different values."""
    import json

    out = {}
    for item in items:
        key, eq, raw = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"{item!r} is not KEY=VALUE (e.g. ppo.learning_rate=3e-4)")
        try:
            value = json.loads(raw)
        except (json.JSONDecodeError, RecursionError):
            value = raw
        if isinstance(value, dict):
            raise ConfigError(f"{key}={raw}: a value, not a table; set each key (as {key}.KEY=VALUE)")
        name = key.replace(".", "__")
        if name in out and out[name] != _as_config_value(value):
            raise ConfigError(f"{key} is set twice, to {out[name]!r} and {raw}")
        out[name] = _as_config_value(value)
    return out


def _as_config_value(value):
    """JSON or TOML lists as tuples (the config's sequence type), nested ones too."""
    return tuple(_as_config_value(v) for v in value) if isinstance(value, list) else value


def _flatten(table: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}__"))
        else:
            out[prefix + str(key)] = _as_config_value(value)
    return out


MAX_CONFIG_BYTES = 2**20  # a run's config.json is a few kB


def read_config_file(path: str | Path) -> dict:
    """The :func:`override` keywords of a config file: TOML with the keys of ``--set`` as tables (``[ppo]``,
    ``learning_rate = 3e-4``; ``[env.reward]`` ...), or JSON of the same shape, which is what a run's ``config.json``
    holds (it reproduces that run). A top-level ``preset`` key names the preset the rest applies to.
    :class:`ConfigError` naming the file for a file that is missing or does not parse."""
    import json
    import tomllib

    from crossloco.core.io import read_bounded

    path = Path(path)
    try:
        text = read_bounded(path, MAX_CONFIG_BYTES, "a config file")  # not /dev/zero read until memory runs out
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config file ({exc.strerror or type(exc).__name__})") from None
    try:
        if path.suffix.lower() == ".json":
            table = json.loads(text)
        else:
            table = tomllib.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:  # tomllib's and json's decode errors are ValueErrors
        raise ConfigError(f"{path}: not a valid {'JSON' if path.suffix.lower() == '.json' else 'TOML'} config file "
                          f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: a config file holds a table of keys, not {type(table).__name__}")
    values = _flatten(table)
    try:  # each value judged here, so that the error names the file it is in
        rest = {k: v for k, v in values.items() if k != "preset"}
        override(make_config(values.get("preset", "crossloco")), **rest)
    except (ConfigError, ValueError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return values


def run_overrides(options: dict[str, tuple[str, object]], sets: dict, file: dict | None = None,
                  defaults: dict | None = None) -> dict:
    """The :func:`override` keywords of a new run from its sources, lowest first: ``defaults`` (the command's own,
    e.g. the CPU's small run), the ``--config`` file's, then the command's options (``key: (flag, value)``, only
    those given) and ``--set``. An option and a ``--set`` of the same key that disagree: :class:`ConfigError` (which
    one was meant is not for the program to guess)."""
    for key in options.keys() & sets.keys():
        flag, value = options[key]
        if value != sets[key]:
            raise ConfigError(f"{flag} {value} and --set {key.replace('__', '.')}={sets[key]!r} disagree; give one of them")
    given = {**{k: v for k, (_, v) in options.items()}, **sets}
    file = dict(file or {})
    if any(k in given for k in SPLIT_KEYS):  # a file's recorded split is of its motion set and rule, not of these
        file.pop("motion__train_clips", None)
    return {**(defaults or {}), **file, **given}


# what a run's split (motion.train_clips) is made from
SPLIT_KEYS = ("motion__motions", "motion__holdout_fraction", "motion__holdout_clips", "motion__train_clips")


def config_to_dict(cfg) -> dict:
    """A config as plain JSON types (tuples become lists, paths strings): what config.json and checkpoints hold."""
    import json

    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def changed_keys(before, after) -> dict:
    """The fields whose values differ between two configs of one class, as dotted keys (``ppo.learning_rate``) with
    the new value: what a resumed run's ``--set`` actually changed."""
    old, new = _flatten(config_to_dict(before)), _flatten(config_to_dict(after))
    return {k.replace("__", "."): v for k, v in new.items() if old.get(k) != v}


def config_from_dict(cls, data: dict):
    """Rebuild a (nested) config dataclass from :func:`config_to_dict` output; tuples come back as tuples. A field
    the saved config predates gets the value it ran with (``VALUE_BEFORE_FIELD``), else today's default."""
    return _from_dict(cls, data, "")


def _from_dict(cls, data, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'the config'} is {type(data).__name__}, not a table of keys")
    kwargs = {}
    for f in dataclasses.fields(cls):
        factory = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(factory):  # a section: rebuilt even if absent, so its entries apply too
            kwargs[f.name] = _from_dict(factory, data.get(f.name, {}), f"{prefix}{f.name}.")
        elif f.name in data:
            v = data[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
        elif (cls.__name__, f.name) in VALUE_BEFORE_FIELD:
            kwargs[f.name] = VALUE_BEFORE_FIELD[cls.__name__, f.name]
    return cls(**kwargs)


def config_from_checkpoint(state: dict) -> TrainConfig:
    """The :class:`TrainConfig` a checkpoint or policy file was saved with, checked (:func:`check_config`):
    :class:`ConfigError` for a value a run cannot use."""
    return check_config(config_from_dict(TrainConfig, state["config"]))


def make_config(preset: str = "crossloco", **overrides) -> TrainConfig:
    """The preset's :class:`TrainConfig` with ``overrides`` (``section__field=value``) applied on top."""
    if preset not in PRESETS:
        raise ConfigError(f"preset={preset!r}: must be one of {', '.join(PRESETS)}{did_you_mean(preset, PRESETS)}")
    cfg = override(TrainConfig(preset=preset), **PRESETS[preset])
    return check_config(override(cfg, **overrides) if overrides else cfg)
