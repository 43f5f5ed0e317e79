"""Engineered retargeting for the DeepMimic baseline: a human clip becomes a reference trajectory of the robot.

The baseline of CrossLoco's Table 1 tracks a hand-made robot reference. Design choices (documented because
they are choices, not facts about the data):

* Base: the normalised human root trajectory that CrossLoco's root tracking uses (planar path and heading,
  low-passed, scaled by robot base height / human hip height, relative to the episode's first frame); the
  base height is the human root height times the same scale, so a crouch lowers the base; roll and pitch 0.
* Feet: each robot leg is driven by one human foot (which one, and when, is the gait below). The robot foot
  sits at its nominal stance point (the default pose, under its hip) moved forward/back by the scaled
  fore-aft offset of the driving human foot from the human root (in the human's heading frame), and lifted
  by the scaled height of that human foot above its low point in the clip (its 5th percentile); the lateral
  placement stays nominal (a quadruped does not cross its legs the way human feet approach the midline).
* Gait (``gait``), a fixed pattern whatever the clip:

  - ``"tripod"`` (the default; the paper's baseline, "matching the human foot and robot foot with a fixed tripod
    gait"): a four-beat lateral-sequence walk, RL, FL, RR, FR, in which at most one leg swings at a
    time while the human walks, so three feet stay on the ground. Each human foot drives the two legs on its
    own side (left foot: RL and FL, right foot: RR and FR), and each of its swings is shared between them: a
    swing [a, b] of the human foot (a run of frames with the foot more than ``SWING_LIFT`` above its low
    point, from the last frame down before it to the first frame down after it; runs shorter than
    ``MIN_FRAMES`` are ignored and gaps shorter than that merged) is split at its midpoint m = (a + b) / 2,
    the rear leg swinging during [a, m] and the front leg during [m, b]. Each leg ``l`` reads its driving
    foot's signals at a warped time tau_l(t) (frames; linear between knots, so continuous, monotone and
    piecewise linear)::

        rear leg:  [a, m] -> [a, b]   (the whole swing at double speed), its stance [m, a'] -> [b, a']
        front leg: [b", m] -> [b", a]  (stance, waiting for the rear leg), its swing  [m, b] -> [a, b]

    (a' the next swing's start, b" the previous swing's end; before the first swing b" is the clip's first
    frame, after the last a' its last, so tau_l keeps both ends; a clip without swings has tau_l(t) = t), and
    fore_l(t) = fore_h(tau_l(t)), lift_l(t) = lift_h(tau_l(t)). Each stance is slowed to make room for the
    other leg's half of the swing; a leg swings only inside its foot's swing, so it is down whenever that foot is.
  - ``"trot"``: the human's left foot drives FL and RR, the right foot FR and RL, with tau(t) = t (the gait
    whose diagonal pairs move together, two feet in the air at once). Kept as an option; it is what the
    references of runs saved before the choice were (``VALUE_BEFORE_FIELD``).
* Joint angles: analytic inverse kinematics of each 3-DoF leg (hip abduction about x, thigh and calf about y)
  for the foot target in the trunk frame with the trunk level; targets out of reach are pulled onto the
  reachable sphere (the leg straightens), never NaN.

The leg model is the robot's, read from its URDF (:meth:`crossloco.robot.description.RobotDescription.leg_geometry`, a
:class:`~crossloco.robot.description.LegGeometry`: hip positions in the trunk frame, the thigh joint's offset along y,
thigh and calf lengths, foot radius; forward kinematics :meth:`~crossloco.robot.description.LegGeometry.foot`), so any
robot whose legs have that form has a reference; the imitation kernel takes the same numbers.
"""

from __future__ import annotations

import numpy as np

from crossloco.config import GAITS
from crossloco.core.rotations import yaw_matrix
from crossloco.motion.human import HumanClip, gaussian_smooth
from crossloco.motion.skeleton import CANONICAL

from .description import LegGeometry

__all__ = ["leg_ik", "retarget", "leg_time_warps", "swing_intervals", "time_warp", "REF_DIM", "GAITS", "DRIVERS"]

# which human foot drives each robot leg (FR, FL, RR, RL)
DRIVERS = {
    "tripod": ("right_foot", "left_foot", "right_foot", "left_foot"),  # each foot its own side's two legs
    "trot": ("right_foot", "left_foot", "left_foot", "right_foot"),  # the diagonal pairs FL+RR and FR+RL
}
REAR = (False, False, True, True)  # RR and RL take the first half of a tripod swing
SWING_LIFT = 0.02  # [human m] a foot this far above its low point is in swing (well above mocap jitter)
MIN_FRAMES = 3  # swings shorter than this are noise; gaps shorter than this between two swings are merged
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


def _foot_height(clip: HumanClip, foot: str) -> np.ndarray:
    """Height (T,) of a human foot above its low point in the clip (its 5th percentile), human metres."""
    z = clip.canonical[:, CANONICAL.index(foot), 2]
    return z - np.percentile(z, 5)


