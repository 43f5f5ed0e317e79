"""The robot an env simulates (``EnvConfig.robot``): its description with the config's overrides, and its USD asset.

``EnvConfig`` names a robot (a shipped name or a description ``.toml``, :mod:`crossloco.robot.description`) and leaves
the robot's own numbers None; :func:`env_robot` resolves them in one place, so that the env, the task, the exports and
sim-to-sim read the same joints, pose, gains and bodies. A field set in the config overrides the robot's.

The asset: a shipped robot's committed ``assets/<name>.usda`` (or the copy installed as package data); any other
description's is built on first use into ``~/.cache/crossloco/assets`` (``$CROSSLOCO_ASSET_CACHE``) under a name
that hashes the TOML and its URDF, so that editing either builds a new one and nothing stale is ever read.

A checkpoint records its robot (its config's ``env.robot``; "aliengo" for those saved before the field):
:func:`check_robot` is the one-line refusal to play a policy on another robot.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from crossloco.config import EnvConfig, MotionConfig

from .description import ROBOTS, ROBOTS_DIR, RobotDescription, RobotError, load_robot, shipped_asset

__all__ = ["EnvRobot", "RobotMismatch", "env_robot", "robot_asset", "default_asset", "robot_spec", "robot_name", "check_robot",
           "motion_base_height", "ASSET_CACHE_ENV"]

ASSET_CACHE_ENV = "CROSSLOCO_ASSET_CACHE"
ASSET_CACHE_VERSION = 1  # part of a built asset's name: bump when crossloco.robot.asset writes assets differently


class RobotMismatch(ValueError):
    """A trained policy asked to run on a robot it was not trained on (one line)."""


@dataclass(frozen=True)
class EnvRobot:
    """The robot of an :class:`~crossloco.config.EnvConfig`: its description and the values the env runs with."""

    description: RobotDescription
    default_pose: tuple[float, ...]  # the PD target at action 0 [rad], one per joint, joint order
    action_scale: float  # target = default_pose + action_scale * action
    spawn_height: float  # base height at reset [m]
    min_base_height: float  # an episode ends with the base below this [m]
    termination_bodies: tuple[str, ...]  # a body whose name contains one of these ends an episode on ground contact
    stiffness: float | None  # PD kp [N m/rad] replacing the asset's drive; None: the asset's (the description's kp)
    damping: float | None  # PD kd [N m s/rad]; None: the asset's
    asset_override: str | None  # EnvConfig.asset

    @property
    def name(self) -> str:
        return self.description.name

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.description.joints

    @property
    def num_joints(self) -> int:
        return len(self.description.joints)

    @property
    def trunk(self) -> str:
        return self.description.trunk

    @property
    def kp(self) -> float:
        """The PD stiffness the env runs with [N m/rad]."""
        return self.description.kp if self.stiffness is None else self.stiffness

    @property
    def kd(self) -> float:
        return self.description.kd if self.damping is None else self.damping

    def asset(self) -> Path:
        """The USD the env loads: ``EnvConfig.asset`` if set, else :func:`robot_asset` (which may build it)."""
        return Path(self.asset_override) if self.asset_override else robot_asset(self.description)


def env_robot(cfg: EnvConfig) -> EnvRobot:
    """``cfg``'s robot with ``cfg``'s overrides applied; :class:`~crossloco.robot.description.RobotError` (a ValueError,
    one line) for an unknown robot or a default pose of the wrong size."""
    desc = load_robot(cfg.robot)
    pick = lambda value, own: own if value is None else value  # noqa: E731
    return EnvRobot(
        description=desc,
        default_pose=desc.default_joint_pos if cfg.default_pose is None else _per_joint(cfg.default_pose, desc),
        action_scale=pick(cfg.action_scale, desc.action_scale),
        spawn_height=pick(cfg.spawn_height, desc.spawn_height),
        min_base_height=desc.low_base_height() if cfg.min_base_height is None else cfg.min_base_height,
        termination_bodies=tuple(pick(cfg.termination_bodies, desc.termination_bodies)),
        stiffness=cfg.stiffness, damping=cfg.damping, asset_override=cfg.asset,
    )  # fmt: skip


def _per_joint(pose, desc: RobotDescription) -> tuple[float, ...]:
    """One value per joint, or one per leg joint (hip, thigh, calf) repeated on every leg (the 3 values of
    checkpoints saved before poses were per joint)."""
    n, per_leg = len(desc.joints), len(desc.joints) // len(desc.feet)
    pose = tuple(float(v) for v in pose)
    if len(pose) == n:
        return pose
    if len(pose) == per_leg:
        return pose * len(desc.feet)
    raise RobotError(f"EnvConfig.default_pose has {len(pose)} values; {desc.name} needs {n} (one per joint) "
                     f"or {per_leg} (hip, thigh, calf of every leg)")


def robot_asset(desc: RobotDescription) -> Path:
    """The USD asset of ``desc``: a shipped robot's committed or installed one, else a copy built from the
    description and its URDF into the asset cache (built once per TOML and URDF content)."""
    if desc.path.resolve().parent == ROBOTS_DIR:
        shipped = shipped_asset(f"{desc.name}.usda")
        if shipped.is_file():
            return shipped
    urdf = desc.urdf_path()
    key = hashlib.sha256(f"{ASSET_CACHE_VERSION}\n".encode() + desc.path.read_bytes() + urdf.read_bytes())
    cache = Path(os.environ.get(ASSET_CACHE_ENV) or "~/.cache/crossloco/assets").expanduser()
    out = cache / f"{desc.name}-{key.hexdigest()[:16]}.usda"
    if not out.is_file():
        from .asset import build_robot_asset

        cache.mkdir(parents=True, exist_ok=True)
        build_robot_asset(desc, out, urdf=urdf)  # atomic: a concurrent builder writes the same file
    return out


def default_asset() -> Path:
    """The asset of the default robot (``EnvConfig.robot``): for recordings and tools that name no robot."""
    return robot_asset(load_robot(EnvConfig().robot))


def robot_spec(value: str) -> str:
    """A ``--robot`` value as a config stores it: a shipped name as it is, a description file as an absolute
    path (a run must find it from any working folder). :class:`~crossloco.robot.description.RobotError` if it cannot be
    read."""
    desc = load_robot(value)
    return value if value in ROBOTS else str(desc.path.resolve())


def robot_name(spec: str) -> str:
    """The name of the robot ``spec`` describes; for a description file no longer readable, its file name's stem."""
    try:
        return load_robot(spec).name
    except RobotError:
        return Path(spec).stem


def check_robot(what, trained_on: str, robot: str | None) -> None:
    """Nothing if ``robot`` is None or names the robot ``trained_on`` does (by description name); else
    :class:`RobotMismatch`: "``what`` was trained on go2, not aliengo"."""
    if robot is None:
        return
    trained, asked = robot_name(trained_on), robot_name(robot)
    if trained != asked:
        raise RobotMismatch(f"{what} was trained on {trained}, not {asked}")


def motion_base_height(motion: MotionConfig, robot: str) -> float:
    """The numerator of the human-to-robot root scale [m]: ``motion.robot_base_height`` if set, else ``robot``'s
    (``EnvConfig.robot``) standing base height (its description's ``base_height``, or its default pose's kinematic
    height)."""
    if motion.robot_base_height is not None:
        return motion.robot_base_height
    return load_robot(robot).standing_height()
