"""Read a legged robot's URDF into a rigid-body tree with the fixed links merged (:class:`Articulation`).

A Unitree URDF has far more links than moving parts: the Aliengo's 37 links include a massless `base`, an
`imu_link`, per leg a foot and three rotor links; the Go1 adds cameras and ultrasound sensors, the Go2 a head
and lower-calf collision links. Only 13 of them move independently (trunk + 4 x hip/thigh/calf); the rest hang
off fixed joints. Simulators are faster and better conditioned with those merged, so :func:`load_urdf` folds
every fixed child into its parent: masses add, the centre of mass is the mass-weighted mean, and inertias are
moved to the common COM with the parallel-axis theorem

    I = sum_k  R_k I_k R_k^T + m_k (|d_k|^2 E - d_k d_k^T),      d_k = c_k - c

(all in the parent's link frame; R_k, c_k the child inertial frame's rotation and COM). Colliders of
merged links move into the parent frame, except those of links named in ``drop_colliders_of``.

What is read: links (inertial, collision) and joints. What is ignored, on purpose: `<visual>` (the meshes are
not shipped), `<gazebo>`, `<transmission>` and `<material>` blocks (simulator plugins and actuator wiring, no
rigid-body data), joint `<dynamics>` (all zero in these files), and the `dont_collapse` attribute that
Isaac Gym honours: every fixed joint is merged here, feet included, because a foot is a sphere collider on
its calf whether or not it is a separate body, and a separate 40-60 g foot body would only cost solver time.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class URDFError(ValueError):
    """A URDF that cannot be read; the message names the file and the problem in one line."""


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
    link_frames: dict[str, Frame] = field(default_factory=dict)  # every link of the body (itself too) in its frame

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
class Articulation:
    """The merged rigid-body tree of one URDF: what a simulator needs, nothing about how it is controlled."""

    name: str
    source: Path
    bodies: list[Body]  # bodies[0] is the root
    joints: list[Joint]  # topological order: parents before children

    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    def joint(self, name: str) -> Joint:
        return next(j for j in self.joints if j.name == name)

    def body_holding(self, link: str) -> Body | None:
        """The body that ``link`` was merged into (or that is ``link``), None if the URDF has no such link."""
        return next((b for b in self.bodies if link in b.link_frames), None)

    @property
    def total_mass(self) -> float:
        return sum(b.mass for b in self.bodies)

    def reordered(self, joint_names) -> "Articulation":
        """The same tree with its joints in ``joint_names`` order and its bodies as [root, child of each joint]:
        the order every consumer (USD writer, Newton's importer, the policy's action vector) then sees.
        ``joint_names`` must name every movable joint once, each after the joint that carries its parent."""
        names = list(joint_names)
        have = [j.name for j in self.joints]
        if sorted(names) != sorted(have):
            missing, extra = sorted(set(have) - set(names)), sorted(set(names) - set(have))
            raise URDFError(f"{self.source}: joint order does not match the URDF's movable joints "
                            f"(not named: {missing}, not in the URDF: {extra})")
        seen = {self.bodies[0].name}
        joints = []
        for name in names:
            j = self.joint(name)
            if j.parent not in seen:
                raise URDFError(f"{self.source}: joint '{name}' comes before the joint that moves its parent '{j.parent}'")
            seen.add(j.child)
            joints.append(j)
        bodies = [self.bodies[0]] + [self.body(j.child) for j in joints]
        return Articulation(self.name, self.source, bodies, joints)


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
) -> Articulation:
    """Parse ``path`` into an :class:`Articulation` with fixed joints merged into their parents.

    Args:
        root: name of the link that becomes the floating root body; default: the first link with mass
            below the URDF's root (Aliengo: ``trunk``, since ``base`` is a massless dummy). Links above it
            must be massless: their mass would otherwise be lost silently.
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
        body.link_frames[link_name] = to_body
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
    kept = {name for b in bodies for name in b.link_frames}
    lost = [name for name in links if name not in kept and _link_mass(links[name], path) > 0.0]
    if lost:
        raise URDFError(f"{path}: links {lost} carry mass but are not below the root link '{root}'")
    return Articulation(robot.get("name", path.stem), path, bodies, out_joints)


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
            raise URDFError(f"{where}: continuous joint has no position limit (give it one: continuous_limits, "
                           "or a position in the robot description's [limits])")
        lower, upper = match[0]
    else:
        lower, upper = _attr(lim, "lower", where), _attr(lim, "upper", where)
    if not lower < upper:
        raise URDFError(f"{where}: lower limit {lower} is not below upper limit {upper}")
    kind = "prismatic" if jtype == "prismatic" else "revolute"
    return Joint(name, kind, parent, j.find("child").get("link"), frame, axis, lower, upper, effort, velocity)
