"""The synthetic character's rig: its 21-joint skeleton and the pose solver that turns body-part tracks
(:class:`Tracks`, made by :mod:`crossloco.motion.synth_gait`) into a pose.

The skeleton is an adult about 1.77 m tall (thigh 0.45 m, shin 0.42 m, ankle 0.07 m above the ground,
hip joints 0.94 m up with straight legs). Its rest pose is a T-pose facing **+Z** with its left along +X,
Y up, in metres; a positive yaw (about +Y) turns it to its left.

The solver (:func:`solve`), per frame:

* **Pelvis height.** The tracks' nominal height *smooth-minimised* with the highest height from which
  both ankles are still within 99.5% of the leg length, so the leg IK below is always solvable.
* **Legs.** Analytic two-link IK (hip-knee-ankle) with the knee pointing along the foot: the ankle
  targets are met exactly. Feet stay flat and turn with the foot yaw.
* **Trunk and arms.** Spine, chest, neck and head from their yaw / lean / roll angles; the arms built
  for the left side in the chest frame and mirrored for the right.

Every joint's world rotation is computed from its target bone direction and a second "hint"
direction (the knee/elbow hinge, the pelvis' left-right line, ...) mapped from the same pair in the
rest pose (:func:`rotation_from_directions`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from crossloco.core.rotations import axis_rotation

__all__ = ["SKELETON", "JOINTS", "Tracks", "solve", "rotation_from_directions"]

#: (name, parent, offset [m], End Site offset [m] or None), parents before children
SKELETON: list[tuple[str, str | None, tuple[float, float, float], tuple[float, float, float] | None]] = [
    ("Hips", None, (0.0, 1.00, 0.0), None),
    ("Spine", "Hips", (0.0, 0.09, 0.0), None),
    ("Chest", "Spine", (0.0, 0.20, 0.0), None),
    ("Neck", "Chest", (0.0, 0.22, 0.0), None),
    ("Head", "Neck", (0.0, 0.09, 0.0), (0.0, 0.17, 0.0)),
    ("LeftShoulder", "Chest", (0.03, 0.18, 0.0), None),
    ("LeftArm", "LeftShoulder", (0.14, 0.0, 0.0), None),
    ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0), (0.09, 0.0, 0.0)),
    ("RightShoulder", "Chest", (-0.03, 0.18, 0.0), None),
    ("RightArm", "RightShoulder", (-0.14, 0.0, 0.0), None),
    ("RightForeArm", "RightArm", (-0.28, 0.0, 0.0), None),
    ("RightHand", "RightForeArm", (-0.25, 0.0, 0.0), (-0.09, 0.0, 0.0)),
    ("LeftUpLeg", "Hips", (0.09, -0.06, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.45, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -0.42, 0.0), None),
    ("LeftToe", "LeftFoot", (0.0, -0.05, 0.13), (0.0, 0.0, 0.06)),
    ("RightUpLeg", "Hips", (-0.09, -0.06, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -0.45, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -0.42, 0.0), None),
    ("RightToe", "RightFoot", (0.0, -0.05, 0.13), (0.0, 0.0, 0.06)),
]
JOINTS = [j[0] for j in SKELETON]
_IDX = {n: i for i, n in enumerate(JOINTS)}
_OFF = {n: np.array(o) for n, _, o, _ in SKELETON}

THIGH = 0.45
SHIN = 0.42
ANKLE_H = 0.07
HIP_OFFSET = np.array([0.09, -0.06, 0.0])  # pelvis centre -> left hip joint (right: x mirrored)
LEG_REACH = 0.995 * (THIGH + SHIN)  # never fully straight: the IK stays well conditioned
STAND_Y = ANKLE_H + 0.985 * (THIGH + SHIN) - HIP_OFFSET[1]  # nominal standing root height (soft knees)

EX, EY, EZ = np.eye(3)
MIRROR = np.diag([-1.0, 1.0, 1.0])  # left <-> right in the body frame

# ----------------------------------------------------------------------------------------------
# geometry (vectorised over a leading frame axis)

_rx, _ry, _rz = (partial(axis_rotation, axis) for axis in range(3))


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(d, h):
    """Orthonormal frame (columns d, h orthogonalised against d, d x h)."""
    d = _unit(d)
    h = _unit(h - np.sum(h * d, axis=-1, keepdims=True) * d)
    return np.stack([d, h, np.cross(d, h)], axis=-1)


def rotation_from_directions(d, h, d_rest, h_rest):
    """World rotation taking the rest bone direction ``d_rest`` to ``d`` and the rest hint ``h_rest``
    (a direction not parallel to the bone: hinge axis, left-right line...) into the plane of ``d, h``."""
    d = np.asarray(d, float)
    h = np.asarray(h, float)
    rest = _frame(np.broadcast_to(d_rest, d.shape), np.broadcast_to(h_rest, h.shape))
    return _frame(d, h) @ np.swapaxes(rest, -1, -2)


def _rotate(v, axis, angle):
    """Rodrigues: rotate ``v`` about unit ``axis`` by ``angle`` (radians); (..., 3)."""
    axis = _unit(axis)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=-1, keepdims=True) * (1 - c)


def _smin(values, k):
    """Smooth minimum (log-sum-exp), always <= the true minimum."""
    v = np.stack(values)
    m = v.min(axis=0)
    return m - k * np.log(np.sum(np.exp(-(v - m) / k), axis=0))


# ----------------------------------------------------------------------------------------------
# solving the pose


@dataclass
class Tracks:
    """The pose targets of a clip, per frame, world space, metres, radians."""

    root_xz: np.ndarray  # (F, 3) pelvis position without height (y ignored)
    root_y: np.ndarray  # (F,) nominal pelvis height before the reach limit
    heading: np.ndarray  # (F,) path heading
    ankles: dict[str, np.ndarray]  # "Left"/"Right" -> (F, 3)
    foot_yaw: dict[str, np.ndarray]  # (F,)
    pelvis: tuple[np.ndarray, np.ndarray, np.ndarray]  # yaw, pitch, roll (world yaw includes heading)
    chest: tuple[np.ndarray, np.ndarray, np.ndarray]  # yaw (world), lean, roll
    head: tuple[np.ndarray, np.ndarray]  # yaw (world), pitch (world)
    arms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # flexion, abduction, elbow


def _two_link_ik(hip, ankle, pole):
    """Knee position with |knee - hip| = THIGH, |ankle - knee| = SHIN, bending towards ``pole``."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1)
    if np.any(d > THIGH + SHIN) or np.any(d < abs(THIGH - SHIN)):
        raise AssertionError("leg target out of reach (a clip specification bug)")
    u = d_vec / d[:, None]
    v = _unit(pole - np.sum(pole * u, -1, keepdims=True) * u)
    a = (THIGH**2 - SHIN**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(THIGH**2 - a**2, 0.0))
    return hip + a[:, None] * u + h[:, None] * v, v


