"""Configuration as data: one dataclass per concept, defaults from the paper and CrossLoco's Aliengo setup.

Sources: CrossLoco (ICLR 2024) Sec. 4.3 for the reward weights; EasyPaperSniper/CrossLoco's Isaac Gym
config (`aliengo_config.py`, summarised in shared/assets/aliengo/PARAMETERS.md sections 6-8) for the PD
gains, action scale, decimation and standing pose. Override any field with :func:`override`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def default_asset() -> Path:
    """``assets/aliengo.usda`` of the checkout, or the copy installed as package data."""
    repo = REPO_ROOT / "assets" / "aliengo.usda"
    if repo.is_file():
        return repo
    from importlib.resources import files

    return Path(str(files("crossloco.assets").joinpath("aliengo.usda")))


@dataclass
class SolverConfig:
    """MuJoCo Warp (``newton.solvers.SolverMuJoCo``) settings."""

    solver: str = "newton"
    iterations: int = 10
    ls_iterations: int = 20  # 10 hits the limit in falling robots; 20 costs nothing measurable (RESULTS.md)
    # Contact and constraint rows per world. MuJoCo Warp's default (48 contacts) overflows for this
    # robot when it lies on the ground (17 primitives, boxes give up to 8 points): lost contacts let
    # worlds sink through the floor. Overflow is detected per world, counted and reset (TERM_OVERFLOW).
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
    torque_squared: bool = False  # False: the paper's -||tau||; True: legged_gym's -||tau||^2
    soft_limits: bool = False  # False: the paper's -sum 1[q outside limits]; True: legged_gym's distance
    soft_limit_ratio: float = 0.9  # soft limits = midpoint +- ratio * half range (legged_gym)

    @property
    def weights(self) -> tuple[float, float, float, float]:
        return (self.w_cpd, self.w_root, self.w_tor, self.w_lim)


@dataclass
class EnvConfig:
    """The batched Aliengo environment."""

    num_envs: int = 16
    device: str = "cpu"
    asset: str | None = None  # None: assets/aliengo.usda
    sim_dt: float = 0.005  # physics step [s]
    decimation: int = 4  # physics steps per policy step: the policy runs at 1 / (0.005 * 4) = 50 Hz
    action_scale: float = 0.25  # target = default_pose + action_scale * action
    action_clip: float = 100.0  # legged_gym's clip_actions
    default_pose: tuple[float, float, float] = (0.0, 0.6, -1.25)  # hip, thigh, calf [rad], every leg
    stiffness: float | None = None  # PD kp [N*m/rad]; None: the asset's drive (40)
    damping: float | None = None  # PD kd [N*m*s/rad]; None: the asset's drive (2)
    spawn_height: float = 0.42  # base height at reset [m]
    env_spacing: float = 2.0  # distance between robots on the ground plane [m]
    episode_length_s: float = 20.0
    min_base_height: float = 0.18  # terminate below this base height [m]
    termination_bodies: tuple[str, ...] = ("trunk", "hip", "thigh")
    contact_margin: float = 0.0  # a watched shape at or below the ground plus this counts as touching [m]
    use_cuda_graph: bool = True  # capture the step on CUDA devices
    solver: SolverConfig = field(default_factory=SolverConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    @property
    def policy_dt(self) -> float:
        return self.sim_dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        return max(1, round(self.episode_length_s / self.policy_dt))


def override(cfg, **changes):
    """A copy of ``cfg`` with ``changes`` applied; nested fields use dotted names via ``section__field``
    (``override(EnvConfig(), num_envs=64, solver__iterations=20)``). Unknown names raise ``TypeError``."""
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
    return dataclasses.replace(cfg, **flat)
