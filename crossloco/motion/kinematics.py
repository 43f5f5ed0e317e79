"""Kinematics of a BVH clip (:class:`crossloco.motion.bvh.Motion`): forward kinematics to world poses, in file units
and axes, and the change from Y-up file units to Z-up metres.
"""

from __future__ import annotations

import numpy as np

from .bvh import Motion

__all__ = ["forward_kinematics", "to_z_up_metres", "Y_UP_TO_Z_UP", "SCALE_CM", "SCALE_CMU"]

#: metres per file unit for LaFAN1 / Bandai Namco (and roughly the CMU Daz-friendly file)
SCALE_CM = 0.01
#: metres per CMU length unit (cgspeed MotionBuilder / 3dsMax-friendly conversions)
SCALE_CMU = 0.056444

#: Basis change Y-up -> Z-up: a +90 degree rotation about X, ``(x, y, z) -> (x, -z, y)``.
#: Up (+Y) becomes +Z, +X stays +X, and +Z (the usual BVH forward) becomes -Y. It is a proper
#: rotation (det = +1), so handedness, bone lengths and the heading relative to the ground are kept.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def forward_kinematics(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """World positions (F, J, 3) and rotations (F, J, 3, 3) in file units and axes.

    ``world_rot[j] = world_rot[p] @ R[j]``, ``world_pos[j] = world_pos[p] + world_rot[p] @ t[j]``.
    Vectorised over frames; loops over joints (parents are always listed before children).
    """
    pos, rot, parents = motion.positions, motion.rotations, motion.parents
    F, J = rot.shape[:2]
    world_pos = np.empty((F, J, 3))
    world_rot = np.empty((F, J, 3, 3))
    for j in range(J):
        p = int(parents[j])
        if p < 0:
            world_rot[:, j] = rot[:, j]
            world_pos[:, j] = pos[:, j]
        else:
            world_rot[:, j] = world_rot[:, p] @ rot[:, j]
            world_pos[:, j] = world_pos[:, p] + np.einsum("fab,fb->fa", world_rot[:, p], pos[:, j])
    return world_pos, world_rot


def to_z_up_metres(pos: np.ndarray, rot: np.ndarray | None = None, scale: float = SCALE_CM):
    """Y-up file units -> Z-up metres.

    Positions: ``p' = scale * C p`` with ``C = Y_UP_TO_Z_UP`` (+90 degrees about X,
    ``(x, y, z) -> (x, -z, y)``). Rotations (world frames): ``R' = C R C^T``.
    ``pos`` (..., 3); ``rot`` (..., 3, 3) or None. Returns ``(pos', rot')`` (``rot'`` None if ``rot`` is).
    """
    C = Y_UP_TO_Z_UP
    pos = np.asarray(pos, dtype=np.float64)
    new_pos = scale * (pos @ C.T)
    if rot is None:
        return new_pos, None
    rot = np.asarray(rot, dtype=np.float64)
    new_rot = C @ rot @ C.T
    return new_pos, new_rot
