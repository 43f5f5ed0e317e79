"""Engineered retargeting for the DeepMimic baseline: a human clip becomes a reference trajectory of the Aliengo.

The baseline of CrossLoco's Table 1 tracks a hand-made robot reference. Design choices (documented because
they are choices, not facts about the data):

* Base: the normalised human root trajectory that CrossLoco's root tracking uses (planar path and heading,
  low-passed, scaled by robot base height / human hip height, relative to the episode's first frame); the
  base height is the human root height times the same scale, so a crouch lowers the base; roll and pitch 0.
* Feet, a fixed diagonal gait: the human's left foot drives FL and RR, the right foot FR and RL (a trot,
  the gait whose diagonal pairs move together). Each robot foot sits at its nominal stance point (the
  default pose, under its hip) moved forward/back by the scaled fore-aft offset of the driving human
  foot from the human root (in the human's heading frame), and lifted by the scaled height of that human
  foot above its lowest height in the clip; the lateral placement stays nominal (a quadruped does not
  cross its legs the way human feet approach the midline).
* Joint angles: analytic inverse kinematics of each 3-DoF leg (hip abduction about x, thigh and calf about y)
  for the foot target in the trunk frame with the trunk level; targets out of reach are pulled onto the
  reachable sphere (the leg straightens), never NaN.

Leg geometry from the official URDF (``shared/assets/aliengo``, numbers in kernels/constants.py): hips at
(±0.2407, ±0.051, 0) in the trunk frame, thigh joint offset ±0.0868 along y from the hip, thigh and calf
0.25 m each, foot sphere r 0.0265.
"""

from __future__ import annotations

import numpy as np

from .human import HumanClip, gaussian_smooth
from .kernels.constants import FOOT_RADIUS, HIP_X, HIP_Y, L_CALF, L_THIGH, THIGH_Y
from .rotations import yaw_matrix
from .skeleton import CANONICAL
from .urdf import LEG_ORDER

__all__ = ["LEG_ORDER", "HIP_POS", "THIGH_OFFSET", "L_THIGH", "L_CALF", "FOOT_RADIUS", "leg_fk", "leg_ik",
           "nominal_feet", "retarget", "REF_DIM"]

# per leg (FR, FL, RR, RL) from the mirrored geometry that the imitation kernel uses too (kernels/constants.py)
HIP_POS = np.array([[HIP_X, -HIP_Y, 0.0], [HIP_X, HIP_Y, 0.0], [-HIP_X, -HIP_Y, 0.0], [-HIP_X, HIP_Y, 0.0]])
THIGH_OFFSET = np.array([-THIGH_Y, THIGH_Y, -THIGH_Y, THIGH_Y])  # along y, from the hip joint to the thigh joint
# which human foot drives each robot leg (FR, FL, RR, RL): the diagonal pairs FL+RR and FR+RL
DRIVER = ("right_foot", "left_foot", "left_foot", "right_foot")
REF_DIM = 12 + 12 + 12 + 1  # q (12), qd (12), feet in the base's heading frame (4 x 3), base height (1)


def leg_fk(q: np.ndarray, leg: int) -> np.ndarray:
    """Foot centre (..., 3) in the trunk frame for joint angles ``q`` (..., 3) = (hip, thigh, calf) of ``leg``."""
    q = np.asarray(q, dtype=np.float64)
    h, t, c = q[..., 0], q[..., 1], q[..., 2]
    # in the thigh frame: the foot hangs L below each joint, rotated about y (Unitree convention)
    x = -L_THIGH * np.sin(t) - L_CALF * np.sin(t + c)
    z = -L_THIGH * np.cos(t) - L_CALF * np.cos(t + c)
    y = THIGH_OFFSET[leg] * np.ones_like(x)
    # the hip rotates (y, z) about x
    ch, sh = np.cos(h), np.sin(h)
    return HIP_POS[leg] + np.stack([x, ch * y - sh * z, sh * y + ch * z], -1)


