"""Vectorised NumPy rotation helpers shared by the motion code (quaternions are ``(x, y, z, w)``, like Warp;
Euler angles are in degrees, applied in the order given, as BVH channels are).

Every function takes arrays of any leading shape ``(...)``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "axis_rotation",
    "euler_to_matrix",
    "euler_zyx_from_matrix",
    "matrix_to_quat",
    "quat_to_matrix",
    "quat_slerp",
    "yaw_matrix",
    "heading_of_matrix",
    "rotation_log",
    "wrap_angle",
]


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) xyzw with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Choose the numerically largest of 4w^2, 4x^2, 4y^2, 4z^2 per element.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-12)) * 2.0  # 4 * |largest|
    q = np.empty(R.shape[:-2] + (4,))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    a01, a02, a12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    rows = [
        (d21 / s, d02 / s, d10 / s, 0.25 * s),  # w largest
        (0.25 * s, a01 / s, a02 / s, d21 / s),  # x largest
        (a01 / s, 0.25 * s, a12 / s, d02 / s),  # y largest
        (a02 / s, a12 / s, 0.25 * s, d10 / s),  # z largest
    ]
    for case, vals in enumerate(rows):
        sel = k == case
        for c in range(4):
            q[..., c] = np.where(sel, vals[c], q[..., c]) if case else vals[c]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) xyzw -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation (..., 4) x (..., 4) x (...) -> (..., 4), along the shorter arc."""
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # q and -q are one rotation: take the short way
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6  # nearly identical: linear interpolation is exact enough and avoids 0/0
    safe = np.where(near, 1.0, sin)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def yaw_matrix(psi: np.ndarray) -> np.ndarray:
    """Rotations about +z by ``psi`` (...,) -> (..., 3, 3)."""
    if np.ndim(psi) == 0:  # one angle: skip the stacking (streaming control builds several per 20 ms step)
        c, s = float(np.cos(psi)), float(np.sin(psi))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(psi), np.sin(psi)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def heading_of_matrix(R: np.ndarray) -> np.ndarray:
    """Yaw (...,) of rotations (..., 3, 3): the angle of the body x axis projected on the ground plane."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (..., 3) of rotations (..., 3, 3) (angle in [0, pi])."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    sin = np.sin(angle)
    scale = np.where(sin > 1e-8, angle / (2.0 * np.where(sin > 1e-8, sin, 1.0)), 0.5)  # small angles: v / 2
    return v * scale[..., None]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def axis_rotation(axis: int, rad: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis (0: x, 1: y, 2: z); ``rad`` (...,) -> (..., 3, 3)."""
    rad = np.asarray(rad, dtype=np.float64)
    c, s = np.cos(rad), np.sin(rad)
    m = np.zeros(rad.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane rotated by this axis
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """``angles_deg`` (..., n) in the axis order ``order`` (e.g. ``"ZYX"``) -> R = R_a @ R_b @ ...

    ``angles_deg[..., k]`` is the angle about axis ``order[k]`` (intrinsic rotations, column vectors: BVH's
    ``CHANNELS`` order).
    """
    angles = np.asarray(angles_deg, dtype=np.float64)
    if angles.shape[-1] != len(order):
        raise ValueError(f"{len(order)} axes but angles of shape {angles.shape}")
    rad = np.deg2rad(angles)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for k, ax in enumerate(order.upper()):
        out = out @ axis_rotation("XYZ".index(ax), rad[..., k])
    return out


def euler_zyx_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) degrees ``[z, y, x]`` with ``R = Rz(z) @ Ry(y) @ Rx(x)``: the inverse of
    ``euler_to_matrix(., "ZYX")``.

    ``y`` is in [-90, 90]; at gimbal lock (|y| = 90) ``x`` is set to 0 and ``z`` takes the whole yaw.
    """
    R = np.asarray(R, float)
    cy = np.hypot(R[..., 0, 0], R[..., 1, 0])
    y = np.arctan2(-R[..., 2, 0], cy)
    lock = cy < 1e-9
    z = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    x = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    return np.rad2deg(np.stack([z, y, x], axis=-1))
