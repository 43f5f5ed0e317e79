"""Read a legged robot's URDF into a rigid-body description with the fixed links merged.

The Aliengo URDF has 37 links: a massless `base`, the `trunk`, an `imu_link`, and per leg a hip, thigh,
calf, foot and three rotor links. Only 13 of them move independently (trunk + 4 x hip/thigh/calf); the
rest hang off fixed joints. Simulators are faster and better conditioned with those merged, so
:func:`load_urdf` folds every fixed child into its parent: masses add, the centre of mass is the
mass-weighted mean, and inertias are moved to the common COM with the parallel-axis theorem

    I = sum_k  R_k I_k R_k^T + m_k (|d_k|^2 E - d_k d_k^T),      d_k = c_k - c

(all in the parent's link frame; R_k, c_k the child inertial frame's rotation and COM). Colliders of
merged links move into the parent frame, except those listed in ``drop_colliders_of`` (see
:data:`ALIENGO_DROPPED_COLLIDERS`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class URDFError(ValueError):
    """A URDF that cannot be read; the message names the file and the problem in one line."""


# Colliders that the official URDF declares but that are stale or meaningless for simulation:
# the rotor cylinders are commented out in unitree_ros' leg.xacro (the hip rotors sit inside the
# trunk box) and the IMU carries a 1 mm box. See shared/assets/aliengo/PARAMETERS.md section 4.
ALIENGO_DROPPED_COLLIDERS = ("_rotor", "imu_link")

# The URDF's thigh joints are `continuous`; the hardware range from unitree_legged_sdk's
# aliengo_const.h (PARAMETERS.md section 4.1) is the conservative limit to give them.
ALIENGO_THIGH_LIMITS = (-0.524, 3.927)

LEG_ORDER = ("FR", "FL", "RR", "RL")
JOINT_KINDS = ("hip", "thigh", "calf")


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw to a rotation matrix: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass
class Frame:
    """A rigid transform x_parent = R x_child + p."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __mul__(self, other: "Frame") -> "Frame":
        return Frame(self.R @ other.R, self.R @ other.p + self.p)


@dataclass
class Collider:
    """A primitive collision shape in its body's frame. ``size``: box full extents (3,), sphere (r,),
    cylinder (r, length) along the shape frame's z axis (the URDF convention)."""

    kind: str
    size: tuple
    frame: Frame
    source_link: str


