"""The env's Newton scene: N copies of the robot replicated on a ground plane, their MuJoCo Warp solver and the index
maps the kernels need (:func:`build_scene`, used by :class:`crossloco.sim.env.QuadrupedEnv`).

Joint order everywhere outside Newton (actions, ``p_r``, ``s_r``): the robot description's (FR, FL, RR, RL x hip,
thigh, calf); ``joint_coord`` / ``joint_dof`` map that order to each env's coordinates and DOFs, whatever order
Newton's importer gives them. Env i's bodies, shapes, coordinates and DOFs are the i-th block of each of
Newton's arrays (checked here once); the ground plane comes after every env's shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

import mujoco_warp
import newton

from crossloco.config import EnvConfig
from crossloco.robot.embodiment import EnvRobot


@dataclass
class Scene:
    """What :func:`build_scene` returns. Per-joint arrays are (num_joints,) in the robot's joint order."""

    model: newton.Model
    solver: newton.solvers.SolverMuJoCo
    observables: object  # the solver's OVERFLOW and QFRC_ACTUATOR observables
    joint_coord: np.ndarray  # joint j's coordinate index inside one env
    joint_dof: np.ndarray  # joint j's DOF index inside one env
    coords_per_env: int
    dofs_per_env: int
    shapes_per_env: int
    bodies_per_env: int
    default_q: np.ndarray  # the standing pose [rad]
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    effort_limit: np.ndarray  # [N m]
    kp: np.ndarray  # PD stiffness [N m/rad]
    kd: np.ndarray  # PD damping [N m s/rad]
    trunk_mass: float  # [kg]
    trunk_com: np.ndarray  # (3,) in the trunk frame [m]
    trunk_inertia: np.ndarray  # (3, 3) about the centre of mass [kg m^2]
    watched: np.ndarray  # the shapes (inside one env) whose ground contact ends an episode
    watched_bodies: tuple[str, ...]  # the body of each watched shape
    capacity_bits: int  # solver overflow bits that mean lost contacts or constraint rows
    iteration_bits: int  # solver overflow bits that mean only "stopped at the iteration limit"
    nconmax: int  # contact slots per world (the configured value, or the robot's worst case)
    njmax: int  # constraint rows per world (likewise)


# The most contacts MuJoCo Warp's collision function writes for one shape against a plane: a shape entirely below it
# (every corner of a box, the rim points of a cylinder, both ends of a capsule); tests/test_overflow.py checks them
# against MuJoCo Warp with the Aliengo sunk under the ground.
PLANE_CONTACTS = {newton.GeoType.SPHERE: 1, newton.GeoType.CAPSULE: 2, newton.GeoType.ELLIPSOID: 1,
                  newton.GeoType.CYLINDER: 4, newton.GeoType.BOX: 8, newton.GeoType.MESH: 4,
                  newton.GeoType.CONVEX_MESH: 4}
UNLIMITED = 1e9  # a joint bound beyond this is none (Newton writes +-1e10 for an unlimited joint)


