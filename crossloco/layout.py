"""Where each quantity sits in the robot vectors and in the policy input: one place for every reader.

``s_r`` (47, paper Sec. 4.3, written by ``kernels/observations.robot_observations``)::

    [0] base height | [1:5] heading-free base quaternion (xyzw, w >= 0) | [5:17] joint angles
    [17:20] base linear velocity, heading frame | [20:23] angular velocity | [23:35] joint velocities
    [35:47] previous (clipped) action

``p_r`` (17) = ``s_r[:17]``. The policy and critic input is ``[s_r (47) | x_h (188) | e_root (3)]``, e_root only
for a policy trained with ``env.observe_root_error`` (:func:`policy_input`).
"""

from __future__ import annotations

import torch

from crossloco.kernels.observations import P_R_DIM, ROOT_ERROR_DIM, S_R_DIM, S_R_JOINT_POS, S_R_LIN_VEL

__all__ = ["S_R_DIM", "P_R_DIM", "ROOT_ERROR_DIM", "S_R", "S_R_JOINT_POS", "S_R_LIN_VEL", "policy_input",
           "policy_input_dim", "policy_input_groups"]

S_R = {
    "root_height": slice(0, 1),
    "root_quat": slice(1, 5),
    "joint_pos": S_R_JOINT_POS,
    "root_lin_vel": S_R_LIN_VEL,
    "root_ang_vel": slice(20, 23),
    "joint_vel": slice(23, 35),
    "prev_action": slice(35, S_R_DIM),
}
P_R = slice(0, P_R_DIM)


def policy_input_groups(x_h_dim: int, root_error: bool) -> dict[str, slice]:
    """The policy input's parts: "s_r", "x_h" and, with ``root_error``, "e_root", as slices of its columns."""
    groups = {"s_r": slice(0, S_R_DIM), "x_h": slice(S_R_DIM, S_R_DIM + x_h_dim)}
    if root_error:
        groups["e_root"] = slice(S_R_DIM + x_h_dim, S_R_DIM + x_h_dim + ROOT_ERROR_DIM)
    return groups


def policy_input_dim(x_h_dim: int, root_error: bool) -> int:
    return S_R_DIM + x_h_dim + (ROOT_ERROR_DIM if root_error else 0)


def policy_input(s_r: torch.Tensor, x_h: torch.Tensor, e_root: torch.Tensor | None = None) -> torch.Tensor:
    """``[s_r | x_h | e_root]`` (N, 235 or 238) from s_r (N, 47), x_h (N, 188) and e_root (N, 3) or None."""
    return torch.cat([s_r, x_h] if e_root is None else [s_r, x_h, e_root], dim=1)
