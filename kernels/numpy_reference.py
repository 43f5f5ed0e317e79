# SPDX-License-Identifier: BSD-3-Clause
"""NumPy reference for the CrossLoco reward terms (see :mod:`crossloco.kernels.rewards`) and the optional
root-error observation (:func:`crossloco.kernels.observations.root_error`).

Written from the equations, vectorised over the batch, evaluated in float64 and returned as
float32 (``nonfinite`` as int32). Same names and argument order as the Warp kernels, with the
output returned instead of passed in. Used by the tests and as the benchmarks' CPU baseline.
"""

from __future__ import annotations

import numpy as np

from ..rotations import wrap_angle
from .rewards import PAPER_WEIGHTS  # [w_cpd, w_root, w_tor, w_lim]

__all__ = [
    "PAPER_WEIGHTS",
    "root_tracking_reward",
    "torque_penalty",
    "joint_limit_penalty",
    "weighted_reward",
    "fused_reward",
    "compute_rewards",
    "root_error",
]



def _f64(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def root_tracking_reward(root, root_ref) -> np.ndarray:
    """r_root = exp(-||s_root - s_ref||_2); s = [x, y, vx, vy, heading], heading error wrapped to [-pi, pi]."""
    d = _f64(root) - _f64(root_ref)
    d = d.reshape(-1, 5).copy()
    d[:, 4] = np.arctan2(np.sin(d[:, 4]), np.cos(d[:, 4]))
    return np.exp(-np.linalg.norm(d, axis=1)).astype(np.float32)


def torque_penalty(tau, squared=0) -> np.ndarray:
    """r_tor = -||tau||_2 (squared=0, paper) or -||tau||_2^2 (squared=1, legged_gym)."""
    tau = _f64(tau)
    if tau.ndim == 1:
        tau = tau[None, :]
    sq = np.sum(tau**2, axis=1)
    r = -sq if squared else -np.sqrt(sq)
    return r.astype(np.float32)


def joint_limit_penalty(q, lower, upper, soft_ratio=1.0, mode=0) -> np.ndarray:
    """mode 0: -#{j : q_j not in [lower_j, upper_j]} (NaN counts as outside).

    mode 1: soft limits m_j -/+ soft_ratio * (upper_j - lower_j) / 2 around the midpoint m_j,
    r = -sum_j relu(q_j - soft_upper_j) + relu(soft_lower_j - q_j) (NaN propagates).
    """
    q, lower, upper = _f64(q), _f64(lower), _f64(upper)
    if q.ndim == 1:
        q = q[None, :]
    if mode == 1:
        mid = 0.5 * (lower + upper)
        half = 0.5 * (upper - lower)
        soft_lo = mid - soft_ratio * half
        soft_hi = mid + soft_ratio * half
        r = -np.sum(np.maximum(q - soft_hi, 0.0) + np.maximum(soft_lo - q, 0.0), axis=1)
    else:
        inside = (q >= lower) & (q <= upper)
        r = -np.sum(~inside, axis=1).astype(np.float64)
    return r.astype(np.float32)


def weighted_reward(r_cpd, r_root, r_tor, r_lim, weights=PAPER_WEIGHTS):
    """Return ``(total, nonfinite)``: the weighted sum, with non-finite entries set to 0 and flagged 1."""
    w = _f64(weights)
    terms = np.stack([_f64(r_cpd), _f64(r_root), _f64(r_tor), _f64(r_lim)], axis=-1)
    with np.errstate(invalid="ignore", over="ignore"):
        total = (terms * w).sum(axis=-1).astype(np.float32)  # finiteness judged in float32, like the kernel
    bad = ~np.isfinite(total)
    total[bad] = 0.0
    return total, bad.astype(np.int32)


def fused_reward(
    root, root_ref, tau, q, lower, upper, soft_ratio, lim_mode, tor_squared, r_cpd, weights=PAPER_WEIGHTS
) -> dict[str, np.ndarray]:
    """All terms and the weighted total; returns ``{"r_root", "r_tor", "r_lim", "total", "nonfinite"}``."""
    with np.errstate(invalid="ignore", over="ignore"):
        r_root = root_tracking_reward(root, root_ref)
        r_tor = torque_penalty(tau, tor_squared)
        r_lim = joint_limit_penalty(q, lower, upper, soft_ratio, lim_mode)
    total, nonfinite = weighted_reward(r_cpd, r_root, r_tor, r_lim, weights)
    return {"r_root": r_root, "r_tor": r_tor, "r_lim": r_lim, "total": total, "nonfinite": nonfinite}


def compute_rewards(
    root, root_ref, tau, q, lower, upper, r_cpd, weights=PAPER_WEIGHTS, soft_ratio=1.0, lim_mode=0, tor_squared=False
) -> dict[str, np.ndarray]:
    """NumPy counterpart of :func:`crossloco.kernels.rewards.compute_rewards`."""
    return fused_reward(root, root_ref, tau, q, lower, upper, soft_ratio, lim_mode, int(tor_squared), r_cpd, weights)


def root_error(root, root_ref) -> np.ndarray:
    """e_root (N, 3): s̄_root's planar position in the robot's heading frame, and the heading error wrapped to
    [-pi, pi) (float64 inside, float32 out)."""
    root, ref = _f64(root), _f64(root_ref)
    d = ref[:, :2] - root[:, :2]
    c, s = np.cos(root[:, 4]), np.sin(root[:, 4])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap_angle(ref[:, 4] - root[:, 4])],
                    1).astype(np.float32)