def contact_budget(model: newton.Model, shapes_per_env: int, dofs_per_env: int, cone: str) -> tuple[int, int]:
    """(contact slots, constraint rows) that one world of ``model`` can need at most: every colliding shape of the
    robot against the ground at :data:`PLANE_CONTACTS` (its worst case: the robot under the ground, as a world whose
    physics broke can be), each contact at its rows (pyramidal cone 2 (condim - 1), elliptic condim), plus a row per
    limited joint DOF and per DOF with friction loss. Self-collisions are off (build_scene), so the ground is the
    only shape a robot's shape meets. With these sizes no world can overflow its rows, nor can MuJoCo Warp's one
    contact pool of ``nconmax`` x worlds (an overflow of the pool is flagged in every world)."""
    kinds = model.shape_type.numpy()[:shapes_per_env]
    collides = (model.shape_flags.numpy()[:shapes_per_env] & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0
    condim = model.mujoco.condim.numpy()[:shapes_per_env]
    unknown = sorted({newton.GeoType(k).name for k in kinds[collides] if k not in PLANE_CONTACTS})
    if unknown:
        raise ValueError(f"no contact bound for {', '.join(unknown)} shapes: set env.solver.nconmax and env.solver.njmax")
    per_contact = condim if cone == "elliptic" else np.maximum(1, 2 * (condim - 1))
    contacts = np.array([PLANE_CONTACTS.get(int(k), 0) for k in kinds]) * collides
    lower, upper = (a.numpy()[:dofs_per_env] for a in (model.joint_limit_lower, model.joint_limit_upper))
    dof_rows = ((lower > -UNLIMITED) | (upper < UNLIMITED)).sum() + (model.joint_friction.numpy()[:dofs_per_env] > 0).sum()
    return int(contacts.sum()), int((contacts * per_contact).sum() + dof_rows)


def build_scene(cfg: EnvConfig, robot: EnvRobot, num_envs: int) -> Scene:
    """``robot``'s asset at its standing pose with its PD gains (the asset's drive unless overridden), replicated
    ``num_envs`` times ``cfg.env_spacing`` apart, a ground plane, and the solver of ``cfg.solver``; on the current
    Warp device. ``ValueError`` for an asset that is not the robot with a floating trunk first, or whose drive
    disagrees with the description (an asset built before the description changed)."""
    asset = str(robot.asset())
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.add_usd(
        asset,
        xform=wp.transform(wp.vec3(0.0, 0.0, robot.spawn_height), wp.quat_identity()),
        floating=True,
        enable_self_collisions=False,
    )
    names = [label.rsplit("/", 1)[-1] for label in builder.joint_label]
    missing = [n for n in robot.joint_names if n not in names]
    if missing or builder.joint_type[0] != newton.JointType.FREE:
        raise ValueError(f"{asset}: not a {robot.name} articulation with a floating base (missing joints {missing})")
    jid = [names.index(n) for n in robot.joint_names]
    joint_coord = np.array([builder.joint_q_start[k] for k in jid], dtype=np.int32)
    joint_dof = np.array([builder.joint_qd_start[k] for k in jid], dtype=np.int32)

    default_q = np.asarray(robot.default_pose, dtype=np.float32)
    for gains, own, value in ((builder.joint_target_ke, robot.description.kp, robot.stiffness),
                              (builder.joint_target_kd, robot.description.kd, robot.damping)):
        if value is None and not np.allclose([gains[d] for d in joint_dof], own, rtol=1e-5, atol=1e-6):
            raise ValueError(f"{asset}: its PD drive ({gains[joint_dof[0]]:g}) is not {robot.description.path.name}'s "
                             f"({own:g}): rebuild it with `crossloco asset build --robot {robot.name}`")
    for j in range(robot.num_joints):
        c, d = joint_coord[j], joint_dof[j]
        builder.joint_q[c] = float(default_q[j])
        builder.joint_target_q[c] = float(default_q[j])  # targets follow the coordinate layout
        if robot.stiffness is not None:
            builder.joint_target_ke[d] = robot.stiffness
        if robot.damping is not None:
            builder.joint_target_kd[d] = robot.damping
    per_joint = lambda values: np.array([values[d] for d in joint_dof], dtype=np.float32)  # noqa: E731
    first = builder.body_label[0].rsplit("/", 1)[-1] if builder.body_count else None
    if first != robot.trunk:
        raise ValueError(f"{asset}: the first body must be {robot.name}'s trunk {robot.trunk!r}, got {first!r}")
    watched = np.array(
        [
            s
            for s in range(builder.shape_count)
            if any(t in builder.body_label[builder.shape_body[s]].rsplit("/", 1)[-1] for t in robot.termination_bodies)
        ],
        dtype=np.int32,
    )

    scene = newton.ModelBuilder()
    scene.replicate(builder, num_envs, spacing=(cfg.env_spacing, cfg.env_spacing, 0.0))
    scene.add_ground_plane()
    model = scene.finalize()
    # The kernels index env i's shapes as i * shapes_per_env + k: check the layout once.
    shape_body = model.shape_body.numpy()
    local = np.arange(builder.shape_count)
    for i in (0, num_envs - 1):
        expected = np.asarray(builder.shape_body)[local] + i * builder.body_count
        if not np.array_equal(shape_body[i * builder.shape_count + local], expected):
            raise RuntimeError("unexpected shape layout after replicate()")

    s = cfg.solver
    if s.contact_timeconst > 0.0:
        solref = np.tile(np.array([s.contact_timeconst, 1.0], dtype=np.float32), (model.shape_count, 1))
        model.mujoco.solref.assign(solref)
        model.mujoco.solref_mode.fill_(1)  # SOLREF_MODE_RAW: use solref as written
    worst = contact_budget(model, builder.shape_count, builder.joint_dof_count, s.cone)
    nconmax, njmax = (worst[0] if s.nconmax is None else s.nconmax), (worst[1] if s.njmax is None else s.njmax)
    solver = newton.solvers.SolverMuJoCo(
        model, solver=s.solver, iterations=s.iterations, ls_iterations=s.ls_iterations, nconmax=nconmax, njmax=njmax,
        cone=s.cone,
    )  # fmt: skip
    bits = newton.solvers.SolverMuJoCo.OverflowBits
    mjw_bits = mujoco_warp.OverflowType
    # MuJoCo Warp prints a line per world and step that hits its iteration limits (hundreds of thousands of lines per
    # training run with randomisation); the env counts them instead (counts()["solver_iteration_limit"])
    solver.mjw_model.opt.warn_overflow &= ~int(mjw_bits.ITERATIONS | mjw_bits.LS_ITERATIONS)
    capacity_bits = int(mjw_bits.NEFC | mjw_bits.NJMAX_NNZ | mjw_bits.BROADPHASE | mjw_bits.NARROWPHASE | mjw_bits.NVMAX)
    kinds = {solver.ObservableKind.OVERFLOW, solver.ObservableKind.QFRC_ACTUATOR}
    return Scene(
        model=model, solver=solver, observables=solver.observables(kinds), joint_coord=joint_coord,
        joint_dof=joint_dof, coords_per_env=builder.joint_coord_count, dofs_per_env=builder.joint_dof_count,
        shapes_per_env=builder.shape_count, bodies_per_env=builder.body_count, default_q=default_q,
        joint_lower=per_joint(builder.joint_limit_lower), joint_upper=per_joint(builder.joint_limit_upper),
        effort_limit=per_joint(builder.joint_effort_limit), kp=per_joint(builder.joint_target_ke),
        kd=per_joint(builder.joint_target_kd), trunk_mass=float(builder.body_mass[0]),
        trunk_com=np.array(builder.body_com[0], dtype=np.float32),
        trunk_inertia=np.array(builder.body_inertia[0], dtype=np.float32).reshape(3, 3), watched=watched,
        watched_bodies=tuple(builder.body_label[builder.shape_body[s]].rsplit("/", 1)[-1] for s in watched),
        capacity_bits=capacity_bits | int(bits.CONTACT_PIPELINE | bits.SOLVER_NCONMAX),
        iteration_bits=int(mjw_bits.ITERATIONS | mjw_bits.LS_ITERATIONS), nconmax=nconmax, njmax=njmax,
    )  # fmt: skip
