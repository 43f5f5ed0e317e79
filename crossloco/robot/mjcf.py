"""Write a robot as an MJCF model (MuJoCo's XML): the robot of its USD asset, for C MuJoCo outside Newton.

The numbers come from where ``assets/<robot>.usda`` gets them (:func:`crossloco.robot.asset.build_robot_asset`): the
URDF merged by :mod:`crossloco.robot.urdf` in the description's joint order with its limit overrides, and the
description's PD gains. The rest is what training simulates the asset with, which the USD does not carry: the
settings Newton's MuJoCo solver (``SolverMuJoCo``) gives a USD articulation without MuJoCo attributes, and the
env's contact softness (:class:`crossloco.config.SolverConfig`). Layout (Z up, metres, kilograms, radians)::

    <option>            timestep (default 2 ms), implicitfast, pyramidal cone, Newton solver
    ground              plane, friction 1 (Newton's default shape mu; contact friction is the max of two geoms)
    <trunk>             free joint; inertial = mass, COM, full inertia tensor about the COM (body frame)
      <FR_hip> ...      hinge joints in the description's order (FR, FL, RR, RL x hip, thigh, calf), placed at
                        the q = 0 pose; range = the joint limits; armature, damping, frictionloss 0
        geoms           box / sphere / cylinder colliders, contype 0 conaffinity 1 (the robot touches only the
                        ground: the env builds it without self-collisions), solref (contact_timeconst, 1)
    <actuator>          one <position> per joint: kp, kv = kd, forcerange = +-effort limit
    <keyframe> spawn    the reset state: base at spawn_height, joints at the default pose, ctrl = that pose

Joint limits: Newton gives a USD joint limit stiffness ``limit_ke`` 1e4 N m/rad and damping ``limit_kd``
10 N m s/rad (ModelBuilder's defaults) and turns them into MuJoCo's ``solreflimit`` (time constant, damping
ratio) scaled by the joint's ``dof_invweight0`` so that MuJoCo's limit force has that stiffness; this module
does the same, from a first compile of the model. Not carried over: velocity limits (Newton's MuJoCo solver
does not enforce them either) and the ground contact ``gap`` Newton adds (inactive contacts only, no force).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from datetime import date
from pathlib import Path

import numpy as np

from .asset import body_world_frames, matrix_to_quat
from .urdf import Articulation

__all__ = ["GROUND_FRICTION", "LIMIT_KE", "LIMIT_KD", "build_mjcf", "build_robot_mjcf", "robot_mjcf_xml", "limit_solref"]

GROUND_FRICTION = 1.0  # Newton's default shape friction (ModelBuilder.ShapeConfig.mu), the ground's in training
LIMIT_KE = 1.0e4  # Newton's default joint limit stiffness [N m/rad] (ModelBuilder.JointDofConfig.limit_ke)
LIMIT_KD = 10.0  # Newton's default joint limit damping [N m s/rad] (JointDofConfig.limit_kd)
LIMIT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default solimp, which Newton keeps for limits and contacts
TORSIONAL_FRICTION, ROLLING_FRICTION = 0.005, 0.0001  # MuJoCo's defaults (unused with condim 3)


def _num(x: float) -> str:
    """A number as MJCF text: round-trips float64 (repr), no trailing noise for integers."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _wxyz(R: np.ndarray) -> str:
    return _vec(matrix_to_quat(R))  # (w, x, y, z), MuJoCo's order


def limit_solref(invweight: float, ke: float = LIMIT_KE, kd: float = LIMIT_KD,
                 dmax: float = LIMIT_SOLIMP[1]) -> tuple[float, float]:
    """MuJoCo ``solreflimit`` (time constant [s], damping ratio) whose limit force has stiffness ``ke`` and
    damping ``kd`` in joint space, for a joint of ``dof_invweight0`` = ``invweight``: Newton's conversion
    (``SolverMuJoCo``, ``update_jnt_solref_from_invweight0_kernel``), since MuJoCo scales a constraint's
    stiffness by 1 / (invweight (1 - dmax))."""
    factor = invweight * (1.0 - dmax) if invweight > 0.0 and dmax < 1.0 else 1.0
    k, b = max(ke * factor, 1e-15), max(kd * factor, 1e-15)
    return 2.0 / b, b / 2.0 * math.sqrt(1.0 / k)