def solve(tr: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """Tracks -> (root positions (F, 3) m, world rotations (F, J, 3, 3))."""
    F = len(tr.root_y)
    Rw = np.empty((F, len(JOINTS), 3, 3))
    py, pp, pr = tr.pelvis
    R_hips = _ry(py) @ _rx(pp) @ _rz(pr)
    hip_off = {"Left": R_hips @ HIP_OFFSET, "Right": R_hips @ (MIRROR @ HIP_OFFSET)}

    # pelvis height: nominal, smoothly limited so both ankles stay within LEG_REACH of the hips
    limits = [tr.root_y]
    for side in ("Left", "Right"):
        hxz = tr.root_xz + hip_off[side]
        dh = np.hypot(hxz[:, 0] - tr.ankles[side][:, 0], hxz[:, 2] - tr.ankles[side][:, 2])
        if np.any(dh >= LEG_REACH):
            raise AssertionError("foot too far from the hips horizontally (a clip specification bug)")
        limits.append(tr.ankles[side][:, 1] - hip_off[side][:, 1] + np.sqrt(LEG_REACH**2 - dh**2))
    root = tr.root_xz.copy()
    root[:, 1] = _smin(limits, 0.015)

    # pelvis: the bone to the Spine is +Y, the hint is the left-right line (+X)
    Rw[:, _IDX["Hips"]] = rotation_from_directions(R_hips @ EY, R_hips @ EX, EY, EX)

    # spine, chest, neck, head: directions from lean/roll/yaw angles
    cy, cl, cr = tr.chest
    R_chest = _ry(cy) @ _rx(cl) @ _rz(cr)
    R_spine = _ry((py + cy) / 2) @ _rx((pp + cl) / 2) @ _rz((pr + cr) / 2)
    hy, hp = tr.head
    R_neck = _ry((cy + hy) / 2) @ _rx((cl + hp) / 2)
    R_head = _ry(hy) @ _rx(hp)
    for name, R in (("Spine", R_spine), ("Chest", R_chest), ("Neck", R_neck), ("Head", R_head)):
        Rw[:, _IDX[name]] = rotation_from_directions(R @ EY, R @ EX, EY, EX)

    # arms, built for the left side in the chest frame and mirrored for the right
    for side, M in (("Left", np.eye(3)), ("Right", MIRROR)):
        flex, abd, elbow = tr.arms[side]
        elev = 0.12 * np.maximum(abd - np.deg2rad(60), 0.0)  # the clavicle lifts with a raised arm
        R_sh = _rz(elev)
        R_arm = _rx(-flex) @ _rz(abd - np.pi / 2)  # from hanging down (abd 0) to T-pose (abd 90 deg)
        d_arm, hinge = R_arm @ EX, R_arm @ EY  # hinge: the elbow axis
        d_fore = _rotate(d_arm, hinge, -elbow)  # elbow flexion brings the forearm forward/inward
        rest_d, rest_h = M @ EX, M @ EY
        for joint, d, h in ((f"{side}Shoulder", R_sh @ EX, R_sh @ EY), (f"{side}Arm", d_arm, hinge),
                            (f"{side}ForeArm", d_fore, hinge), (f"{side}Hand", d_fore, hinge)):
            d_w = np.einsum("fab,fb->fa", R_chest, d @ M.T)
            h_w = np.einsum("fab,fb->fa", R_chest, h @ M.T)
            Rw[:, _IDX[joint]] = rotation_from_directions(d_w, h_w, rest_d, rest_h)

    # legs: analytic two-link IK, knee towards the foot's forward direction; feet flat
    toe_dir = _unit(_OFF["LeftToe"])
    for side in ("Left", "Right"):
        hip = root + hip_off[side]
        ankle = tr.ankles[side]
        yaw = tr.foot_yaw[side]
        foot_fwd = np.stack([np.sin(yaw), np.zeros(F), np.cos(yaw)], -1)
        knee, pole = _two_link_ik(hip, ankle, foot_fwd)
        R_foot = _ry(yaw)
        Rw[:, _IDX[f"{side}UpLeg"]] = rotation_from_directions(knee - hip, pole, -EY, EZ)
        Rw[:, _IDX[f"{side}Leg"]] = rotation_from_directions(ankle - knee, pole, -EY, EZ)
        Rw[:, _IDX[f"{side}Foot"]] = rotation_from_directions(R_foot @ toe_dir, R_foot @ EX, toe_dir, EX)
        Rw[:, _IDX[f"{side}Toe"]] = Rw[:, _IDX[f"{side}Foot"]]
    return root, Rw
