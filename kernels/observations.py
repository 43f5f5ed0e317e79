"""Warp kernels that turn Newton's generalised coordinates into the paper's robot vectors.

Per env the free-joint root comes first in Newton's arrays: ``joint_q`` = [p (3), q (4, xyzw), joints (12)]
(19 values), ``joint_qd`` = [v_com (3), omega (3), joint rates (12)] (18 values, both world frame;
Newton's convention is the velocity of the body's centre of mass). Joint columns are gathered through
``joint_coord`` / ``joint_dof`` so the outputs are in the robot description's order FR, FL, RR, RL x hip, thigh,
calf whatever order the importer chose.

Outputs (CrossLoco, Sec. 4.3 "Model Representation"):

* ``p_r`` (17) robot pose: root height (1), root orientation with the heading removed (4, xyzw, w >= 0),
  joint angles (12).
* ``s_r`` (47) robot state: ``p_r`` (17), root linear velocity (3) and angular velocity (3) in the heading
  frame, joint velocities (12), previous action (12).
* ``root`` (5) planar root state for root tracking: x, y relative to the env origin, vx, vy (world
  frame), heading psi (yaw, rad).
* ``e_root`` (3), optional (``EnvConfig.observe_root_error``; not in the paper): where s̄_root is from the
  robot, in the robot's heading frame, and the heading still to turn: what the policy would need to correct a
  drift from the reference, which s_r and x_h do not carry.
"""

import warp as wp

from .common import NUM_JOINTS, wrap_angle

ROOT_DIM = 5
ROOT_ERROR_DIM = 3


@wp.func
def heading_of(q: wp.quat) -> float:
    """Yaw of a rotation: the angle of its x axis projected on the ground plane."""
    fwd = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(fwd[1], fwd[0])


@wp.func
def heading_quat(psi: float) -> wp.quat:
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), psi)


@wp.kernel
def robot_observations(
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    coords_per_env: int,
    dofs_per_env: int,
    joint_coord: wp.array(dtype=int),
    joint_dof: wp.array(dtype=int),
    root_com: wp.vec3,
    env_origin: wp.array(dtype=wp.vec3),
    prev_action: wp.array2d(dtype=float),
    s_r: wp.array2d(dtype=float),
    root: wp.array2d(dtype=float),
):
    """Assemble ``s_r`` (N, 47) and ``root`` (N, 5) for every env (launch dim N); ``p_r`` is ``s_r[:, :17]``."""
    i = wp.tid()
    c0 = i * coords_per_env
    d0 = i * dofs_per_env
    pos = wp.vec3(joint_q[c0 + 0], joint_q[c0 + 1], joint_q[c0 + 2])
    rot = wp.normalize(wp.quat(joint_q[c0 + 3], joint_q[c0 + 4], joint_q[c0 + 5], joint_q[c0 + 6]))
    psi = heading_of(rot)
    yaw_inv = wp.quat_inverse(heading_quat(psi))
    local = yaw_inv * rot
    if local[3] < 0.0:  # q and -q are the same rotation: keep one sign so the mappers see a continuous input
        local = wp.quat(-local[0], -local[1], -local[2], -local[3])

    omega = wp.vec3(joint_qd[d0 + 3], joint_qd[d0 + 4], joint_qd[d0 + 5])
    # Newton reports the COM's velocity; the root tracked and observed is the trunk origin.
    v_origin = wp.vec3(joint_qd[d0 + 0], joint_qd[d0 + 1], joint_qd[d0 + 2]) - wp.cross(omega, wp.quat_rotate(rot, root_com))
    v_h = wp.quat_rotate(yaw_inv, v_origin)
    w_h = wp.quat_rotate(yaw_inv, omega)

    s_r[i, 0] = pos[2]
    for k in range(4):
        s_r[i, 1 + k] = local[k]
    for j in range(NUM_JOINTS):
        s_r[i, 5 + j] = joint_q[c0 + joint_coord[j]]
        s_r[i, 23 + j] = joint_qd[d0 + joint_dof[j]]
        s_r[i, 35 + j] = prev_action[i, j]
    for k in range(3):
        s_r[i, 17 + k] = v_h[k]
        s_r[i, 20 + k] = w_h[k]

    o = env_origin[i]
    root[i, 0] = pos[0] - o[0]
    root[i, 1] = pos[1] - o[1]
    root[i, 2] = v_origin[0]
    root[i, 3] = v_origin[1]
    root[i, 4] = psi


@wp.kernel
def joint_targets(
    actions: wp.array2d(dtype=float),
    default_q: wp.array(dtype=float),
    action_scale: float,
    action_clip: float,
    coords_per_env: int,
    joint_coord: wp.array(dtype=int),
    clipped_actions: wp.array2d(dtype=float),
    target_q: wp.array(dtype=float),
    bad_action: wp.array(dtype=wp.int32),
):
    """PD position targets: target = q_default + action_scale * clip(a) (launch dim (N, 12)).

    A non-finite action is replaced by 0 (the default pose) so it never reaches the solver, and the
    env is flagged in ``bad_action`` (zeroed by the caller before the launch) so it can be counted.
    """
    i, j = wp.tid()
    a = actions[i, j]
    if not wp.isfinite(a):
        a = 0.0
        wp.atomic_max(bad_action, i, 1)
    a = wp.clamp(a, -action_clip, action_clip)
    clipped_actions[i, j] = a
    target_q[i * coords_per_env + joint_coord[j]] = default_q[j] + action_scale * a  # coordinate layout, like joint_q


@wp.kernel
def gather_joint_dofs(
    dof_values: wp.array(dtype=float),
    dofs_per_env: int,
    joint_dof: wp.array(dtype=int),
    out: wp.array2d(dtype=float),
):
    """Pick the 12 joint entries of a per-DOF array (e.g. actuator torques) in URDF order (dim (N, 12))."""
    i, j = wp.tid()
    out[i, j] = dof_values[i * dofs_per_env + joint_dof[j]]


@wp.kernel
def root_error(root: wp.array2d(dtype=float), root_ref: wp.array2d(dtype=float), e_root: wp.array2d(dtype=float)):
    """``e_root`` (N, 3) = [R(-psi) (p_ref - p) (2), wrap(psi_ref - psi)] from ``root`` and s̄_root (N, 5),
    columns [x, y, vx, vy, heading] (launch dim N)."""
    i = wp.tid()
    dx = root_ref[i, 0] - root[i, 0]
    dy = root_ref[i, 1] - root[i, 1]
    c = wp.cos(root[i, 4])
    s = wp.sin(root[i, 4])
    e_root[i, 0] = c * dx + s * dy
    e_root[i, 1] = -s * dx + c * dy
    e_root[i, 2] = wrap_angle(root_ref[i, 4] - root[i, 4])