def build_mjcf(
    desc: Articulation,
    stiffness: float,
    damping: float,
    root_name: str,
    default_joint_pos,
    spawn_height: float,
    contact_timeconst: float = 0.01,
    timestep: float = 0.002,
    armature: float = 0.0,
    limit_solrefs: dict[str, tuple[float, float]] | None = None,
    documentation: str = "",
) -> str:
    """MJCF text of ``desc`` (see the module docstring).

    Args:
        stiffness, damping: PD gains kp [N m/rad] and kd [N m s/rad], the same for every joint.
        default_joint_pos: one value per joint of ``desc`` (its order): the spawn pose and the targets at action 0.
        contact_timeconst: contact solref time constant [s] (:attr:`SolverConfig.contact_timeconst`); 0: MuJoCo's 0.02.
        limit_solrefs: ``solreflimit`` per joint name; None leaves MuJoCo's default (see :func:`build_robot_mjcf`).
        documentation: a comment at the top of the file (where the numbers come from).
    """
    if len(default_joint_pos) != len(desc.joints):
        raise ValueError(f"{len(default_joint_pos)} default positions for {len(desc.joints)} joints")
    timeconst = contact_timeconst if contact_timeconst > 0 else 0.02
    root = ET.Element("mujoco", model=root_name)
    if documentation:
        root.append(ET.Comment(" " + " ".join(documentation.replace("--", "-").split()) + " "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true", inertiafromgeom="false")
    ET.SubElement(root, "option", timestep=_num(timestep), gravity="0 0 -9.81", integrator="implicitfast",
                  cone="pyramidal", solver="Newton")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="1", condim="3",
                  friction=_vec((GROUND_FRICTION, TORSIONAL_FRICTION, ROLLING_FRICTION)),
                  solref=f"{_num(timeconst)} 1", solimp=_vec(LIMIT_SOLIMP))
    ET.SubElement(default, "joint", armature=_num(armature), damping="0", frictionloss="0",
                  solimplimit=_vec(LIMIT_SOLIMP))
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "geom", name="ground", type="plane", size="0 0 0.05", contype="1", conaffinity="0")

    frames = body_world_frames(desc)
    trunk = desc.bodies[0]
    elems = {trunk.name: ET.SubElement(world, "body", name=trunk.name, pos=_vec((0.0, 0.0, spawn_height)))}
    ET.SubElement(elems[trunk.name], "freejoint", name="root")
    _body_contents(elems[trunk.name], trunk)
    for j in desc.joints:
        body = desc.body(j.child)
        el = ET.SubElement(elems[j.parent], "body", name=body.name, pos=_vec(j.frame.p))
        if not np.allclose(j.frame.R, np.eye(3)):
            el.set("quat", _wxyz(j.frame.R))
        attrs = {"name": j.name, "type": "hinge" if j.kind == "revolute" else "slide", "axis": _vec(j.axis),
                 "range": _vec((j.lower, j.upper))}
        if limit_solrefs and j.name in limit_solrefs:
            attrs["solreflimit"] = _vec(limit_solrefs[j.name])
        ET.SubElement(el, "joint", attrs)
        _body_contents(el, body)
        elems[body.name] = el
    assert set(frames) == set(elems)

    act = ET.SubElement(root, "actuator")
    for j in desc.joints:
        ET.SubElement(act, "position", name=j.name, joint=j.name, kp=_num(stiffness), kv=_num(damping),
                      forcelimited="true", forcerange=_vec((-j.effort, j.effort)))
    keys = ET.SubElement(root, "keyframe")
    q = [float(v) for v in default_joint_pos]
    ET.SubElement(keys, "key", name="spawn", qpos=_vec([0.0, 0.0, spawn_height, 1.0, 0.0, 0.0, 0.0, *q]), ctrl=_vec(q))
    ET.indent(root, "  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def _body_contents(el: ET.Element, body) -> None:
    I = 0.5 * (body.inertia + body.inertia.T)
    ET.SubElement(el, "inertial", pos=_vec(body.com), mass=_num(body.mass),
                  fullinertia=_vec((I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])))
    for k, col in enumerate(body.colliders):
        attrs = {"name": f"{body.name}_collision_{k}_{col.source_link}", "pos": _vec(col.frame.p)}
        if not np.allclose(col.frame.R, np.eye(3)):
            attrs["quat"] = _wxyz(col.frame.R)
        if col.kind == "box":
            attrs.update(type="box", size=_vec(np.asarray(col.size) / 2.0))  # MJCF boxes take half extents
        elif col.kind == "sphere":
            attrs.update(type="sphere", size=_num(col.size[0]))
        elif col.kind == "cylinder":
            attrs.update(type="cylinder", size=_vec((col.size[0], col.size[1] / 2.0)))  # radius, half length, along z
        else:
            raise ValueError(f"collider kind {col.kind!r} is not supported")
        ET.SubElement(el, "geom", attrs)


