"""A human clip prepared for the policy: canonical joints at the 50 Hz policy rate and the paper's vectors.

Pipeline (all NumPy, once per clip)::

    BVH --bvh.load_bvh--> local channels --forward_kinematics--> world joints (file units, file axes)
        --skeleton map--> Z-up metres, static reference frame dropped
        --resample--> 50 Hz (positions linear, rotations slerp)
        --> p_h (T, 23), velocities, the frame table (T, 47) and the root trajectory (T, 5)

Conventions (CrossLoco Sec. 4.3 "Model Representation"):

* Root frame: the pelvis frame built from joint positions, so it means the same on every skeleton
  (raw root rotations differ per rig: LaFAN1's zero pose is not a T-pose). y points from the right hip
  to the left hip, x = y x (spine - root) points forward, z = x x y up. Heading psi is the yaw of x.
* ``p_h`` (23) = root height (1) + root orientation with the heading removed (4, xyzw, w >= 0)
  + left/right hand, left/right elbow, left/right foot relative to the root in the root's heading
  frame (6 x 3).
* One frame-table row (47) = ``p_h`` (23) + root linear velocity (3) + root angular velocity (3)
  + the 6 keypoint velocities (18), velocities in the world frame; ``x_h`` rotates them into the
  current heading frame (see :func:`human_feature`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossloco.core.rotations import heading_of_matrix, matrix_to_quat, quat_slerp, rotation_log, wrap_angle, yaw_matrix

from .bvh import Motion, load_bvh
from .kinematics import forward_kinematics, to_z_up_metres
from .skeleton import CANONICAL, SkeletonMap, resolve

__all__ = ["HumanClip", "load_clip", "clip_from_motion", "resample", "P_H_DIM", "FRAME_DIM", "KEYPOINTS", "human_feature", "reference_root"]

P_H_DIM = 23
FRAME_DIM = 47  # one future frame of x_h
KEYPOINTS = ("left_hand", "right_hand", "left_elbow", "right_elbow", "left_foot", "right_foot")
_J = {name: k for k, name in enumerate(CANONICAL)}
_KP = np.array([_J[k] for k in KEYPOINTS])


@dataclass
class HumanClip:
    """One clip at ``rate_hz``: ``T`` frames, ``J`` joints of the source skeleton, Z-up metres."""

    name: str
    source: str
    skeleton: str  # the skeleton map's name
    rate_hz: float
    source_fps: float
    names: list[str]  # source joint names
    parents: np.ndarray  # (J,)
    positions: np.ndarray  # (T, J, 3) world joint positions (for previews and export)
    rotations: np.ndarray  # (T, J, 4) world joint rotations, xyzw
    canonical: np.ndarray  # (T, 15, 3) the canonical joints, in CANONICAL order
    canonical_index: np.ndarray | None = None  # (15,) which source joint each canonical joint is

    def __post_init__(self):
        c = self.canonical
        self.root_pos = c[:, _J["root"]]  # (T, 3)
        self.root_rot = pelvis_frame(c)  # (T, 3, 3)
        self.heading = heading_of_matrix(self.root_rot)  # (T,)
        self.p_h = human_pose(c, self.root_rot)  # (T, 23)
        dt = 1.0 / self.rate_hz
        self.root_vel = _derivative(self.root_pos, dt)  # (T, 3) world
        self.root_angvel = angular_velocity(self.root_rot, dt)  # (T, 3) world
        self.keypoint_vel = _derivative(c[:, _KP], dt)  # (T, 6, 3) world
        self.standing_hip_height = standing_hip_height(c)
        self.time = np.arange(self.num_frames) * dt

    @property
    def num_frames(self) -> int:
        return int(self.canonical.shape[0])

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.rate_hz

    def frame_table(self) -> np.ndarray:
        """(T, 47) float32 rows ``[p_h | root vel | root ang vel | keypoint vel]`` (velocities world)."""
        T = self.num_frames
        return np.concatenate([self.p_h, self.root_vel, self.root_angvel, self.keypoint_vel.reshape(T, 18)], 1).astype(np.float32)

    def trajectory(self, smoothing_s: float = 0.0) -> np.ndarray:
        """(T, 5) float32 ``[x, y, vx, vy, heading]`` of the root, world frame: the source of s̄_root and of
        the heading frame of ``x_h``.

        With ``smoothing_s`` > 0 the planar position and the (unwrapped) heading are low-passed with a
        Gaussian of that standard deviation (zero phase, edges held) and the velocity is the derivative of
        the smoothed position: the human pelvis sways sideways and yaws by ~0.15 rad at every step, which a
        quadruped's base should not copy; what the robot is asked to follow is where the human goes.
        """
        xy = self.root_pos[:, :2]
        psi = np.unwrap(self.heading)
        if smoothing_s > 0:
            xy, psi = gaussian_smooth(xy, smoothing_s * self.rate_hz), gaussian_smooth(psi, smoothing_s * self.rate_hz)
        v = _derivative(xy, 1.0 / self.rate_hz)
        return np.concatenate([xy, v, psi[:, None]], 1).astype(np.float32)


# Beyond these a clip is not a human moving: a wrong unit or a damaged file (crossloco data inspect flags them,
# training refuses them). A mocap volume or a long walk spans tens of metres; 1 km is no human recording. A sprinter
# moves at 12 m/s and a thrown hand near 30; a joint faster than 50 m/s between two frames is a jump in the data.
MAX_EXTENT_M = 1000.0
MAX_JOINT_SPEED = 50.0  # [m/s]
# A standing hip height below this (a toddler's is 0.3 m) is legs of no length: every joint at one point, an
# all-zero array. Nothing can be scaled by it (s̄_root divides by it), so such a clip is no human either.
MIN_HIP_HEIGHT = 0.1  # [m]


def physical_problems(clip: HumanClip) -> list[str]:
    """What makes ``clip`` no human motion, one phrase each (empty if nothing): non-finite values, joints farther
    than :data:`MAX_EXTENT_M` from the origin, a standing hip height below :data:`MIN_HIP_HEIGHT`, a joint moving
    faster than :data:`MAX_JOINT_SPEED` between frames."""
    c = np.asarray(clip.canonical, dtype=np.float64)
    problems = []
    finite = np.isfinite(c).all(axis=(1, 2))
    if not finite.all():
        problems.append(f"non-finite joint positions (frame {int(np.argmin(finite))})")
        return problems
    far = np.abs(c).max()
    if far > MAX_EXTENT_M:
        frame = int(np.abs(c).max(axis=(1, 2)).argmax())
        problems.append(f"a joint {far:.3g} m from the origin at frame {frame} (more than {MAX_EXTENT_M:g} m: "
                        "wrong units or damaged data)")
        return problems
    hip = standing_hip_height(c)
    if not hip > MIN_HIP_HEIGHT:
        problems.append(f"a standing hip height of {hip:.3g} m (less than {MIN_HIP_HEIGHT:g} m: the legs have no "
                        "length, all joints at one point?)")
        return problems
    if c.shape[0] > 1:
        speed = np.linalg.norm(np.diff(c, axis=0), axis=-1).max(axis=1) * clip.rate_hz  # (T-1,) fastest joint
        k = int(speed.argmax())
        if speed[k] > MAX_JOINT_SPEED:
            problems.append(f"a joint jumps {speed[k] / clip.rate_hz:.3g} m between frames {k} and {k + 1} "
                            f"({speed[k]:.3g} m/s, more than {MAX_JOINT_SPEED:g} m/s)")
    return problems


def gaussian_smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Zero-phase Gaussian low-pass of ``x`` (T, ...) along time, the first/last frame held at the edges."""
    r = int(np.ceil(3 * sigma_frames))
    if r < 1:
        return x
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)], 0)
    flat = pad.reshape(len(pad), -1)
    out = np.stack([np.convolve(flat[:, j], k, mode="valid") for j in range(flat.shape[1])], 1)
    return out.reshape(x.shape)


