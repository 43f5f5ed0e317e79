# SPDX-License-Identifier: BSD-3-Clause
"""References for the reward kernels (:mod:`crossloco.kernels.rewards`) and the root-error observation
(:func:`crossloco.kernels.observations.root_error`): what the tests check them against and the benchmarks'
baselines. Nothing here ships in the package.

* NumPy references, written from the equations: vectorised over the batch, evaluated in float64 and returned
  as float32 (``nonfinite`` as int32), with the output returned instead of passed in.
* The unfused Warp reward kernels, one launch per term (``wp_`` + the name of the NumPy reference, same
  arguments): they call the ``@wp.func`` helpers of :func:`crossloco.kernels.rewards.fused_reward`, so the
  tests can hold the fused kernel to the term-by-term path bit for bit, and the benchmarks can time both.
* :func:`wp_compute_rewards`, a checked host-side launch of ``fused_reward``.

The CrossLoco reward (Li et al., ICLR 2024, Sec. 4.3):

    r = w_cpd r_cpd + w_root r_root + w_tor r_tor + w_lim r_lim,   [w_cpd, w_root, w_tor, w_lim] = [1, 1, 1e-4, 5]
    r_root = exp(-||s_root - s_ref||)        s = [x, y, vx, vy, heading], heading error wrapped
    r_tor  = -||tau||                         (legged_gym variant: -||tau||^2)
    r_lim  = -sum_j 1[q_j outside [lo_j, hi_j]]
             (legged_gym soft variant: -sum_j relu(q_j - soft_hi_j) + relu(soft_lo_j - q_j))
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from crossloco.kernels import rewards as rew_k
from crossloco.kernels.observations import ROOT_DIM  # [x, y, vx, vy, heading]
from crossloco.kernels.rewards import joint_limit_term, root_tracking_term, store_total, torque_term, weighted_sum

__all__ = [
    "PAPER_WEIGHTS",
    "LIM_HARD",
    "LIM_SOFT",
    "wrap_angle",
    "root_tracking_reward",
    "torque_penalty",
    "joint_limit_penalty",
    "weighted_reward",
    "fused_reward",
    "compute_rewards",
    "root_error",
    "wp_root_tracking_reward",
    "wp_torque_penalty",
    "wp_joint_limit_penalty",
    "wp_weighted_reward",
    "wp_compute_rewards",
]

PAPER_WEIGHTS = (1.0, 1.0, 1e-4, 5.0)
"""CrossLoco's [w_cpd, w_root, w_tor, w_lim]."""

LIM_HARD = 0
"""``mode`` of the joint-limit term: the paper's indicator count."""
LIM_SOFT = 1
"""``mode`` of the joint-limit term: legged_gym's soft-limit distance."""


# ---------------------------------------------------------------------------
# NumPy references
# ---------------------------------------------------------------------------


