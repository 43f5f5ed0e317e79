"""Uncertainty of evaluation figures: Student's t intervals over seeds and bootstrap intervals over episodes.

The comparison of methods (:mod:`crossloco.evaluation.compare`) reports each figure as the mean over seeds with a 95% t
interval, mean +- t_{0.975, n-1} s / sqrt(n) (s: the seeds' sample standard deviation), and ACR and RTR also
with a 95% percentile bootstrap interval over episodes.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["t_quantile", "seed_interval", "seed_cell", "bootstrap_groups", "bootstrap_interval", "bootstrap_mean_interval",
           "BOOTSTRAP_RESAMPLES"]

BOOTSTRAP_RESAMPLES = 1000



def _t_abs_cdf(t: float, df: int) -> float:
    """P(|T| <= t) for Student's t with integer ``df`` degrees of freedom, in closed form (Abramowitz & Stegun
    26.7.3-4): with theta = atan(t / sqrt(df)), a finite series in cos^2 theta."""
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 0:  # sin(theta) (1 + 1/2 c2 + 1*3/(2*4) c2^2 + ... up to c2^((df-2)/2))
        term = total = 1.0
        for k in range(1, df // 2):
            term *= (2 * k - 1) / (2 * k) * c2
            total += term
        return s * total
    if df == 1:
        return 2 * theta / math.pi
    c = math.sqrt(c2)  # odd: 2/pi (theta + sin(theta) (cos + 2/3 cos^3 + ... up to cos^(df-2)))
    term = total = c
    for k in range(1, (df - 1) // 2):
        term *= 2 * k / (2 * k + 1) * c2
        total += term
    return 2 / math.pi * (theta + s * total)


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (p in (0.5, 1)) of Student's t with integer ``df`` >= 1, e.g. t_{0.975,1} = 12.706:
    the exact CDF (:func:`_t_abs_cdf`) inverted by bisection (no SciPy)."""
    if not 0.5 < p < 1 or df < 1 or int(df) != df:
        raise ValueError(f"t_quantile needs 0.5 < p < 1 and an integer df >= 1, not p={p}, df={df}")
    target, lo, hi = 2 * p - 1, 0.0, 1.0
    while _t_abs_cdf(hi, int(df)) < target:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_abs_cdf(mid, int(df)) < target else (lo, mid)
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def seed_interval(values, level: float = 0.95) -> tuple[float, float]:
    """Mean over seeds and the half width of its ``level`` t interval, t_{(1+level)/2, n-1} s / sqrt(n) with s
    the sample standard deviation (ddof 1); the half width is NaN for one seed. NaN values are left out."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return float("nan"), float("nan")
    if len(v) == 1:
        return float(v[0]), float("nan")
    return float(v.mean()), t_quantile((1 + level) / 2, len(v) - 1) * float(v.std(ddof=1)) / math.sqrt(len(v))


def seed_cell(values, level: float = 0.95) -> dict:
    """A table cell over seeds, as compare.json and robustness_compare.json hold it: ``{"mean", "ci95"}``, the mean
    of :func:`seed_interval` (None where no value is finite) and its interval's ends (None with fewer than two)."""
    mean, half = seed_interval(values, level)
    ok = math.isfinite(mean)
    return {"mean": mean if ok else None, "ci95": [mean - half, mean + half] if ok and math.isfinite(half) else None}


def bootstrap_groups(groups: list[tuple[np.ndarray, np.ndarray]], resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                     level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of a mean of ratios over groups (the seeds of one method): each group is
    (numerators, denominators) of its items; each resample draws, within every group, as many items as it has (with
    replacement) and takes sum num / sum den; the statistic is the mean of the groups' values, like the mean over
    seeds it brackets. Seeded (``numpy.random.default_rng(seed)``); (nan, nan) without items."""
    groups = [(np.asarray(n, dtype=float), np.asarray(d, dtype=float)) for n, d in groups if len(n)]
    if not groups:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    stat = np.zeros(resamples)
    for num, den in groups:
        idx = rng.integers(0, len(num), size=(resamples, len(num)))
        stat += num[idx].sum(1) / np.maximum(den[idx].sum(1), 1.0)
    stat /= len(groups)
    lo, hi = np.percentile(stat, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_interval(groups: list[list], key: str = "acr_played",
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval over episodes (:class:`crossloco.evaluation.evaluate.EpisodeResult`) of the primary
    (planned-step) mean of ``key``, sum T_i x_i / sum P_i, averaged over ``groups`` (the seeds of one method):
    :func:`bootstrap_groups`."""
    return bootstrap_groups([([getattr(e, key) * e.steps for e in g], [e.planned_steps for e in g]) for g in groups],
                            resamples, seed, level)


def bootstrap_mean_interval(groups: list, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                            level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of plain values (e.g. paired differences, a judge's credits),
    averaged over ``groups`` (the seeds of one method, or one group): :func:`bootstrap_groups` with unit weights."""
    return bootstrap_groups([(g, np.ones(len(g))) for g in groups], resamples, seed, level)