# ----------------------------------------------------------------------------------------------
# loading


def load_clip(path: str | Path, skeleton_map: SkeletonMap | str | Path | None = None, rate_hz: float = 50.0) -> HumanClip:
    """Read a BVH file and prepare it (see the module docstring). Errors name the file."""
    return clip_from_motion(load_bvh(path), skeleton_map, rate_hz)


def clip_from_motion(motion: Motion, skeleton_map=None, rate_hz: float = 50.0) -> HumanClip:
    smap = resolve(motion, skeleton_map)
    idx = smap.indices(motion)
    pos, rot = forward_kinematics(motion)
    if smap.drop_first_frame:
        pos, rot = pos[1:], rot[1:]
    if pos.shape[0] < 2:
        raise ValueError(f"{motion.source}: a clip needs at least 2 frames of motion, got {pos.shape[0]}")
    if smap.up == "y":
        pos, rot = to_z_up_metres(pos, rot, smap.scale)
    else:
        pos = pos * smap.scale
    t_src = np.arange(pos.shape[0]) / motion.fps
    pos, quat = resample(t_src, pos, matrix_to_quat(rot), rate_hz)
    name = Path(motion.source).stem if motion.source else "clip"
    return HumanClip(name, str(motion.source), smap.name, rate_hz, motion.fps, list(motion.names),
                     np.asarray(motion.parents), pos, quat, pos[:, idx], idx)


def resample(t_src: np.ndarray, pos: np.ndarray, quat: np.ndarray, rate_hz: float):
    """Resample (F, J, 3) positions linearly and (F, J, 4) rotations by slerp onto ``k / rate_hz``."""
    t = np.arange(int(np.floor(t_src[-1] * rate_hz + 1e-9)) + 1) / rate_hz
    u = np.clip(np.interp(t, t_src, np.arange(len(t_src))), 0, len(t_src) - 1)  # fractional source frame
    i0 = np.minimum(np.floor(u).astype(int), len(t_src) - 2)
    a = (u - i0)[:, None]
    new_pos = pos[i0] * (1 - a[..., None]) + pos[i0 + 1] * a[..., None]
    new_quat = quat_slerp(quat[i0], quat[i0 + 1], np.broadcast_to(a, (len(t), quat.shape[1])))
    return new_pos, new_quat


