"""A quadruped described as data: ``crossloco/robot/descriptions/<name>.toml`` -> :class:`RobotDescription`.

The URDF says what a robot *is* (links, masses, joints, limits); a description says how this project *uses*
it: which 12 joints the policy drives and in which order (FR, FL, RR, RL x hip, thigh, calf), the standing
pose that actions offset, PD gains and action scale, limits the URDF lacks or gets wrong (each override with
its source), where the robot spawns, its standing base height (the scale human motion is brought to), and which
ground contacts end an episode. Everything geometric (masses,
inertias, hip positions, leg lengths, foot radius) is read from the URDF, never typed in, so a description
cannot disagree with its robot. The format is documented in ``docs/robots.md``.

Where the URDF is found: the TOML names it by a path. An absolute path is used as it is; a relative one is
looked up in the TOML file's own folder, then in each folder of ``$CROSSLOCO_ROBOT_PATH`` (``os.pathsep``
separated), then in the shipped robots' URDFs (``assets/urdf``, installed with the package), then in
``../shared/assets`` beside the checkout. Only reading the URDF needs it: the rest of a description loads without it.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossloco.config import REPO_ROOT

from .urdf import Articulation, URDFError, load_urdf

ROBOTS_DIR = Path(__file__).resolve().parent / "descriptions"
ROBOTS = tuple(sorted(p.stem for p in ROBOTS_DIR.glob("*.toml")))  # the shipped descriptions
SHARED_ASSETS = REPO_ROOT.parent / "shared" / "assets"
SEARCH_PATH_ENV = "CROSSLOCO_ROBOT_PATH"
# a description without min_base_height ends an episode below this share of its standing height: the Aliengo's
# 0.18 m of 0.42 m
LOW_BASE_RATIO = 0.43
LEGS = ("FR", "FL", "RR", "RL")


class RobotError(ValueError):
    """A description that cannot be used; the message is one line and names the TOML file."""


@dataclass(frozen=True)
class LimitOverride:
    """Limits that replace the URDF's for the joints whose names contain ``key``; ``source`` says why."""

    key: str
    joints: tuple[str, ...]
    source: str
    position: tuple[float, float] | None = None  # rad
    effort: float | None = None  # N m
    velocity: float | None = None  # rad/s

    def describe(self) -> str:
        what = [n for n, v in (("position", self.position), ("effort", self.effort), ("velocity", self.velocity)) if v is not None]
        return f"{self.key} {'/'.join(what)} limits from {self.source}"


@dataclass(frozen=True, eq=False)
class LegGeometry:
    """The leg model of a Unitree-style quadruped at q = 0, read from the URDF (legs FR, FL, RR, RL).

    Each leg: the hip joint (about x) at ``hip_pos`` in the trunk frame, the thigh joint (about y) offset by
    ``thigh_offset`` along y from it, the calf joint (about y) ``thigh_length`` below the thigh joint, the
    foot centre ``calf_length`` below the calf joint, a sphere of ``foot_radius``.
    """

    hip_pos: np.ndarray  # (4, 3) [m]
    thigh_offset: np.ndarray  # (4,) signed, along y [m]
    thigh_length: float  # [m]
    calf_length: float  # [m]
    foot_radius: float  # [m]

    def foot(self, q, leg: int) -> np.ndarray:
        """Foot centre (..., 3) in the trunk frame for joint angles ``q`` (..., 3) = (hip, thigh, calf) of ``leg``:
        the foot hangs ``calf_length`` below the calf joint and that ``thigh_length`` below the thigh joint, both
        rotated about y (Unitree convention), in the leg plane ``thigh_offset`` from the hip, which turns about x."""
        q = np.asarray(q, dtype=np.float64)
        h, t, c = q[..., 0], q[..., 1], q[..., 2]
        x = -self.thigh_length * np.sin(t) - self.calf_length * np.sin(t + c)
        z = -self.thigh_length * np.cos(t) - self.calf_length * np.cos(t + c)
        y = self.thigh_offset[leg] * np.ones_like(x)
        ch, sh = np.cos(h), np.sin(h)
        return self.hip_pos[leg] + np.stack([x, ch * y - sh * z, sh * y + ch * z], -1)

    def feet(self, q) -> np.ndarray:
        """Foot centres (..., 4, 3) for joint angles ``q`` (..., 12), legs FR, FL, RR, RL x hip, thigh, calf."""
        q = np.asarray(q, dtype=np.float64)
        return np.stack([self.foot(q[..., 3 * k : 3 * k + 3], k) for k in range(4)], -2)

    def standing_height(self, q) -> float:
        """Base height [m] with the trunk level and the feet of pose ``q`` (12) on the ground: the mean foot depth
        below the base plus the foot radius."""
        return float(-self.feet(q)[:, 2].mean() + self.foot_radius)