@dataclass
class Body:
    name: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # about the COM, body frame
    colliders: list[Collider] = field(default_factory=list)
    merged: list[str] = field(default_factory=list)  # fixed links folded into this body

    def add_mass(self, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
        """Fold a point of mass ``mass`` at ``com`` with inertia ``inertia`` (about ``com``) into the body."""
        total = self.mass + mass
        if total <= 0.0:
            return
        new_com = (self.mass * self.com + mass * com) / total
        self.inertia = _shift(self.inertia, self.mass, self.com - new_com) + _shift(inertia, mass, com - new_com)
        self.mass, self.com = total, new_com


def _shift(inertia: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis theorem: inertia about a point offset by -d from the COM."""
    return inertia + mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))


@dataclass
class Joint:
    name: str
    kind: str  # "revolute" (continuous joints become revolute with a limit) or "prismatic"
    parent: str
    child: str
    frame: Frame  # joint frame in the parent body's frame (= child body frame at q = 0)
    axis: np.ndarray
    lower: float
    upper: float
    effort: float
    velocity: float


@dataclass
class RobotDescription:
    name: str
    source: Path
    bodies: list[Body]  # bodies[0] is the root
    joints: list[Joint]  # topological order: parents before children

    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    @property
    def total_mass(self) -> float:
        return sum(b.mass for b in self.bodies)


def _floats(text: str | None, n: int, default: float, where: str) -> np.ndarray:
    if text is None:
        return np.full(n, default, dtype=float)
    try:
        values = [float(v) for v in text.split()]
    except ValueError as exc:
        raise URDFError(f"{where}: not a number ({exc})") from None
    if len(values) != n:
        raise URDFError(f"{where}: expected {n} numbers, got {len(values)}")
    return np.array(values)


def _origin(elem, where: str) -> Frame:
    o = elem.find("origin") if elem is not None else None
    if o is None:
        return Frame()
    return Frame(rpy_to_matrix(_floats(o.get("rpy"), 3, 0.0, where)), _floats(o.get("xyz"), 3, 0.0, where))


def _attr(elem, name: str, where: str) -> float:
    v = elem.get(name)
    if v is None:
        raise URDFError(f"{where}: missing attribute '{name}'")
    try:
        return float(v)
    except ValueError:
        raise URDFError(f"{where}: attribute '{name}'={v!r} is not a number") from None


def load_urdf(
    path: str | Path,
    root: str | None = None,
    continuous_limits: dict[str, tuple[float, float]] | None = None,
    drop_colliders_of: tuple[str, ...] = (),
) -> RobotDescription:
    """Parse ``path`` into a :class:`RobotDescription` with fixed joints merged into their parents.

    Args:
        root: name of the link that becomes the floating root body; default: the first link with mass
            below the URDF's root (Aliengo: ``trunk``, since ``base`` is a massless dummy).
        continuous_limits: position limits for ``continuous`` joints, keyed by a substring of the joint
            name (e.g. ``{"thigh": (-0.524, 3.927)}``); a continuous joint without one is an error,
            because an unlimited leg joint is never what a locomotion policy should see.
        drop_colliders_of: substrings of link names whose colliders are not kept.
    """
    path = Path(path)
    if not path.is_file():
        raise URDFError(f"{path}: no such URDF file")
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise URDFError(f"{path}: not valid XML ({exc})") from None
    robot = tree.getroot()
    if robot.tag != "robot":
        raise URDFError(f"{path}: root element is <{robot.tag}>, not <robot>")

    links = {l.get("name"): l for l in robot.findall("link")}
    joints = robot.findall("joint")
    if not links or not joints:
        raise URDFError(f"{path}: no <link> or <joint> elements")
    children: dict[str, list] = {}
    parent_of: dict[str, str] = {}
    for j in joints:
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            raise URDFError(f"{path}: joint '{j.get('name')}' lacks <parent> or <child>")
        children.setdefault(p.get("link"), []).append(j)
        parent_of[c.get("link")] = p.get("link")
    tops = [n for n in links if n not in parent_of]
    if len(tops) != 1:
        raise URDFError(f"{path}: expected one root link, found {tops}")

    if root is None:
        # walk down fixed joints from the URDF root (`world` -> `base` -> `trunk`) to the first link
        # with mass: that is the floating body.
        root = tops[0]
        while _link_mass(links[root], path) == 0.0:
            kids = [j for j in children.get(root, []) if j.get("type") == "fixed"]
            if len(kids) != 1:
                break
            root = kids[0].find("child").get("link")
    if root not in links:
        raise URDFError(f"{path}: root link '{root}' not found")

    bodies: list[Body] = []
    out_joints: list[Joint] = []
    continuous_limits = continuous_limits or {}

    def fold(link_name: str, body: Body, to_body: Frame) -> None:
        """Add ``link_name``'s inertia and colliders to ``body`` (link frame = to_body in body frame),
        then recurse into its children."""
        link = links[link_name]
        where = f"{path}: link '{link_name}'"
        inertial = link.find("inertial")
        if inertial is not None:
            f = to_body * _origin(inertial, where)
            m = _link_mass(link, path)
            I_local = _inertia(inertial, where)
            body.add_mass(m, f.p, f.R @ I_local @ f.R.T)
        if not any(s in link_name for s in drop_colliders_of):
            for col in link.findall("collision"):
                body.colliders.append(_collider(col, to_body * _origin(col, where), link_name, where))
        if link_name != body.name:
            body.merged.append(link_name)
        for j in children.get(link_name, []):
            child = j.find("child").get("link")
            jwhere = f"{path}: joint '{j.get('name')}'"
            jframe = _origin(j, jwhere)
            jtype = j.get("type")
            if jtype == "fixed":
                fold(child, body, to_body * jframe)
            elif jtype in ("revolute", "continuous", "prismatic"):
                out_joints.append(_joint(j, body.name, to_body * jframe, continuous_limits, jwhere))
                new_body = Body(child)
                bodies.append(new_body)
                fold(child, new_body, Frame())
            else:
                raise URDFError(f"{jwhere}: joint type '{jtype}' is not supported")

    root_body = Body(root)
    bodies.append(root_body)
    fold(root, root_body, Frame())
    return RobotDescription(robot.get("name", path.stem), path, bodies, out_joints)


def _link_mass(link, path) -> float:
    inertial = link.find("inertial")
    if inertial is None or inertial.find("mass") is None:
        return 0.0
    return _attr(inertial.find("mass"), "value", f"{path}: link '{link.get('name')}' <mass>")


def _inertia(inertial, where) -> np.ndarray:
    e = inertial.find("inertia")
    if e is None:
        return np.zeros((3, 3))
    v = {k: float(e.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array(
        [[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]]
    )


def _collider(col, frame: Frame, link_name: str, where: str) -> Collider:
    geom = col.find("geometry")
    shape = None if geom is None else next(iter(geom), None)
    if shape is None:
        raise URDFError(f"{where}: <collision> without geometry")
    if shape.tag == "box":
        return Collider("box", tuple(_floats(shape.get("size"), 3, 0.0, where)), frame, link_name)
    if shape.tag == "sphere":
        return Collider("sphere", (_attr(shape, "radius", where),), frame, link_name)
    if shape.tag == "cylinder":
        return Collider("cylinder", (_attr(shape, "radius", where), _attr(shape, "length", where)), frame, link_name)
    raise URDFError(f"{where}: collision geometry <{shape.tag}> is not a primitive (box, sphere, cylinder)")


def _joint(j, parent: str, frame: Frame, continuous_limits, where) -> Joint:
    jtype = j.get("type")
    axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None, 3, 0.0, where)
    if j.find("axis") is None:
        axis = np.array([1.0, 0.0, 0.0])  # the URDF default
    if not np.isclose(np.linalg.norm(axis), 1.0, atol=1e-6):
        raise URDFError(f"{where}: axis {axis.tolist()} is not a unit vector")
    lim = j.find("limit")
    if lim is None:
        raise URDFError(f"{where}: missing <limit> (effort and velocity are required)")
    effort, velocity = _attr(lim, "effort", where), _attr(lim, "velocity", where)
    name = j.get("name")
    if jtype == "continuous":
        match = [v for k, v in continuous_limits.items() if k in name]
        if not match:
            raise URDFError(f"{where}: continuous joint has no position limit; pass one in continuous_limits")
        lower, upper = match[0]
    else:
        lower, upper = _attr(lim, "lower", where), _attr(lim, "upper", where)
    if not lower < upper:
        raise URDFError(f"{where}: lower limit {lower} is not below upper limit {upper}")
    kind = "prismatic" if jtype == "prismatic" else "revolute"
    return Joint(name, kind, parent, j.find("child").get("link"), frame, axis, lower, upper, effort, velocity)


def load_aliengo(path: str | Path) -> RobotDescription:
    """The official Unitree Aliengo URDF with this project's choices: thigh limits from the SDK,
    stale rotor/IMU colliders dropped, and the 12 joints checked to be FR, FL, RR, RL x hip, thigh, calf."""
    desc = load_urdf(
        path, continuous_limits={"thigh": ALIENGO_THIGH_LIMITS}, drop_colliders_of=ALIENGO_DROPPED_COLLIDERS
    )
    expected = [f"{leg}_{k}_joint" for leg in LEG_ORDER for k in JOINT_KINDS]
    got = [j.name for j in desc.joints]
    if got != expected:
        raise URDFError(f"{path}: joints {got} are not the Aliengo's {expected}")
    return desc
