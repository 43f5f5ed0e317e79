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
import numbers
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent


@dataclass
class SolverConfig:
    """MuJoCo Warp (``newton.solvers.SolverMuJoCo``) settings."""

    solver: str = "newton"
    iterations: int = 10
    ls_iterations: int = 20  # 10 hits the limit in falling robots; 20 costs nothing measurable (RESULTS.md)
    # Contact and constraint rows per world. MuJoCo Warp's default (48 contacts) overflows for a robot lying on the
    # ground (boxes give up to 8 points each); an overflow is detected per world, counted and reset (TERM_OVERFLOW).
    nconmax: int = 96
    njmax: int = 320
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
    # bodies whose ground contact ends an episode: a body counts when its name contains one of these; None: the robot's
    termination_bodies: tuple[str, ...] | None = None
    contact_margin: float = 0.0  # a watched shape at or below the ground plus this counts as touching [m]
    use_cuda_graph: bool = True  # capture the step on CUDA devices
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


def _coerce(owner, name: str, value, tp):
    """``value`` as the field's annotated type ``tp`` (int -> float, list -> tuple, path -> str), or ``TypeError``:
    ``--set env.observe_root_error=False`` must not arrive as the (truthy) string "False"."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        for a in sorted(args, key=lambda a: a is type(None)):  # None last: "a | None" tries a first
            try:
                return _coerce(owner, name, value, a)
            except TypeError:
                pass
    elif tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
    elif tp is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
            return int(value)
    elif tp is float:
        if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
            return float(value)
    elif tp is str:
        if isinstance(value, (str, os.PathLike)):
            return os.fspath(value)
    elif origin is tuple:
        if isinstance(value, (tuple, list)):
            items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
            if len(items) == len(value):
                return tuple(_coerce(owner, name, v, a) for v, a in zip(value, items))
    else:  # dataclasses and anything else: as given
        return value
    raise TypeError(f"{owner}.{name} must be {tp.__name__ if isinstance(tp, type) else tp}, not {value!r}")


def override(cfg, **changes):
    """A copy of ``cfg`` with ``changes`` applied; nested fields use dotted names via ``section__field``
    (``override(EnvConfig(), num_envs=64, solver__iterations=20)``). Unknown names, and values that are not of
    the field's type (after int -> float and list -> tuple), raise ``TypeError``."""
    nested: dict[str, dict] = {}
    flat = {}
    for key, value in changes.items():
        if "__" in key:
            section, sub = key.split("__", 1)
            nested.setdefault(section, {})[sub] = value
        else:
            flat[key] = value
    for section, sub in nested.items():
        flat[section] = override(getattr(cfg, section), **sub)
    names = {f.name for f in dataclasses.fields(cfg)}
    unknown = set(flat) - names
    if unknown:
        raise TypeError(f"{type(cfg).__name__} has no field(s) {sorted(unknown)}")
    hints = typing.get_type_hints(type(cfg))
    flat = {k: v if k in nested else _coerce(type(cfg).__name__, k, v, hints[k]) for k, v in flat.items()}
    return dataclasses.replace(cfg, **flat)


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
}


def parse_sets(items) -> dict:
    """``["ppo.entropy_coef=0.005", "network.actor_hidden=[256,256]"]`` -> ``{"ppo__entropy_coef": 0.005,
    "network__actor_hidden": (256, 256)}``: the :func:`override` keywords of ``KEY=VALUE`` strings (``crossloco
    train --set``). Values are parsed as JSON where they are JSON (lists become tuples), else kept as strings;
    :func:`override` then checks them against the fields' types. ``ValueError`` for an item without "="."""
    import json

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"{item!r} is not KEY=VALUE")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip().replace(".", "__")] = tuple(value) if isinstance(value, list) else value
    return out


def config_to_dict(cfg) -> dict:
    """A config as plain JSON types (tuples become lists, paths strings): what config.json and checkpoints hold."""
    import json

    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def config_from_dict(cls, data: dict):
    """Rebuild a (nested) config dataclass from :func:`config_to_dict` output; tuples come back as tuples. A field
    the saved config predates gets the value it ran with (``VALUE_BEFORE_FIELD``), else today's default."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        factory = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(factory):  # a section: rebuilt even if absent, so its entries apply too
            kwargs[f.name] = config_from_dict(factory, data.get(f.name, {}))
        elif f.name in data:
            v = data[f.name]
            kwargs[f.name] = tuple(v) if isinstance(v, list) else v
        elif (cls.__name__, f.name) in VALUE_BEFORE_FIELD:
            kwargs[f.name] = VALUE_BEFORE_FIELD[cls.__name__, f.name]
    return cls(**kwargs)


def config_from_checkpoint(state: dict) -> TrainConfig:
    """The :class:`TrainConfig` a checkpoint or policy file was saved with."""
    return config_from_dict(TrainConfig, state["config"])


def make_config(preset: str = "crossloco", **overrides) -> TrainConfig:
    """The preset's :class:`TrainConfig` with ``overrides`` (``section__field=value``) applied on top."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    cfg = override(TrainConfig(preset=preset), **PRESETS[preset])
    return override(cfg, **overrides) if overrides else cfg
