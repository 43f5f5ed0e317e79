"""The env's Newton scene: N Aliengos replicated on a ground plane, their MuJoCo Warp solver and the index maps the
kernels need (:func:`build_scene`, used by :class:`crossloco.env.AliengoEnv`).

Joint order everywhere outside Newton (actions, ``p_r``, ``s_r``): FR, FL, RR, RL x hip, thigh, calf (the URDF's
and the Unitree SDK's); ``joint_coord`` / ``joint_dof`` map that order to each env's coordinates and DOFs, whatever
order Newton's importer gives them. Env i's bodies, shapes, coordinates and DOFs are the i-th block of each of
Newton's arrays (checked here once); the ground plane comes after every env's shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

import mujoco_warp
import newton

from .config import EnvConfig, default_asset
from .urdf import JOINT_KINDS, LEG_ORDER

JOINT_NAMES = tuple(f"{leg}_{kind}_joint" for leg in LEG_ORDER for kind in JOINT_KINDS)


@dataclass
class Scene:
    """What :func:`build_scene` returns. Per-joint arrays are (12,) in JOINT_NAMES order."""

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
    capacity_bits: int  # solver overflow bits that mean lost contacts or constraint rows
    iteration_bits: int  # solver overflow bits that mean only "stopped at the iteration limit"


def build_scene(cfg: EnvConfig, num_envs: int) -> Scene:
    """The asset (``cfg.asset`` or assets/aliengo.usda) at the standing pose with ``cfg``'s PD gains, replicated
    ``num_envs`` times ``cfg.env_spacing`` apart, a ground plane, and the solver of ``cfg.solver``; on the current
    Warp device. ``ValueError`` for an asset that is not an Aliengo with a floating trunk."""
    asset = cfg.asset or str(default_asset())
    robot = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(robot)
    robot.add_usd(
        asset,
        xform=wp.transform(wp.vec3(0.0, 0.0, cfg.spawn_height), wp.quat_identity()),
        floating=True,
        enable_self_collisions=False,
    )
    names = [label.rsplit("/", 1)[-1] for label in robot.joint_label]
    missing = [n for n in JOINT_NAMES if n not in names]
    if missing or robot.joint_type[0] != newton.JointType.FREE:
        raise ValueError(f"{asset}: not an Aliengo articulation with a floating base (missing joints {missing})")
    jid = [names.index(n) for n in JOINT_NAMES]
    joint_coord = np.array([robot.joint_q_start[k] for k in jid], dtype=np.int32)
    joint_dof = np.array([robot.joint_qd_start[k] for k in jid], dtype=np.int32)

    default_q = np.tile(np.asarray(cfg.default_pose, dtype=np.float32), len(LEG_ORDER))
    for j in range(12):
        c, d = joint_coord[j], joint_dof[j]
        robot.joint_q[c] = float(default_q[j])
        robot.joint_target_q[c] = float(default_q[j])  # targets follow the coordinate layout
        if cfg.stiffness is not None:
            robot.joint_target_ke[d] = cfg.stiffness
        if cfg.damping is not None:
            robot.joint_target_kd[d] = cfg.damping
    per_joint = lambda values: np.array([values[d] for d in joint_dof], dtype=np.float32)  # noqa: E731
    trunk = [i for i, b in enumerate(robot.body_label) if b.endswith("trunk")]
    if trunk != [0]:
        raise ValueError(f"{asset}: the first body must be the trunk, got {robot.body_label[:1]}")
    watched = np.array(
        [
            s
            for s in range(robot.shape_count)
            if any(t in robot.body_label[robot.shape_body[s]].rsplit("/", 1)[-1] for t in cfg.termination_bodies)
        ],
        dtype=np.int32,
    )

    scene = newton.ModelBuilder()
    scene.replicate(robot, num_envs, spacing=(cfg.env_spacing, cfg.env_spacing, 0.0))
    scene.add_ground_plane()
    model = scene.finalize()
    # The kernels index env i's shapes as i * shapes_per_env + k: check the layout once.
    shape_body = model.shape_body.numpy()
    local = np.arange(robot.shape_count)
    for i in (0, num_envs - 1):
        expected = np.asarray(robot.shape_body)[local] + i * robot.body_count
        if not np.array_equal(shape_body[i * robot.shape_count + local], expected):
            raise RuntimeError("unexpected shape layout after replicate()")

    s = cfg.solver
    if s.contact_timeconst > 0.0:
        solref = np.tile(np.array([s.contact_timeconst, 1.0], dtype=np.float32), (model.shape_count, 1))
        model.mujoco.solref.assign(solref)
        model.mujoco.solref_mode.fill_(1)  # SOLREF_MODE_RAW: use solref as written
    solver = newton.solvers.SolverMuJoCo(
        model, solver=s.solver, iterations=s.iterations, ls_iterations=s.ls_iterations, nconmax=s.nconmax,
        njmax=s.njmax, cone=s.cone,
    )  # fmt: skip
    bits = newton.solvers.SolverMuJoCo.OverflowBits
    mjw_bits = mujoco_warp.OverflowType
    capacity_bits = int(mjw_bits.NEFC | mjw_bits.NJMAX_NNZ | mjw_bits.BROADPHASE | mjw_bits.NARROWPHASE | mjw_bits.NVMAX)
    kinds = {solver.ObservableKind.OVERFLOW, solver.ObservableKind.QFRC_ACTUATOR}
    return Scene(
        model=model, solver=solver, observables=solver.observables(kinds), joint_coord=joint_coord,
        joint_dof=joint_dof, coords_per_env=robot.joint_coord_count, dofs_per_env=robot.joint_dof_count,
        shapes_per_env=robot.shape_count, bodies_per_env=robot.body_count, default_q=default_q,
        joint_lower=per_joint(robot.joint_limit_lower), joint_upper=per_joint(robot.joint_limit_upper),
        effort_limit=per_joint(robot.joint_effort_limit), kp=per_joint(robot.joint_target_ke),
        kd=per_joint(robot.joint_target_kd), trunk_mass=float(robot.body_mass[0]),
        trunk_com=np.array(robot.body_com[0], dtype=np.float32),
        trunk_inertia=np.array(robot.body_inertia[0], dtype=np.float32).reshape(3, 3), watched=watched,
        capacity_bits=capacity_bits | int(bits.CONTACT_PIPELINE | bits.SOLVER_NCONMAX),
        iteration_bits=int(mjw_bits.ITERATIONS | mjw_bits.LS_ITERATIONS),
    )  # fmt: skip
