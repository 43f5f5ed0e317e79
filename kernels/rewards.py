# SPDX-License-Identifier: BSD-3-Clause
"""Reward terms of CrossLoco (Li et al., ICLR 2024) as Warp kernels.

The robot-side reward of CrossLoco is

    r = w_cpd * r_cpd + w_root * r_root + w_tor * r_tor + w_lim * r_lim

with paper weights [w_cpd, w_root, w_tor, w_lim] = [1.0, 1.0, 1e-4, 5.0].
r_cpd (the cycle-consistency / correspondence term) comes from the learned
mappings and is passed in; the other three terms are computed here:

    r_root = exp(-||s_root - s_ref||)        s = [x, y, vx, vy, heading]
    r_tor  = -||tau||                         (legged_gym variant: -||tau||^2)
    r_lim  = -sum_j 1[q_j outside [lo_j, hi_j]]
             (legged_gym soft variant: -sum_j relu(q_j - soft_hi_j) + relu(soft_lo_j - q_j))

Every kernel is launched with ``dim=N`` (one thread per environment) and takes
float32 arrays. The per-environment math lives in ``@wp.func`` helpers that the
single-term kernels and :func:`fused_reward` share, so both paths evaluate the
same operations in the same order.

Non-finite values: the individual terms are written as computed (NaN/inf is
kept so it can be diagnosed); only the weighted total is sanitised, to 0 with
``nonfinite[i] = 1``. The environment is expected to count and reset those envs.
"""

from __future__ import annotations

import math
from typing import Any

import warp as wp

__all__ = [
    "PAPER_WEIGHTS",
    "LIM_HARD",
    "LIM_SOFT",
    "wrap_angle",
    "root_tracking_term",
    "torque_term",
    "joint_limit_term",
    "weighted_sum",
    "store_total",
    "root_tracking_reward",
    "torque_penalty",
    "joint_limit_penalty",
    "weighted_reward",
    "fused_reward",
    "compute_rewards",
]

PAPER_WEIGHTS = (1.0, 1.0, 1e-4, 5.0)
"""CrossLoco's [w_cpd, w_root, w_tor, w_lim]."""

LIM_HARD = 0
"""``mode`` of the joint-limit term: the paper's indicator count."""
LIM_SOFT = 1
"""``mode`` of the joint-limit term: legged_gym's soft-limit distance."""

ROOT_DIM = 5  # [x, y, vx, vy, heading]

TWO_PI = wp.constant(2.0 * math.pi)
PI = wp.constant(math.pi)


# ---------------------------------------------------------------------------
# per-environment math (shared by the single-term and the fused kernels)
# ---------------------------------------------------------------------------


