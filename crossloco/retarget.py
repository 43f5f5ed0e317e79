"""Engineered retargeting for the DeepMimic baseline: a human clip becomes a reference trajectory of the robot.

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

The leg model is the robot's, read from its URDF (:meth:`crossloco.robot.RobotDescription.leg_geometry`, a
:class:`~crossloco.robot.LegGeometry`: hip positions in the trunk frame, the thigh joint's offset along y, thigh
and calf lengths, foot radius; forward kinematics :meth:`~crossloco.robot.LegGeometry.foot`), so any robot
whose legs have that form has a reference; the imitation kernel takes the same numbers.
"""

from __future__ import annotations

import numpy as np

from .human import HumanClip, gaussian_smooth
from .robot import LegGeometry
from .rotations import yaw_matrix
from .skeleton import CANONICAL

__all__ = ["leg_ik", "retarget", "REF_DIM", "DRIVER"]

# which human foot drives each robot leg (FR, FL, RR, RL): the diagonal pairs FL+RR and FR+RL
DRIVER = ("right_foot", "left_foot", "left_foot", "right_foot")
REF_DIM = 12 + 12 + 12 + 1  # q (12), qd (12), feet in the base's heading frame (4 x 3), base height (1)


def leg_ik(legs: LegGeometry, foot: np.ndarray, leg: int) -> np.ndarray:
    """Joint angles (..., 3) that put the foot of ``leg`` at ``foot`` (..., 3) in the trunk frame (knee backwards,
    calf < 0); unreachable targets are moved onto the reachable set along the hip-to-foot line."""
    L_THIGH, L_CALF = legs.thigh_length, legs.calf_length
    d = np.asarray(foot, dtype=np.float64) - legs.hip_pos[leg]
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    l1 = legs.thigh_offset[leg]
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


def retarget(clip: HumanClip, scale: float, legs: LegGeometry, default_pose, smoothing_s: float = 0.4) -> np.ndarray:
    """The reference of one clip, (T, 37) float32: ``[q (12), qd (12), feet (4 x 3) relative to the base in its
    heading frame, base height (1)]`` at the clip's rate, for a robot of leg model ``legs`` and standing pose
    ``default_pose`` (12). ``scale`` = robot base height / human hip height."""
    c = clip.canonical
    T = clip.num_frames
    traj = clip.trajectory(smoothing_s)
    yaw_inv = yaw_matrix(-traj[:, 4])  # (T, 3, 3): world -> the smoothed human heading frame
    root = c[:, CANONICAL.index("root")]
    base_z = scale * gaussian_smooth(root[:, 2], 0.05 * clip.rate_hz)
    nominal = legs.feet(default_pose)  # (4, 3) foot centres in the trunk frame at the default pose
    stand_z = nominal[:, 2].mean()  # foot height below the base at the default pose (a negative number)
    feet = np.empty((T, 4, 3))
    for leg, driver in enumerate(DRIVER):
        f = c[:, CANONICAL.index(driver)]
        rel = np.einsum("tab,tb->ta", yaw_inv, f - root)  # human foot from the root, heading frame
        fore = scale * (rel[:, 0] - np.median(rel[:, 0]))
        lift = scale * np.maximum(f[:, 2] - np.percentile(f[:, 2], 5), 0.0)
        feet[:, leg, 0] = nominal[leg, 0] + fore
        feet[:, leg, 1] = nominal[leg, 1]
        # the foot touches the ground (z = its radius) when the human foot does, wherever the base is
        feet[:, leg, 2] = -base_z + legs.foot_radius + lift
    feet[:, :, 2] = np.maximum(feet[:, :, 2], stand_z - 0.2)  # a very low base cannot push the feet through the floor
    q = np.stack([leg_ik(legs, feet[:, leg], leg) for leg in range(4)], 1).reshape(T, 12)
    qd = np.gradient(np.unwrap(q, axis=0), 1.0 / clip.rate_hz, axis=0) if T > 1 else np.zeros_like(q)
    feet_actual = legs.feet(q)  # after reach clamping
    return np.concatenate([q, qd, feet_actual.reshape(T, 12), base_z[:, None]], 1).astype(np.float32)