def swing_intervals(height: np.ndarray, threshold: float = SWING_LIFT,
                    min_frames: int = MIN_FRAMES) -> list[tuple[int, int]]:
    """The swings [a, b] (frame indices, a < b) of a foot of height ``height`` (T,) above its low point: runs of
    frames above ``threshold``, gaps shorter than ``min_frames`` merged, runs shorter than that dropped, each from
    the last frame down before it to the first frame down after it (clipped to the clip)."""
    up = np.asarray(height) > threshold
    edges = np.diff(np.r_[0, up.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs = [[int(s), int(e) - 1] for s, e in zip(starts, ends)]  # first and last frame up
    merged: list[list[int]] = []
    for run in runs:
        if merged and run[0] - merged[-1][1] - 1 < min_frames:
            merged[-1][1] = run[1]
        else:
            merged.append(run)
    T = len(up)
    return [(max(s - 1, 0), min(e + 1, T - 1)) for s, e in merged if e - s + 1 >= min_frames]


def time_warp(swings: list[tuple[int, int]], num_frames: int, rear: bool) -> np.ndarray:
    """The tripod gait's time warp tau (num_frames,) of a rear or front leg whose driving foot swings during
    ``swings`` (module docstring): the frame of the human foot the leg copies at each of its own frames."""
    x, y = [0.0], [0.0]
    for a, b in swings:
        m = 0.5 * (a + b)
        # rear: the swing in the first half, then a slowed stance; front: a slowed stance, then the swing
        x += [a, m] if rear else [m, b]
        y += [a, b]
    x.append(num_frames - 1.0)
    y.append(num_frames - 1.0)
    x, y = np.array(x), np.array(y)
    keep = np.r_[True, np.diff(x) > 0]  # a swing at either end of the clip repeats the end's knot
    return np.interp(np.arange(num_frames, dtype=np.float64), x[keep], y[keep])


def leg_time_warps(clip: HumanClip, gait: str = "tripod") -> np.ndarray:
    """tau (4, T): for each robot leg (FR, FL, RR, RL), the frame of its driving human foot it reads at each frame;
    the identity for the trot."""
    if gait not in GAITS:
        raise ValueError(f"unknown gait {gait!r}; one of {GAITS}")
    T = clip.num_frames
    if gait == "trot":
        return np.tile(np.arange(T, dtype=np.float64), (4, 1))
    swings = {foot: swing_intervals(_foot_height(clip, foot)) for foot in set(DRIVERS[gait])}
    return np.stack([time_warp(swings[driver], T, rear) for driver, rear in zip(DRIVERS[gait], REAR)])


def retarget(clip: HumanClip, scale: float, legs: LegGeometry, default_pose, smoothing_s: float = 0.4,
             gait: str = "tripod") -> np.ndarray:
    """The reference of one clip, (T, 37) float32: ``[q (12), qd (12), feet (4 x 3) relative to the base in its
    heading frame, base height (1)]`` at the clip's rate, for a robot of leg model ``legs`` and standing pose
    ``default_pose`` (12). ``scale`` = robot base height / human hip height; ``gait``: one of ``GAITS`` (module
    docstring)."""
    tau = leg_time_warps(clip, gait)  # raises on an unknown gait
    c = clip.canonical
    T = clip.num_frames
    frames = np.arange(T, dtype=np.float64)
    traj = clip.trajectory(smoothing_s)
    yaw_inv = yaw_matrix(-traj[:, 4])  # (T, 3, 3): world -> the smoothed human heading frame
    root = c[:, CANONICAL.index("root")]
    base_z = scale * gaussian_smooth(root[:, 2], 0.05 * clip.rate_hz)
    nominal = legs.feet(default_pose)  # (4, 3) foot centres in the trunk frame at the default pose
    stand_z = nominal[:, 2].mean()  # foot height below the base at the default pose (a negative number)
    feet = np.empty((T, 4, 3))
    for leg, driver in enumerate(DRIVERS[gait]):
        f = c[:, CANONICAL.index(driver)]
        rel = np.einsum("tab,tb->ta", yaw_inv, f - root)  # human foot from the root, heading frame
        fore = scale * (rel[:, 0] - np.median(rel[:, 0]))
        lift = scale * np.maximum(_foot_height(clip, driver), 0.0)
        # the driving foot's signals at the leg's own (warped) time; exact at integer frames (the trot's tau)
        fore, lift = np.interp(tau[leg], frames, fore), np.interp(tau[leg], frames, lift)
        feet[:, leg, 0] = nominal[leg, 0] + fore
        feet[:, leg, 1] = nominal[leg, 1]
        # the foot touches the ground (z = its radius) when the human foot does, wherever the base is
        feet[:, leg, 2] = -base_z + legs.foot_radius + lift
    feet[:, :, 2] = np.maximum(feet[:, :, 2], stand_z - 0.2)  # a very low base cannot push the feet through the floor
    q = np.stack([leg_ik(legs, feet[:, leg], leg) for leg in range(4)], 1).reshape(T, 12)
    qd = np.gradient(np.unwrap(q, axis=0), 1.0 / clip.rate_hz, axis=0) if T > 1 else np.zeros_like(q)
    feet_actual = legs.feet(q)  # after reach clamping
    return np.concatenate([q, qd, feet_actual.reshape(T, 12), base_z[:, None]], 1).astype(np.float32)