def leg_ik(foot: np.ndarray, leg: int) -> np.ndarray:
    """Joint angles (..., 3) that put the foot of ``leg`` at ``foot`` (..., 3) in the trunk frame (knee backwards,
    calf < 0); unreachable targets are moved onto the reachable set along the hip-to-foot line."""
    d = np.asarray(foot, dtype=np.float64) - HIP_POS[leg]
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    l1 = THIGH_OFFSET[leg]
    r2 = np.maximum(y * y + z * z, l1 * l1 + 1e-9)
    zl = -np.sqrt(r2 - l1 * l1)  # the foot's height in the leg plane (below the hip)
    hip = np.arctan2(z, y) - np.arctan2(zl, l1)
    D = np.sqrt(x * x + zl * zl)
    D = np.clip(D, 1e-3, L_THIGH + L_CALF - 1e-6)
    cos_c = np.clip((D * D - L_THIGH**2 - L_CALF**2) / (2 * L_THIGH * L_CALF), -1.0, 1.0)
    calf = -np.arccos(cos_c)
    # thigh: the direction to the foot, minus the angle the bent knee adds
    thigh = np.arctan2(-x, -zl) - np.arctan2(L_CALF * np.sin(calf), L_THIGH + L_CALF * np.cos(calf))
    return np.stack([(hip + np.pi) % (2 * np.pi) - np.pi, thigh, calf], -1)


def nominal_feet(default_pose=(0.0, 0.6, -1.25)) -> np.ndarray:
    """(4, 3) foot centres in the trunk frame at the default pose."""
    return np.stack([leg_fk(np.array(default_pose), k) for k in range(4)])


def retarget(clip: HumanClip, scale: float, base_height: float = 0.42, default_pose=(0.0, 0.6, -1.25),
             smoothing_s: float = 0.4) -> np.ndarray:
    """The reference of one clip, (T, 37) float32: ``[q (12), qd (12), feet (4 x 3) relative to the base in its
    heading frame, base height (1)]`` at the clip's rate. ``scale`` = robot base height / human hip height."""
    c = clip.canonical
    T = clip.num_frames
    traj = clip.trajectory(smoothing_s)
    yaw_inv = yaw_matrix(-traj[:, 4])  # (T, 3, 3): world -> the smoothed human heading frame
    root = c[:, CANONICAL.index("root")]
    base_z = scale * gaussian_smooth(root[:, 2], 0.05 * clip.rate_hz)
    nominal = nominal_feet(default_pose)
    stand_z = nominal[:, 2].mean()  # foot height below the base at the default pose (a negative number)
    feet = np.empty((T, 4, 3))
    for leg, driver in enumerate(DRIVER):
        f = c[:, CANONICAL.index(driver)]
        rel = np.einsum("tab,tb->ta", yaw_inv, f - root)  # human foot from the root, heading frame
        fore = scale * (rel[:, 0] - np.median(rel[:, 0]))
        lift = scale * np.maximum(f[:, 2] - np.percentile(f[:, 2], 5), 0.0)
        feet[:, leg, 0] = nominal[leg, 0] + fore
        feet[:, leg, 1] = nominal[leg, 1]
        # the foot touches the ground (z = FOOT_RADIUS) when the human foot does, wherever the base is
        feet[:, leg, 2] = -base_z + FOOT_RADIUS + lift
    feet[:, :, 2] = np.maximum(feet[:, :, 2], stand_z - 0.2)  # a very low base cannot push the feet through the floor
    q = np.stack([leg_ik(feet[:, leg], leg) for leg in range(4)], 1).reshape(T, 12)
    qd = np.gradient(np.unwrap(q, axis=0), 1.0 / clip.rate_hz, axis=0) if T > 1 else np.zeros_like(q)
    feet_actual = np.stack([leg_fk(q[:, 3 * k : 3 * k + 3], k) for k in range(4)], 1)  # after reach clamping
    return np.concatenate([q, qd, feet_actual.reshape(T, 12), base_z[:, None]], 1).astype(np.float32)