@wp.func
def wrap_angle(a: float):
    """Wrap an angle to [-pi, pi): ``a - 2 pi floor((a + pi) / (2 pi))``. NaN/inf give NaN."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)


@wp.func
def root_tracking_term(root: wp.array2d(dtype=float), root_ref: wp.array2d(dtype=float), i: int):
    """r_root = exp(-||s_root - s_ref||) for env ``i``; the heading error is wrapped first.

    Columns: [x, y, vx, vy, heading]. A NaN anywhere gives NaN.
    """
    dx = root[i, 0] - root_ref[i, 0]
    dy = root[i, 1] - root_ref[i, 1]
    dvx = root[i, 2] - root_ref[i, 2]
    dvy = root[i, 3] - root_ref[i, 3]
    dh = wrap_angle(root[i, 4] - root_ref[i, 4])
    err = wp.sqrt(dx * dx + dy * dy + dvx * dvx + dvy * dvy + dh * dh)
    return wp.exp(-err)


@wp.func
def torque_term(tau: wp.array2d(dtype=float), i: int, squared: int):
    """r_tor = -||tau_i|| (``squared == 0``) or -||tau_i||^2 (``squared != 0``)."""
    s = float(0.0)
    for j in range(tau.shape[1]):
        t = tau[i, j]
        s += t * t
    if squared != 0:
        return -s
    return -wp.sqrt(s)


@wp.func
def joint_limit_term(
    q: wp.array2d(dtype=float),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    soft_ratio: float,
    mode: int,
    i: int,
):
    """r_lim for env ``i``.

    ``mode == 1`` (soft): -sum_j max(0, q_j - soft_hi_j) + max(0, soft_lo_j - q_j), where
    soft_lo/hi = midpoint -/+ soft_ratio * half-range (written as lo + (1 - soft_ratio) * half
    so that soft_ratio == 1 reproduces the hard limits exactly); a NaN q_j makes it NaN.

    Any other ``mode`` (0, hard): -sum_j 1[q_j outside [lo_j, hi_j]]; a value exactly at a limit
    is inside, a NaN q_j is outside.
    """
    r = float(0.0)
    for j in range(q.shape[1]):
        qj = q[i, j]
        lo = lower[j]
        hi = upper[j]
        if mode == 1:
            shrink = (1.0 - soft_ratio) * 0.5 * (hi - lo)
            soft_lo = lo + shrink
            soft_hi = hi - shrink
            if qj > soft_hi:
                r -= qj - soft_hi
            elif qj < soft_lo:
                r -= soft_lo - qj
            elif wp.isnan(qj):
                r = qj
        else:
            # written as "not inside" so that NaN (all comparisons false) counts as a violation
            if not (qj >= lo and qj <= hi):
                r -= 1.0
    return r


@wp.func
def weighted_sum(r_cpd: float, r_root: float, r_tor: float, r_lim: float, weights: wp.vec4):
    """w_cpd r_cpd + w_root r_root + w_tor r_tor + w_lim r_lim (not sanitised)."""
    return weights[0] * r_cpd + weights[1] * r_root + weights[2] * r_tor + weights[3] * r_lim


@wp.func
def store_total(t: float, i: int, total: wp.array(dtype=float), nonfinite: wp.array(dtype=wp.int32)):
    """Write ``t`` to ``total[i]``, or 0 and ``nonfinite[i] = 1`` when ``t`` is NaN/inf."""
    if wp.isfinite(t):
        total[i] = t
        nonfinite[i] = 0
    else:
        total[i] = 0.0
        nonfinite[i] = 1


# ---------------------------------------------------------------------------
# single-term kernels (dim = N)
# ---------------------------------------------------------------------------


@wp.kernel
def root_tracking_reward(
    root: wp.array2d(dtype=float),
    root_ref: wp.array2d(dtype=float),
    out: wp.array(dtype=float),
):
    """r_root = exp(-||s_root - s_ref||), s = [x, y, vx, vy, heading] (CrossLoco, root tracking).

    Euclidean (not squared) norm; the heading difference is wrapped to [-pi, pi] before it enters
    the norm. ``root``/``root_ref``: (N, 5); ``out``: (N,). Launch with ``dim=N``.
    """
    i = wp.tid()
    out[i] = root_tracking_term(root, root_ref, i)


@wp.kernel
def torque_penalty(
    tau: wp.array2d(dtype=float),
    squared: int,
    out: wp.array(dtype=float),
):
    """r_tor = -||tau|| (CrossLoco, ``squared=0``) or -||tau||^2 (legged_gym, ``squared=1``).

    ``tau``: (N, n_dof), 12 for the Aliengo; ``out``: (N,). Launch with ``dim=N``.
    An inf torque gives -inf (caught by :func:`weighted_reward`).
    """
    i = wp.tid()
    out[i] = torque_term(tau, i, squared)


@wp.kernel
def joint_limit_penalty(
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
def weighted_reward(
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
# fused kernel
# ---------------------------------------------------------------------------


@wp.kernel
def fused_reward(
    root: wp.array2d(dtype=float),
    root_ref: wp.array2d(dtype=float),
    tau: wp.array2d(dtype=float),
    q: wp.array2d(dtype=float),
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    soft_ratio: float,
    lim_mode: int,
    tor_squared: int,
    r_cpd: wp.array(dtype=float),
    weights: wp.vec4,
    r_root: wp.array(dtype=float),
    r_tor: wp.array(dtype=float),
    r_lim: wp.array(dtype=float),
    total: wp.array(dtype=float),
    nonfinite: wp.array(dtype=wp.int32),
):
    """All CrossLoco reward terms and their weighted sum in one pass (launch with ``dim=N``).

    r = w_cpd r_cpd + w_root exp(-||s_root - s_ref||) + w_tor (-||tau||) + w_lim r_lim

    Same result as :func:`root_tracking_reward`, :func:`torque_penalty`,
    :func:`joint_limit_penalty` and then :func:`weighted_reward` (it calls the same ``@wp.func``
    helpers), but in one launch: the unfused path writes each term to global memory and
    :func:`weighted_reward` reads all four back, while here each input is read once and the terms
    stay in registers until they are stored. The terms are still written out (raw, for logging);
    ``total``/``nonfinite`` follow :func:`weighted_reward`'s non-finite rule.
    """
    i = wp.tid()
    rr = root_tracking_term(root, root_ref, i)
    rt = torque_term(tau, i, tor_squared)
    rl = joint_limit_term(q, lower, upper, soft_ratio, lim_mode, i)
    r_root[i] = rr
    r_tor[i] = rt
    r_lim[i] = rl
    store_total(weighted_sum(r_cpd[i], rr, rt, rl, weights), i, total, nonfinite)


# ---------------------------------------------------------------------------
# host-side helper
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


def compute_rewards(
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
    """Launch :func:`fused_reward` and return ``{"r_root", "r_tor", "r_lim", "total", "nonfinite"}``.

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
        fused_reward,
        dim=n,
        inputs=[root, root_ref, tau, q, lower, upper, float(soft_ratio), int(lim_mode), int(bool(tor_squared)), r_cpd, w],
        outputs=[out["r_root"], out["r_tor"], out["r_lim"], out["total"], out["nonfinite"]],
        device=device,
    )
    return out