@dataclass(frozen=True)
class RobotDescription:
    """One robot as this project uses it (see the module docstring); load with :func:`load_robot`."""

    name: str  # identifier: asset file assets/<name>.usda, USD prim /<name>
    title: str  # human-readable, e.g. "Unitree Go2"
    path: Path  # the TOML file
    urdf: str  # as written in the TOML; resolved by urdf_path()
    urdf_source: str  # where the URDF comes from (repository, licence)
    drop_colliders: tuple[str, ...]  # link-name substrings whose colliders are not kept
    joints: tuple[str, ...]  # the 12 driven joints, FR, FL, RR, RL x hip, thigh, calf
    trunk: str  # the floating root body
    feet: tuple[str, ...]  # the 4 foot links (merged into the calves as sphere colliders), FR, FL, RR, RL
    termination_bodies: tuple[str, ...]  # bodies whose ground contact ends an episode
    default_joint_pos: tuple[float, ...]  # 12, joints order: the PD target at action 0 [rad]
    kp: float  # PD stiffness [N m/rad]
    kd: float  # PD damping [N m s/rad]
    action_scale: float  # target = default_joint_pos + action_scale * action
    control_source: str
    spawn_height: float  # base height at reset [m]
    limits: tuple[LimitOverride, ...]
    # standing base height [m], the numerator of the root scale (robot base height / human hip height); None: the
    # kinematic height of the default pose (standing_height())
    base_height: float | None = None
    # an episode ends with the base below this [m]; None: LOW_BASE_RATIO of the standing height
    min_base_height: float | None = None

    def standing_height(self, urdf: str | Path | None = None) -> float:
        """The base height human motion is scaled to: ``base_height`` if the TOML gives one, else the kinematic
        height of the default pose (trunk level, feet on the ground: the legs' mean foot depth below the base plus
        the foot radius), which reads the URDF."""
        if self.base_height is not None:
            return self.base_height
        return self.leg_geometry(urdf).standing_height(self.default_joint_pos)

    def low_base_height(self) -> float:
        """The base height below which an episode ends: ``min_base_height`` if the TOML gives one, else
        :data:`LOW_BASE_RATIO` of :meth:`standing_height` (which may read the URDF)."""
        if self.min_base_height is not None:
            return self.min_base_height
        return LOW_BASE_RATIO * self.standing_height()

    def urdf_search_path(self) -> list[Path]:
        """Folders a relative ``urdf`` is looked up in, first match wins."""
        env = [Path(p) for p in os.environ.get(SEARCH_PATH_ENV, "").split(os.pathsep) if p]
        return [self.path.parent, *env, shipped_urdfs(), SHARED_ASSETS]

    def urdf_path(self) -> Path:
        """The URDF file, or :class:`RobotError` (one line) naming the TOML, the URDF and where it was looked for."""
        given = Path(self.urdf).expanduser()
        if given.is_absolute():
            if given.is_file():
                return given
            raise RobotError(f"{self.path}: URDF {given} not found")
        dirs = self.urdf_search_path()
        for d in dirs:
            if (d / given).is_file():
                return d / given
        raise RobotError(f"{self.path}: URDF '{self.urdf}' not found in {', '.join(map(str, dirs))} "
                         f"(add its folder to ${SEARCH_PATH_ENV})")

    def articulation(self, urdf: str | Path | None = None) -> Articulation:
        """The URDF (``urdf``, default :meth:`urdf_path`) merged, in this description's joint order, with its
        limit overrides applied; checked against the description (bodies, feet, legs, default pose)."""
        path = Path(urdf) if urdf is not None else self.urdf_path()
        continuous = {j: o.position for o in self.limits if o.position is not None for j in o.joints}
        try:
            model = load_urdf(path, root=self.trunk, continuous_limits=continuous, drop_colliders_of=self.drop_colliders)
        except URDFError as exc:  # say which description asked for it
            raise URDFError(f"{self.path}: {exc}") from None
        try:
            model = model.reordered(self.joints)
        except URDFError as exc:
            raise RobotError(f"{self.path}: {exc}") from None
        for o in self.limits:
            for name in o.joints:
                j = model.joint(name)
                if o.position is not None:
                    j.lower, j.upper = o.position
                if o.effort is not None:
                    j.effort = o.effort
                if o.velocity is not None:
                    j.velocity = o.velocity
        self._check(model)
        return model

    def _check(self, model: Articulation) -> None:
        where = f"{self.path} with {model.source}"
        bodies = {b.name for b in model.bodies}
        unknown = [b for b in self.termination_bodies if b not in bodies]
        if unknown:
            raise RobotError(f"{where}: termination bodies {unknown} are not bodies after merging ({sorted(bodies)})")
        for leg in range(4):
            hip, thigh, calf = (model.joint(n) for n in self.joints[3 * leg : 3 * leg + 3])
            if hip.parent != self.trunk or thigh.parent != hip.child or calf.parent != thigh.child:
                raise RobotError(f"{where}: joints {hip.name}, {thigh.name}, {calf.name} are not one leg "
                                 f"(trunk -> hip -> thigh -> calf)")
            host = model.body_holding(self.feet[leg])
            if host is None or host.name != calf.child:
                raise RobotError(f"{where}: foot '{self.feet[leg]}' is not fixed to {calf.child}")
        for name, q in zip(self.joints, self.default_joint_pos):
            j = model.joint(name)
            if not j.lower <= q <= j.upper:
                raise RobotError(f"{where}: default position {q} of {name} is outside its limits [{j.lower}, {j.upper}]")

    def leg_geometry(self, urdf: str | Path | None = None, model: Articulation | None = None) -> LegGeometry:
        """The leg model derived from the URDF (see :class:`LegGeometry`); :class:`RobotError` if the legs
        are not of that form (hip about x, thigh and calf about y, links straight down at q = 0, equal legs)."""
        model = model or self.articulation(urdf)
        where = f"{self.path} with {model.source}"
        hip_pos, offsets, thighs, calves, radii = [], [], [], [], []
        ex, ey = np.eye(3)[0], np.eye(3)[1]

        def require(ok: bool, what: str) -> None:
            if not ok:
                raise RobotError(f"{where}: {what}; the leg model needs hip about x, thigh and calf about y, "
                                 "links straight down at q = 0")

        for leg in range(4):
            hip, thigh, calf = (model.joint(n) for n in self.joints[3 * leg : 3 * leg + 3])
            for j, axis in ((hip, ex), (thigh, ey), (calf, ey)):
                require(np.allclose(j.frame.R, np.eye(3)) and np.allclose(j.axis, axis), f"{j.name}'s axis is {j.axis.tolist()}")
            require(np.allclose(thigh.frame.p[[0, 2]], 0.0), f"{thigh.name} is not along y from the hip joint")
            require(np.allclose(calf.frame.p[:2], 0.0) and calf.frame.p[2] < 0, f"{calf.name} is not below the thigh joint")
            calf_body = model.body(calf.child)
            foot = calf_body.link_frames[self.feet[leg]]
            require(np.allclose(foot.p[:2], 0.0) and foot.p[2] < 0, f"{self.feet[leg]} is not below the calf joint")
            spheres = [c for c in calf_body.colliders if c.source_link == self.feet[leg] and c.kind == "sphere"]
            if len(spheres) != 1:
                raise RobotError(f"{where}: foot '{self.feet[leg]}' has {len(spheres)} sphere colliders, not one")
            hip_pos.append(hip.frame.p)
            offsets.append(thigh.frame.p[1])
            thighs.append(-calf.frame.p[2])
            calves.append(-foot.p[2])
            radii.append(spheres[0].size[0])
        for what, values in (("thigh lengths", thighs), ("calf lengths", calves), ("foot radii", radii)):
            if max(values) - min(values) > 1e-9:
                raise RobotError(f"{where}: {what} differ between legs ({values})")
        hip_pos, offsets = np.array(hip_pos, dtype=float), np.array(offsets, dtype=float)
        hip_pos.flags.writeable = offsets.flags.writeable = False  # frozen like the dataclass
        return LegGeometry(hip_pos, offsets, float(thighs[0]), float(calves[0]), float(radii[0]))


