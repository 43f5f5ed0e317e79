"""A robot in C MuJoCo (the ``mujoco`` package, CPU): the MJCF model stepped with PD targets, and what training
observes of it computed in NumPy from MuJoCo's ``qpos`` / ``qvel``.

Conventions: MuJoCo's free joint ``qpos[3:7]`` is the base quaternion (w, x, y, z), ``qvel[0:3]`` the velocity of
the body *origin* in the world frame and ``qvel[3:6]`` the angular velocity in the *body* frame; Newton's
``joint_qd`` holds the velocity of the body's *centre of mass* and the angular velocity, both in the world frame
(quaternions x, y, z, w). :func:`robot_state` is the NumPy twin of ``kernels/observations.robot_observations``,
:func:`root_error` of ``kernels/observations.root_error``; the tests check the two agree on one state converted from
Newton's to MuJoCo's conventions.
"""

from __future__ import annotations

import math

import numpy as np

from crossloco.core.rotations import heading_of_matrix, matrix_to_quat, quat_to_matrix, wrap_angle, yaw_matrix

__all__ = ["SOLVERS", "robot_state", "root_error", "root_reward", "lowest_point_z",
           "MujocoRobot", "FALL_CONTACT", "FALL_LOW_BASE", "FALL_NONFINITE"]

SOLVERS = ("newton", "cg")
FALL_CONTACT, FALL_LOW_BASE, FALL_NONFINITE = 1, 2, 4  # the env's TERM_CONTACT, TERM_LOW_BASE, TERM_NONFINITE


def robot_state(qpos: np.ndarray, qvel: np.ndarray, prev_action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``s_r`` (47) and ``root`` (5) of one robot from its MuJoCo state, the layout of
    ``kernels/observations.robot_observations``.

    ``qpos`` (19) = [base position (3), base quaternion (w, x, y, z) (4), joint angles (12)], ``qvel`` (18) =
    [base origin velocity, world frame (3), angular velocity, body frame (3), joint rates (12)], joints in
    the robot's joint order (``QuadrupedEnv.joint_names``); ``prev_action`` (12) the last clipped action. ``root`` is relative
    to the world origin (where the robot spawns)."""
    qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
    w, x, y, z = qpos[3:7] / np.linalg.norm(qpos[3:7])
    R = quat_to_matrix(np.array([x, y, z, w]))
    psi = float(heading_of_matrix(R))
    yaw_inv = yaw_matrix(-psi)
    local = matrix_to_quat(yaw_inv @ R)  # xyzw, w >= 0: the heading-free orientation
    v_origin = qvel[0:3]
    omega = R @ qvel[3:6]
    s_r = np.concatenate([qpos[2:3], local, qpos[7:19], yaw_inv @ v_origin, yaw_inv @ omega, qvel[6:18],
                          np.asarray(prev_action, dtype=np.float64)])
    root = np.array([qpos[0], qpos[1], v_origin[0], v_origin[1], psi])
    return s_r, root


def root_error(root: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``e_root`` (3) = [R(-psi) (p_ref - p) (2), wrap(psi_ref - psi)] of ``root`` and s̄_root (5 each), as
    ``kernels/observations.root_error``."""
    dx, dy = ref[0] - root[0], ref[1] - root[1]
    c, s = math.cos(root[4]), math.sin(root[4])
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(ref[4] - root[4]))])


def root_reward(root: np.ndarray, ref: np.ndarray) -> float:
    """r_root = exp(-||root - s̄_root||), the heading difference wrapped (``kernels/rewards.root_tracking_term``)."""
    d = np.asarray(root, dtype=np.float64) - ref
    d[4] = wrap_angle(d[4])
    return float(np.exp(-np.linalg.norm(d)))


def lowest_point_z(geom_type: int, size: np.ndarray, pos: np.ndarray, R: np.ndarray) -> float:
    """World z of the lowest point of a MuJoCo primitive (box half sizes, sphere radius, cylinder / capsule
    radius and half length along local z) at ``pos`` with rotation ``R`` (``kernels/terminations.lowest_point_z``)."""
    import mujoco

    g = mujoco.mjtGeom
    if geom_type == g.mjGEOM_BOX:
        return float(pos[2] - np.abs(R[2]) @ size[:3])
    if geom_type == g.mjGEOM_SPHERE:
        return float(pos[2] - size[0])
    az = abs(R[2, 2])  # cosine between the shape axis and world z
    if geom_type == g.mjGEOM_CAPSULE:
        return float(pos[2] - (az * size[1] + size[0]))
    if geom_type == g.mjGEOM_CYLINDER:
        return float(pos[2] - (az * size[1] + size[0] * math.sqrt(max(1.0 - az * az, 0.0))))
    return float(pos[2])