def _f64(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def wrap_angle(a) -> np.ndarray:
    """Angles wrapped to [-pi, pi), like the kernels' ``wrap_angle``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def root_tracking_reward(root, root_ref) -> np.ndarray:
    """r_root = exp(-||s_root - s_ref||_2); s = [x, y, vx, vy, heading], heading error wrapped to [-pi, pi)."""
    d = _f64(root) - _f64(root_ref)
    d = d.reshape(-1, ROOT_DIM).copy()
    d[:, 4] = wrap_angle(d[:, 4])
    return np.exp(-np.linalg.norm(d, axis=1)).astype(np.float32)


def torque_penalty(tau, squared=0) -> np.ndarray:
    """r_tor = -||tau||_2 (squared=0, paper) or -||tau||_2^2 (squared=1, legged_gym)."""
    tau = _f64(tau)
    if tau.ndim == 1:
        tau = tau[None, :]
    sq = np.sum(tau**2, axis=1)
    r = -sq if squared else -np.sqrt(sq)
    return r.astype(np.float32)


def joint_limit_penalty(q, lower, upper, soft_ratio=1.0, mode=LIM_HARD) -> np.ndarray:
    """mode 0: -#{j : q_j not in [lower_j, upper_j]} (NaN counts as outside).

    mode 1: soft limits m_j -/+ soft_ratio * (upper_j - lower_j) / 2 around the midpoint m_j,
    r = -sum_j relu(q_j - soft_upper_j) + relu(soft_lower_j - q_j) (NaN propagates).
    """
    q, lower, upper = _f64(q), _f64(lower), _f64(upper)
    if q.ndim == 1:
        q = q[None, :]
    if mode == LIM_SOFT:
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
    root, root_ref, tau, q, lower, upper, r_cpd, weights=PAPER_WEIGHTS, soft_ratio=1.0, lim_mode=LIM_HARD,
    tor_squared=False,
) -> dict[str, np.ndarray]:
    """NumPy counterpart of :func:`wp_compute_rewards`."""
    return fused_reward(root, root_ref, tau, q, lower, upper, soft_ratio, lim_mode, int(tor_squared), r_cpd, weights)


def root_error(root, root_ref) -> np.ndarray:
    """e_root (N, 3): s̄_root's planar position in the robot's heading frame, and the heading error wrapped to
    [-pi, pi) (float64 inside, float32 out)."""
    root, ref = _f64(root), _f64(root_ref)
    d = ref[:, :2] - root[:, :2]
    c, s = np.cos(root[:, 4]), np.sin(root[:, 4])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap_angle(ref[:, 4] - root[:, 4])],
                    1).astype(np.float32)


# ---------------------------------------------------------------------------
# unfused Warp reward kernels (dim = N)
# ---------------------------------------------------------------------------


@wp.kernel
def wp_root_tracking_reward(
    root: wp.array2d(dtype=float),
    root_ref: wp.array2d(dtype=float),
    out: wp.array(dtype=float),
):
    """r_root = exp(-||s_root - s_ref||), s = [x, y, vx, vy, heading] (CrossLoco, root tracking).

    Euclidean (not squared) norm; the heading difference is wrapped to [-pi, pi) before it enters
    the norm. ``root``/``root_ref``: (N, 5); ``out``: (N,). Launch with ``dim=N``.
    """
    i = wp.tid()
    out[i] = root_tracking_term(root, root_ref, i)


@wp.kernel
def wp_torque_penalty(
    tau: wp.array2d(dtype=float),
    squared: int,
    out: wp.array(dtype=float),
):
    """r_tor = -||tau|| (CrossLoco, ``squared=0``) or -||tau||^2 (legged_gym, ``squared=1``).

    ``tau``: (N, n_dof), 12 for the Aliengo; ``out``: (N,). Launch with ``dim=N``.
    An inf torque gives -inf (caught by :func:`wp_weighted_reward`).
    """
    i = wp.tid()
    out[i] = torque_term(tau, i, squared)


@wp.kernel
def wp_joint_limit_penalty(
    q: wp.array2d(dtype=float),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    soft_ratio: float,
    mode: int,
    out: wp.array(dtype=float),
):
    """Joint-limit penalty.

    mode 0 (CrossLoco): r_lim = -sum_j 1[q_j outside [lower_j, upper_j]]; exactly at a limit is
    inside, NaN is outside.
    mode 1 (legged_gym): soft limits m_j -/+ soft_ratio * h_j (m: midpoint, h: half-range),
    r_lim = -sum_j max(0, q_j - soft_upper_j) + max(0, soft_lower_j - q_j); NaN q gives NaN.

    ``q``: (N, J); ``lower``/``upper``: (J,); ``out``: (N,). Launch with ``dim=N``.
    """
    i = wp.tid()
    out[i] = joint_limit_term(q, lower, upper, soft_ratio, mode, i)


@wp.kernel
def wp_weighted_reward(
    r_cpd: wp.array(dtype=float),
    r_root: wp.array(dtype=float),
    r_tor: wp.array(dtype=float),
    r_lim: wp.array(dtype=float),
    weights: wp.vec4,
    total: wp.array(dtype=float),
    nonfinite: wp.array(dtype=wp.int32),
):
    """total = w_cpd r_cpd + w_root r_root + w_tor r_tor + w_lim r_lim, ``weights = (w_cpd, w_root, w_tor, w_lim)``.

    A non-finite total (any term NaN/inf, even with a zero weight, or overflow) is written as 0
    with ``nonfinite[i] = 1``; otherwise ``nonfinite[i] = 0``. Launch with ``dim=N``.
    """
    i = wp.tid()
    t = weighted_sum(r_cpd[i], r_root[i], r_tor[i], r_lim[i], weights)
    store_total(t, i, total, nonfinite)


# ---------------------------------------------------------------------------
# checked host-side launch of fused_reward
# ---------------------------------------------------------------------------

_OUT_KEYS = ("r_root", "r_tor", "r_lim", "total", "nonfinite")


def _as_wp(x: Any, name: str, ndim: int) -> wp.array:
    """Return ``x`` as a float32 wp.array of ``ndim`` dims; torch tensors are wrapped zero-copy."""
    if not isinstance(x, wp.array):
        if type(x).__module__.startswith("torch"):
            x = wp.from_torch(x)
        else:
            raise TypeError(f"{name}: expected a wp.array or torch.Tensor, got {type(x).__name__}")
    if x.dtype != wp.float32:
        raise TypeError(f"{name}: expected dtype float32, got {x.dtype}")
    if x.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dims, got shape {x.shape}")
    return x


def wp_compute_rewards(
    root,
    root_ref,
    tau,
    q,
    lower,
    upper,
    r_cpd,
    weights=PAPER_WEIGHTS,
    soft_ratio: float = 1.0,
    lim_mode: int = LIM_HARD,
    tor_squared: bool = False,
    out: dict[str, wp.array] | None = None,
) -> dict[str, wp.array]:
    """Launch ``fused_reward`` and return ``{"r_root", "r_tor", "r_lim", "total", "nonfinite"}``.

    Args:
        root, root_ref: (N, 5) float32, columns [x, y, vx, vy, heading].
        tau: (N, n_dof) float32 joint torques.
        q: (N, J) float32 joint positions; lower, upper: (J,) float32 joint limits.
        r_cpd: (N,) float32 correspondence reward.
        weights: (w_cpd, w_root, w_tor, w_lim), a 4-sequence or ``wp.vec4``; the paper's by default.
        soft_ratio: soft-limit ratio for ``lim_mode=1``.
        lim_mode: 0 (paper's hard count) or 1 (legged_gym soft limits).
        tor_squared: False for -||tau|| (paper), True for -||tau||^2.
        out: optional dict of preallocated outputs with the keys above ((N,) float32, ``nonfinite``
            int32); allocated on the inputs' device when None.

    Inputs may be ``wp.array`` or ``torch.Tensor`` (wrapped zero-copy with ``wp.from_torch``), all
    on one device. The launch is asynchronous on GPU devices, as with any ``wp.launch``.
    """
    root = _as_wp(root, "root", 2)
    root_ref = _as_wp(root_ref, "root_ref", 2)
    tau = _as_wp(tau, "tau", 2)
    q = _as_wp(q, "q", 2)
    lower = _as_wp(lower, "lower", 1)
    upper = _as_wp(upper, "upper", 1)
    r_cpd = _as_wp(r_cpd, "r_cpd", 1)

    n = root.shape[0]
    if root.shape[1] != ROOT_DIM or root_ref.shape != root.shape:
        raise ValueError(f"root and root_ref must both be (N, {ROOT_DIM}); got {root.shape}, {root_ref.shape}")
    if tau.shape[0] != n or q.shape[0] != n or r_cpd.shape[0] != n:
        raise ValueError(
            f"batch size mismatch: root {root.shape}, tau {tau.shape}, q {q.shape}, r_cpd {r_cpd.shape}"
        )
    if lower.shape[0] != q.shape[1] or upper.shape[0] != q.shape[1]:
        raise ValueError(f"lower/upper must be ({q.shape[1]},); got {lower.shape}, {upper.shape}")
    if lim_mode not in (LIM_HARD, LIM_SOFT):
        raise ValueError(f"lim_mode must be 0 (hard) or 1 (soft), got {lim_mode!r}")

    device = root.device
    for name, a in (("root_ref", root_ref), ("tau", tau), ("q", q), ("lower", lower), ("upper", upper), ("r_cpd", r_cpd)):
        if a.device != device:
            raise ValueError(f"{name} is on {a.device}, root is on {device}")

    if isinstance(weights, wp.vec4):
        w = weights
    else:
        weights = tuple(float(v) for v in weights)
        if len(weights) != 4:
            raise ValueError(f"weights must have 4 entries (w_cpd, w_root, w_tor, w_lim), got {len(weights)}")
        w = wp.vec4(*weights)

    if out is None:
        out = {k: wp.empty(n, dtype=float, device=device) for k in _OUT_KEYS[:-1]}
        out["nonfinite"] = wp.empty(n, dtype=wp.int32, device=device)
    else:
        missing = [k for k in _OUT_KEYS if k not in out]
        if missing:
            raise ValueError(f"out is missing {missing}")
        for k in _OUT_KEYS:
            a = out[k]
            want = wp.int32 if k == "nonfinite" else wp.float32
            if not isinstance(a, wp.array) or a.dtype != want or a.shape != (n,) or a.device != device:
                raise ValueError(f"out[{k!r}] must be a ({n},) {want.__name__} wp.array on {device}")

    wp.launch(
        rew_k.fused_reward,
        dim=n,
        inputs=[root, root_ref, tau, q, lower, upper, float(soft_ratio), int(lim_mode), int(bool(tor_squared)), r_cpd, w],
        outputs=[out["r_root"], out["r_tor"], out["r_lim"], out["total"], out["nonfinite"]],
        device=device,
    )
    return out
