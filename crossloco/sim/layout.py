"""Where each quantity sits in the robot vectors and in the policy input: one place for every reader.

``s_r`` (paper Sec. 4.3, written by ``kernels/observations.robot_observations``) for a robot of n joints
(n = 12 for every shipped robot: 47 values)::

    [0] base height | [1:5] heading-free base quaternion (xyzw, w >= 0) | [5:5+n] joint angles
    [5+n:8+n] base linear velocity, heading frame | [8+n:11+n] angular velocity | [11+n:11+2n] joint velocities
    [11+2n:11+3n] previous (clipped) action

``p_r`` (5 + n = 17) = ``s_r[:5+n]``. The policy and critic input is
``[s_r (47) | x_h (188) | e_root (3) | s_r_history (k x 47)]``, e_root only for a policy trained with
``env.observe_root_error`` and the history (crossloco/sim/history.py) only with ``env.s_r_history`` = k > 0
(:func:`policy_input`). The functions take the robot's joint count; the constants are those of the kernels'
(``NUM_JOINTS``, 12).
"""

from __future__ import annotations

import torch

from crossloco.kernels.observations import NUM_JOINTS, ROOT_ERROR_DIM

__all__ = ["NUM_JOINTS", "S_R_DIM", "P_R_DIM", "ROOT_ERROR_DIM", "S_R", "P_R", "S_R_JOINT_POS", "S_R_LIN_VEL",
           "s_r_dim", "p_r_dim", "s_r_layout", "policy_input", "policy_input_dim", "policy_input_groups"]


def p_r_dim(num_joints: int = NUM_JOINTS) -> int:
    """Size of ``p_r``: base height (1), heading-free quaternion (4), joint angles (num_joints)."""
    return 5 + num_joints


def s_r_dim(num_joints: int = NUM_JOINTS) -> int:
    """Size of ``s_r``: ``p_r``, base velocities (6), joint velocities and previous action (num_joints each)."""
    return p_r_dim(num_joints) + 6 + 2 * num_joints


def s_r_layout(num_joints: int = NUM_JOINTS) -> dict[str, slice]:
    """The parts of ``s_r``, in order, as slices."""
    n, p = num_joints, p_r_dim(num_joints)
    return {
        "root_height": slice(0, 1),
        "root_quat": slice(1, 5),
        "joint_pos": slice(5, p),
        "root_lin_vel": slice(p, p + 3),
        "root_ang_vel": slice(p + 3, p + 6),
        "joint_vel": slice(p + 6, p + 6 + n),
        "prev_action": slice(p + 6 + n, s_r_dim(n)),
    }


S_R = s_r_layout()
S_R_DIM, P_R_DIM = s_r_dim(), p_r_dim()
P_R = slice(0, P_R_DIM)
S_R_JOINT_POS, S_R_LIN_VEL = S_R["joint_pos"], S_R["root_lin_vel"]


def policy_input_groups(x_h_dim: int, root_error: bool, num_joints: int = NUM_JOINTS,
                        history: int = 0) -> dict[str, slice]:
    """The policy input's parts: "s_r", "x_h", with ``root_error`` "e_root", and with ``history`` > 0
    "s_r_history" (``history`` past s_r, newest first), as slices of its columns."""
    s = s_r_dim(num_joints)
    sizes = {"s_r": s, "x_h": x_h_dim, "e_root": ROOT_ERROR_DIM if root_error else 0, "s_r_history": history * s}
    groups, end = {}, 0
    for name, size in sizes.items():
        if size:
            groups[name], end = slice(end, end + size), end + size
    return groups


def policy_input_dim(x_h_dim: int, root_error: bool, num_joints: int = NUM_JOINTS, history: int = 0) -> int:
    """The policy input's size: where its last group ends."""
    return list(policy_input_groups(x_h_dim, root_error, num_joints, history).values())[-1].stop


def policy_input(s_r: torch.Tensor, x_h: torch.Tensor, e_root: torch.Tensor | None = None,
                 s_r_history: torch.Tensor | None = None) -> torch.Tensor:
    """``[s_r | x_h | e_root | s_r_history]`` (N, 235 + 3 + k x 47) from s_r (N, 47), x_h (N, 188), e_root (N, 3) or
    None and the flat history (N, k x 47) or None (:meth:`crossloco.sim.history.SRHistory.flat`)."""
    return torch.cat([t for t in (s_r, x_h, e_root, s_r_history) if t is not None], dim=1)