class MujocoRobot:
    """The robot of an MJCF in C MuJoCo: reset to the ``spawn`` keyframe, PD targets, policy steps, state.

    ``termination_bodies``: substrings of the body names whose colliders end an episode on ground contact (the
    env's, :attr:`crossloco.robot.embodiment.EnvRobot.termination_bodies`); ``min_base_height``: a base lower than this
    ends one too (the env's, :attr:`~crossloco.robot.embodiment.EnvRobot.min_base_height`; 0: never); ``solver``: one of
    :data:`SOLVERS`; ``iterations`` /
    ``ls_iterations``: None keeps the MJCF's (MuJoCo's defaults unless it sets them)."""

    def __init__(self, xml: str, joint_names, physics_dt: float = 0.002, solver: str = "newton",
                 termination_bodies=(), min_base_height: float = 0.0,
                 iterations: int | None = None, ls_iterations: int | None = None):
        import mujoco

        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, not {solver!r}")
        if not physics_dt > 0:
            raise ValueError(f"physics dt must be > 0, not {physics_dt}")
        self.mj = mujoco
        self.model = m = mujoco.MjModel.from_xml_string(xml)
        m.opt.timestep = physics_dt
        m.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON if solver == "newton" else mujoco.mjtSolver.mjSOL_CG
        if iterations is not None:
            m.opt.iterations = iterations
        if ls_iterations is not None:
            m.opt.ls_iterations = ls_iterations
        self.data = mujoco.MjData(m)
        if m.njnt < 1 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or m.jnt_qposadr[0] != 0:
            raise ValueError("the MJCF's first joint must be the base's free joint")
        jid = [self._id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
        self.q_adr, self.v_adr = m.jnt_qposadr[jid], m.jnt_dofadr[jid]
        self.act = np.array([self._actuator_of(j) for j in jid])
        self.lower, self.upper = m.jnt_range[jid, 0].copy(), m.jnt_range[jid, 1].copy()
        self.key = self._id(mujoco.mjtObj.mjOBJ_KEY, "spawn")
        body = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)) or "" for b in m.geom_bodyid]
        self.watched = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] != 0
                                 and any(t in body[g] for t in termination_bodies)], dtype=int)
        self.min_base_height = min_base_height
        self.reset()

    def _id(self, kind, name: str) -> int:
        i = self.mj.mj_name2id(self.model, kind, name)
        if i < 0:
            raise ValueError(f"the MJCF has no {kind.name[6:].lower()} named {name!r}")
        return i

    def _actuator_of(self, joint: int) -> int:
        m = self.model
        hits = [a for a in range(m.nu) if m.actuator_trntype[a] == self.mj.mjtTrn.mjTRN_JOINT
                and m.actuator_trnid[a, 0] == joint]
        if len(hits) != 1:
            name = self.mj.mj_id2name(m, self.mj.mjtObj.mjOBJ_JOINT, joint)
            raise ValueError(f"joint {name} has {len(hits)} actuators, not 1")
        return hits[0]

    def reset(self) -> None:
        """The spawn state: base at the keyframe's height, joints at the default pose, at rest, ctrl = pose."""
        self.mj.mj_resetDataKeyframe(self.model, self.data, self.key)
        self.mj.mj_forward(self.model, self.data)

    def step(self, targets: np.ndarray, substeps: int) -> None:
        """Hold PD position ``targets`` (12, JOINT order) for ``substeps`` physics steps."""
        self.data.ctrl[self.act] = targets
        for _ in range(substeps):
            self.mj.mj_step(self.model, self.data)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """``qpos`` (19), ``qvel`` (18) in the layout of :func:`robot_state`."""
        d = self.data
        return np.concatenate([d.qpos[:7], d.qpos[self.q_adr]]), np.concatenate([d.qvel[:6], d.qvel[self.v_adr]])

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put the robot in the state ``qpos`` (19), ``qvel`` (18) (the layout of :func:`robot_state`)."""
        d = self.data
        d.qpos[:7], d.qpos[self.q_adr] = qpos[:7], qpos[7:]
        d.qvel[:6], d.qvel[self.v_adr] = qvel[:6], qvel[6:]
        self.mj.mj_forward(self.model, d)

    def observe(self, prev_action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return robot_state(*self.state(), prev_action)

    def torques(self) -> np.ndarray:
        """Joint torques the actuators applied in the last physics step (12, N m), after force clipping."""
        return self.data.qfrc_actuator[self.v_adr].copy()

    def falls(self) -> int:
        """Fall bits of the current state: ground contact of a watched collider, low base, non-finite state."""
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return FALL_NONFINITE
        bits = FALL_LOW_BASE if d.qpos[2] < self.min_base_height else 0
        m = self.model
        for g in self.watched:
            if lowest_point_z(m.geom_type[g], m.geom_size[g], d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)) < 0.0:
                return bits | FALL_CONTACT
        return bits
