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

The kernel is launched with ``dim=N`` (one thread per environment) and takes float32 arrays. The
per-environment math lives in ``@wp.func`` helpers, one per term, so that the single-term kernels the tests
check them with (tests/reference_kernels.py) evaluate the same operations in the same order as
:func:`fused_reward`.

Non-finite values: the individual terms are written as computed (NaN/inf is
kept so it can be diagnosed); only the weighted total is sanitised, to 0 with
``nonfinite[i] = 1``. The environment is expected to count and reset those envs.
"""

import warp as wp

from .common import wrap_angle

__all__ = [
    "root_tracking_term",
    "torque_term",
    "joint_limit_term",
    "weighted_sum",
    "store_total",
    "fused_reward",
]


# ---------------------------------------------------------------------------
# per-environment math (one helper per term)
# ---------------------------------------------------------------------------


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

    ``lim_mode``: 0 the paper's hard count, 1 legged_gym's soft limits (``soft_ratio``); ``tor_squared``:
    0 -||tau||, 1 -||tau||^2; ``weights = (w_cpd, w_root, w_tor, w_lim)``.

    Bit-identical to the single-term kernels of tests/reference_kernels.py run one after another (it
    calls the same ``@wp.func`` helpers), but in one launch: the unfused path writes each term to
    global memory and its weighted sum reads all four back, while here each input is read once and
    the terms stay in registers until they are stored. The terms are still written out (raw, for
    logging). A non-finite total (any term NaN/inf, even with a zero weight, or overflow) is written
    as 0 with ``nonfinite[i] = 1``; otherwise ``nonfinite[i] = 0``.
    """
    i = wp.tid()
    rr = root_tracking_term(root, root_ref, i)
    rt = torque_term(tau, i, tor_squared)
    rl = joint_limit_term(q, lower, upper, soft_ratio, lim_mode, i)
    r_root[i] = rr
    r_tor[i] = rt
    r_lim[i] = rl
    store_total(weighted_sum(r_cpd[i], rr, rt, rl, weights), i, total, nonfinite)

