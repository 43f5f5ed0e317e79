"""The DeepMimic baseline's tracking reward as a Warp kernel (weights and scales: crossloco.config.ImitationConfig).

Per env, against the retargeted reference row ``ref`` (37) = [q (12), qd (12), feet (4 x 3) relative to the
base, base height (1)] of the step's end (crossloco/robot/retarget.py):

    r_pose = exp(-k_p sum_j (q_j - q^_j)^2)                    q, qd from s_r[5:17], s_r[23:35]
    r_vel  = exp(-k_v sum_j (qd_j - qd^_j)^2)
    r_ee   = exp(-k_e sum_feet |p_f - p^_f|^2)                 p_f: leg FK of q, trunk frame
    r_rp   = exp(-k_rp (|xy - xy^|^2 + (z - z^)^2) - k_rr (dheading^2 + tilt^2))
    r_rv   = exp(-k_rv |v_xy - v^_xy|^2)
    r_imit = w_p r_pose + w_v r_vel + w_e r_ee + w_rp r_rp + w_rv r_rv

The planar root target is the env's s̄_root (``root_ref``), so both methods chase the same path. A non-finite
result is written as 0 and flagged (the env detects and resets the non-finite state itself). The leg model is the
robot's (crossloco.robot.description.LegGeometry, from its URDF), the one the retargeting uses: hip positions in the
trunk frame, the thigh joint's offset along y from the hip, thigh and calf lengths.
"""

import warp as wp

from .common import wrap_angle


@wp.func
def foot_in_trunk(hip: wp.vec3, thigh_offset: float, thigh_length: float, calf_length: float, h: float, t: float,
                  c: float) -> wp.vec3:
    """Foot centre of one leg in the trunk frame for its hip, thigh and calf angles: LegGeometry.foot."""
    x = -thigh_length * wp.sin(t) - calf_length * wp.sin(t + c)
    z = -thigh_length * wp.cos(t) - calf_length * wp.cos(t + c)
    y = thigh_offset
    return wp.vec3(hip[0] + x, hip[1] + wp.cos(h) * y - wp.sin(h) * z, hip[2] + wp.sin(h) * y + wp.cos(h) * z)


@wp.kernel
def imitation_reward(
    s_r: wp.array2d(dtype=float),
    root: wp.array2d(dtype=float),
    root_ref: wp.array2d(dtype=float),
    ref: wp.array2d(dtype=float),
    weights: wp.array(dtype=float),
    scales: wp.array(dtype=float),
    hip_pos: wp.array(dtype=wp.vec3),
    thigh_offset: wp.array(dtype=float),
    thigh_length: float,
    calf_length: float,
    r_imit: wp.array(dtype=float),
    terms: wp.array2d(dtype=float),
    nonfinite: wp.array(dtype=wp.int32),
):
    """``weights`` (5) = pose, velocity, end-effector, root pose, root velocity; ``scales`` (6) = k_p, k_v, k_e,
    k_root_position, k_root_rotation, k_root_velocity; ``hip_pos`` (4), ``thigh_offset`` (4), ``thigh_length``,
    ``calf_length``: the leg model, legs FR, FL, RR, RL. Launch dim N."""
    i = wp.tid()
    e_q = float(0.0)
    e_qd = float(0.0)
    for j in range(12):
        dq = s_r[i, 5 + j] - ref[i, j]
        dqd = s_r[i, 23 + j] - ref[i, 12 + j]
        e_q += dq * dq
        e_qd += dqd * dqd
    e_ee = float(0.0)
    for leg in range(4):
        p = foot_in_trunk(hip_pos[leg], thigh_offset[leg], thigh_length, calf_length, s_r[i, 5 + 3 * leg],
                          s_r[i, 6 + 3 * leg], s_r[i, 7 + 3 * leg])
        d = p - wp.vec3(ref[i, 24 + 3 * leg], ref[i, 25 + 3 * leg], ref[i, 26 + 3 * leg])
        e_ee += wp.dot(d, d)
    dx = root[i, 0] - root_ref[i, 0]
    dy = root[i, 1] - root_ref[i, 1]
    dz = s_r[i, 0] - ref[i, 36]
    dpsi = wrap_angle(root[i, 4] - root_ref[i, 4])
    # tilt: the heading-free root quaternion's vector part (xyzw at s_r[1:5]) is sin(angle / 2) * axis
    tilt2 = 4.0 * (s_r[i, 1] * s_r[i, 1] + s_r[i, 2] * s_r[i, 2] + s_r[i, 3] * s_r[i, 3])
    dvx = root[i, 2] - root_ref[i, 2]
    dvy = root[i, 3] - root_ref[i, 3]
    t0 = wp.exp(-scales[0] * e_q)
    t1 = wp.exp(-scales[1] * e_qd)
    t2 = wp.exp(-scales[2] * e_ee)
    t3 = wp.exp(-scales[3] * (dx * dx + dy * dy + dz * dz) - scales[4] * (dpsi * dpsi + tilt2))
    t4 = wp.exp(-scales[5] * (dvx * dvx + dvy * dvy))
    total = weights[0] * t0 + weights[1] * t1 + weights[2] * t2 + weights[3] * t3 + weights[4] * t4
    terms[i, 0] = t0
    terms[i, 1] = t1
    terms[i, 2] = t2
    terms[i, 3] = t3
    terms[i, 4] = t4
    if wp.isfinite(total):
        r_imit[i] = total
    else:
        r_imit[i] = 0.0
        nonfinite[i] = 1