def shipped_asset(name: str) -> Path:
    """``assets/<name>`` (a robot's USD, the ``urdf`` folder): the checkout's, or else the copy installed as package
    data (a wheel has no checkout). The path may not exist."""
    repo = REPO_ROOT / "assets" / name
    if repo.exists():
        return repo
    from importlib.resources import files

    return Path(str(files("crossloco.assets").joinpath(name)))


def shipped_urdfs() -> Path:
    """The folder of the shipped robots' URDFs (BSD-3-Clause, ``assets/urdf/README.md``)."""
    return shipped_asset("urdf")


# ---------------------------------------------------------------------------------------------- reading TOML

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")  # a USD prim name and a file stem
_TOP = {"name", "title", "spawn_height", "base_height", "min_base_height", "joints", "urdf", "bodies", "default_joint_pos", "control", "limits"}


def load_robot(name_or_path: str | Path) -> RobotDescription:
    """A shipped robot by name (one of :data:`ROBOTS`) or a description file (anything ending in ``.toml`` or
    containing a path separator). Errors are :class:`RobotError`, one line naming the file."""
    text = str(name_or_path)
    if text.endswith(".toml") or Path(text).name != text:
        path = Path(text).expanduser()
    elif text in ROBOTS:
        path = ROBOTS_DIR / f"{text}.toml"
    else:
        import difflib

        close = difflib.get_close_matches(text, ROBOTS, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise RobotError(f"unknown robot '{text}': the shipped ones are {', '.join(ROBOTS)} (or give a .toml file){hint}")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise RobotError(f"{path}: no such robot description file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise RobotError(f"{path}: cannot read ({exc.strerror})") from None
    return _parse(data, path)


class _Table:
    """Typed access to one TOML table; every error names the file and the key."""

    def __init__(self, data: dict, path: Path, prefix: str, allowed: set[str]):
        self.data, self.path, self.prefix = data, path, prefix
        extra = sorted(set(data) - allowed)
        if extra:
            raise RobotError(f"{path}: unknown key{'s' if len(extra) > 1 else ''} {', '.join(prefix + k for k in extra)}")

    def fail(self, key: str, what: str):
        raise RobotError(f"{self.path}: {self.prefix}{key} {what}")

    def get(self, key: str, kind: str, default=...):
        if key not in self.data:
            if default is ...:
                self.fail(key, "is missing")
            return default
        v = self.data[key]
        if kind == "str" and isinstance(v, str) and v.strip():
            return v
        if kind == "number" and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
        if kind == "table" and isinstance(v, dict):
            return v
        if kind == "strings" and isinstance(v, list) and all(isinstance(s, str) and s for s in v):
            if len(set(v)) != len(v):
                self.fail(key, "names something twice")
            return tuple(v)
        if kind == "range" and isinstance(v, list) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            if not v[0] < v[1]:
                self.fail(key, f"= {v}: lower is not below upper")
            return (float(v[0]), float(v[1]))
        expected = {"str": "a non-empty string", "number": "a finite number", "table": "a table",
                    "strings": "a list of names", "range": "[lower, upper]"}[kind]
        self.fail(key, f"must be {expected}, not {v!r}")

    def positive(self, key: str, allow_zero: bool = False, default=...) -> float:
        v = self.get(key, "number", default)
        if v is not None and (v < 0 or (v == 0 and not allow_zero)):
            self.fail(key, f"= {v} must be {'>= 0' if allow_zero else '> 0'}")
        return v


def _parse(data: dict, path: Path) -> RobotDescription:
    top = _Table(data, path, "", _TOP)
    name = top.get("name", "str")
    if not _NAME.match(name):
        top.fail("name", f"'{name}' must be an identifier (letters, digits, _)")
    joints = top.get("joints", "strings")
    if len(joints) != 12:
        top.fail("joints", f"has {len(joints)} names, not 12 (FR, FL, RR, RL x hip, thigh, calf)")

    urdf = _Table(top.get("urdf", "table"), path, "urdf.", {"file", "source", "drop_colliders"})
    bodies = _Table(top.get("bodies", "table"), path, "bodies.", {"trunk", "feet", "termination"})
    feet = bodies.get("feet", "strings")
    if len(feet) != 4:
        bodies.fail("feet", f"has {len(feet)} names, not 4 (FR, FL, RR, RL)")
    trunk = bodies.get("trunk", "str")
    termination = bodies.get("termination", "strings")

    pose = _Table(top.get("default_joint_pos", "table"), path, "default_joint_pos.", set(joints))
    default = tuple(pose.get(j, "number") for j in joints)

    control = _Table(top.get("control", "table"), path, "control.", {"kp", "kd", "action_scale", "source"})

    limits = []
    claimed: dict[str, str] = {}
    for key, table in top.get("limits", "table", {}).items():
        prefix = f"limits.{key}."
        if not isinstance(table, dict):
            raise RobotError(f"{path}: limits.{key} must be a table")
        t = _Table(table, path, prefix, {"position", "effort", "velocity", "source"})
        matched = tuple(j for j in joints if key in j)
        if not matched:
            raise RobotError(f"{path}: limits.{key} matches none of the joints")
        for j in matched:
            if j in claimed:
                raise RobotError(f"{path}: limits.{key} and limits.{claimed[j]} both set {j}")
            claimed[j] = key
        o = LimitOverride(key, matched, t.get("source", "str"), t.get("position", "range", None),
                          t.positive("effort", default=None), t.positive("velocity", default=None))
        if (o.position, o.effort, o.velocity) == (None, None, None):
            raise RobotError(f"{path}: limits.{key} sets none of position, effort, velocity")
        limits.append(o)

    return RobotDescription(
        name=name,
        title=top.get("title", "str", name),
        path=path,
        urdf=urdf.get("file", "str"),
        urdf_source=urdf.get("source", "str"),
        drop_colliders=urdf.get("drop_colliders", "strings", ()),
        joints=joints,
        trunk=trunk,
        feet=feet,
        termination_bodies=termination,
        default_joint_pos=default,
        kp=control.positive("kp"),
        kd=control.positive("kd", allow_zero=True),
        action_scale=control.positive("action_scale"),
        control_source=control.get("source", "str"),
        spawn_height=top.positive("spawn_height"),
        limits=tuple(limits),
        base_height=top.positive("base_height", default=None),
        min_base_height=top.positive("min_base_height", default=None),
    )