# ----------------------------------------------------------------------------------------------
# the paper's vectors


def pelvis_frame(c: np.ndarray) -> np.ndarray:
    """(T, 3, 3) root frames from canonical joints (T, 15, 3): x forward, y left, z up (NaN where the hips or the
    spine have no length: physical_problems and the callers' finiteness checks refuse those, silently here)."""
    y = c[:, _J["left_hip"]] - c[:, _J["right_hip"]]
    up = c[:, _J["spine"]] - c[:, _J["root"]]
    with np.errstate(invalid="ignore", divide="ignore"):
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        x = np.cross(y, up)
        x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], -1)  # columns are the frame's axes


def human_pose(c: np.ndarray, root_rot: np.ndarray) -> np.ndarray:
    """``p_h`` (T, 23) from canonical joints (T, 15, 3) and root frames (T, 3, 3)."""
    T = c.shape[0]
    root = c[:, _J["root"]]
    yaw_inv = yaw_matrix(-heading_of_matrix(root_rot))  # (T, 3, 3)
    local_q = matrix_to_quat(yaw_inv @ root_rot)  # heading removed, w >= 0
    kp = np.einsum("tab,tkb->tka", yaw_inv, c[:, _KP] - root[:, None])
    return np.concatenate([root[:, 2:3], local_q, kp.reshape(T, 18)], 1)


def angular_velocity(R: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity (T, 3) of rotations (T, 3, 3): central differences, one-sided at the ends."""
    w = np.empty(R.shape[:1] + (3,))
    if len(R) < 2:
        return np.zeros_like(w)
    rel = lambda a, b: rotation_log(a @ np.swapaxes(b, -1, -2))  # noqa: E731  rotation taking b to a, world
    w[1:-1] = rel(R[2:], R[:-2]) / (2 * dt)
    w[0] = rel(R[1], R[0]) / dt
    w[-1] = rel(R[-1], R[-2]) / dt
    return w


def _derivative(x: np.ndarray, dt: float) -> np.ndarray:
    return np.gradient(x, dt, axis=0) if len(x) > 1 else np.zeros_like(x)


def standing_hip_height(c: np.ndarray) -> float:
    """The human's standing root height [m], measured from the clip whatever it does (crouching included).

    Leg length (hip->knee + knee->foot, bone lengths are constant) + ankle height (5th percentile of the
    lower foot's height) + the root's median height above the hip joints.
    """
    leg = 0.0
    for side in ("left", "right"):
        hip, knee, foot = (c[:, _J[f"{side}_{j}"]] for j in ("hip", "knee", "foot"))
        leg += np.median(np.linalg.norm(hip - knee, axis=-1) + np.linalg.norm(knee - foot, axis=-1)) / 2
    ankle = np.percentile(np.minimum(c[:, _J["left_foot"], 2], c[:, _J["right_foot"], 2]), 5)
    pelvis = np.median(c[:, _J["root"], 2] - (c[:, _J["left_hip"], 2] + c[:, _J["right_hip"], 2]) / 2)
    return float(leg + ankle + pelvis)


def human_feature(table: np.ndarray, heading: np.ndarray, frame: int, offsets: np.ndarray) -> np.ndarray:
    """NumPy reference of ``x_h`` (188 for 4 offsets) at integer ``frame`` of one clip.

    For each offset ``o`` (in frames of the table's rate, fractional) the row at ``frame + o`` is linearly
    interpolated (the quaternion renormalised), past the clip's end the last frame is held, and the
    velocity columns are rotated into the heading frame of ``frame`` (the current one; ``heading`` (T,)
    is the trajectory's, smoothed like s̄_root).
    """
    T = len(table)
    yaw_inv = yaw_matrix(-heading[frame])
    out = []
    for o in offsets:
        g = min(frame + float(o), T - 1.0)
        g0 = int(np.floor(g))
        g1 = min(g0 + 1, T - 1)
        a = g - g0
        row = (1 - a) * table[g0].astype(np.float64) + a * table[g1]
        row[1:5] /= np.linalg.norm(row[1:5])
        vel = row[23:].reshape(8, 3) @ yaw_inv.T
        out.append(np.concatenate([row[:23], vel.reshape(24)]))
    return np.concatenate(out)


def reference_root(traj: np.ndarray, frame: int, anchor: int, scale: float) -> np.ndarray:
    """NumPy reference of s̄_root (5) at ``frame`` from a trajectory (T, 5) ``[x, y, vx, vy, heading]``:
    planar displacement and velocity since frame ``anchor`` in the anchor's heading frame, lengths scaled
    by ``scale`` (robot base height / human hip height), heading relative to the anchor's."""
    rot = yaw_matrix(-traj[anchor, 4])[:2, :2]
    xy = scale * rot @ (traj[frame, :2] - traj[anchor, :2])
    v = scale * rot @ traj[frame, 2:4]
    return np.array([xy[0], xy[1], v[0], v[1], wrap_angle(traj[frame, 4] - traj[anchor, 4])])