def robot_mjcf_xml(
    robot,
    urdf: str | Path | None = None,
    stiffness: float | None = None,
    damping: float | None = None,
    contact_timeconst: float | None = None,
    timestep: float = 0.002,
    default_joint_pos=None,
    spawn_height: float | None = None,
) -> tuple[str, Articulation]:
    """The MJCF text of ``robot`` (a :class:`~crossloco.robot.description.RobotDescription`) and the merged articulation
    it was written from; the arguments replace the description's (or, for ``contact_timeconst``, the env's
    default) values. Joint-limit softness is Newton's (:func:`limit_solref`), from a first compile."""
    import mujoco

    from crossloco.config import SolverConfig

    model = robot.articulation(urdf)
    kp = robot.kp if stiffness is None else stiffness
    kd = robot.kd if damping is None else damping
    tc = SolverConfig().contact_timeconst if contact_timeconst is None else contact_timeconst
    pose = robot.default_joint_pos if default_joint_pos is None else tuple(default_joint_pos)
    h = robot.spawn_height if spawn_height is None else spawn_height
    overrides = "; ".join(o.describe() for o in robot.limits)
    doc = (f"{robot.title} as MJCF, generated by `crossloco export mjcf` on {date.today()} from {robot.path.name} and "
           f"{model.source.name} ({robot.urdf_source}): the robot of assets/{robot.name}.usda. Fixed links merged"
           + (f"; {overrides}" if overrides else "")
           + f"; position actuators kp {kp} N*m/rad, kv {kd} N*m*s/rad, forcerange = the effort limits; contact solref "
           f"({tc}, 1); joint-limit solref from Newton's limit_ke {LIMIT_KE:g}, limit_kd {LIMIT_KD:g}.")
    args = dict(desc=model, stiffness=kp, damping=kd, root_name=robot.name, default_joint_pos=pose, spawn_height=h,
                contact_timeconst=tc, timestep=timestep, documentation=doc)
    first = mujoco.MjModel.from_xml_string(build_mjcf(**args))
    solrefs = {}
    for j in model.joints:
        jid = mujoco.mj_name2id(first, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        solrefs[j.name] = limit_solref(float(first.dof_invweight0[first.jnt_dofadr[jid]]))
    return build_mjcf(**args, limit_solrefs=solrefs), model


def build_robot_mjcf(robot, out: str | Path, **kwargs) -> tuple[Path, Articulation]:
    """Write :func:`robot_mjcf_xml` of ``robot`` to ``out`` atomically, after MuJoCo compiled it."""
    import mujoco

    from crossloco.core.io import write_text_atomic

    out = Path(out)
    if out.suffix.lower() != ".xml":
        raise ValueError(f"{out}: an MJCF file must end in .xml")
    if not out.parent.exists():
        raise ValueError(f"{out}: folder {out.parent} does not exist")
    xml, model = robot_mjcf_xml(robot, **kwargs)
    mujoco.MjModel.from_xml_string(xml)  # never write a model MuJoCo cannot load
    return write_text_atomic(out, xml), model
