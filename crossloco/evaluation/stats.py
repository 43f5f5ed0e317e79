"""Uncertainty of evaluation figures: Student's t intervals over seeds and bootstrap intervals over clips.

The comparison of methods (:mod:`crossloco.evaluation.compare`) reports each figure as the mean over seeds with a 95% t
interval, mean +- t_{0.975, n-1} s / sqrt(n) (s: the seeds' sample standard deviation), and ACR and RTR also
with a 95% percentile bootstrap interval over clips (:func:`bootstrap_groups`): an evaluation plays ``--episodes``
episodes of each clip (4 in docs/RESULTS.md's runs), which are not independent, so the resampled unit is the clip, all its
episodes drawn together (numerator sum_i T_i x_i and denominator sum_i P_i over them), and the seeds of one method
draw the same clips in each resample. The paired differences against a baseline resample clips too
(:func:`bootstrap_mean_interval` with clip labels); the correct-rate stand-in's credits carry no clip and are
resampled trial by trial.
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


def _clip_sums(num: np.ndarray, den: np.ndarray, clips) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One group's items aggregated into its resampled units: with ``clips`` (one label per item), per clip c
    N_c = sum_{i in c} num_i and D_c = sum_{i in c} den_i, clips in sorted label order, and the labels; without,
    every item is a unit of its own (labels None)."""
    if clips is None:
        return num, den, None
    labels = np.asarray(clips)
    if labels.shape != num.shape:
        raise ValueError(f"bootstrap: {len(labels)} clip labels for {len(num)} values")
    names, inv = np.unique(labels, return_inverse=True)
    return (np.bincount(inv, weights=num, minlength=len(names)), np.bincount(inv, weights=den, minlength=len(names)),
            names)


def bootstrap_groups(groups: list[tuple], resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                     level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of a mean over groups (the seeds of one method) of ratios, resampling clips.

    Each group g is ``(numerators, denominators)`` or ``(numerators, denominators, clips)`` of its items (episodes),
    ``clips`` one label per item. The resampled unit is the clip: a clip's items become one unit with
    N_gc = sum_{i in c} num_i and D_gc = sum_{i in c} den_i (:func:`_clip_sums`); without labels (``clips`` None, or a
    2-tuple) each item is a unit of its own. One resample draws, within every group, as many units as it has, with
    replacement (indices j_1..j_C), and takes R*_g = sum_k N_{g,j_k} / max(sum_k D_{g,j_k}, 1); the statistic is
    the mean over groups (1/G) sum_g R*_g, like the mean over seeds it brackets; the interval is its
    (1 - level)/2 and (1 + level)/2 quantiles over ``resamples`` resamples.

    Seeds are paired: when every group is labelled and holds the same clips, one resample draws the same clip
    indices for every group (a clip in, or out, for all seeds at once), so the interval reflects the spread of
    the clips, not independent redraws per seed; otherwise each group draws its own. Seeded
    (``numpy.random.default_rng(seed)``); (nan, nan) without items. Groups without items are left out."""
    units = [_clip_sums(np.asarray(g[0], dtype=float), np.asarray(g[1], dtype=float), g[2] if len(g) > 2 else None)
             for g in groups if len(g[0])]
    if not units:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    names = units[0][2]
    paired = names is not None and all(u[2] is not None and np.array_equal(u[2], names) for u in units)
    shared = rng.integers(0, len(names), size=(resamples, len(names))) if paired else None
    stat = np.zeros(resamples)
    for num, den, _ in units:
        idx = shared if paired else rng.integers(0, len(num), size=(resamples, len(num)))
        stat += num[idx].sum(1) / np.maximum(den[idx].sum(1), 1.0)
    stat /= len(units)
    lo, hi = np.percentile(stat, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_interval(groups: list[list], key: str = "acr_played",
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval over clips of the primary (planned-step) mean of ``key``, sum_i T_i x_i /
    sum_i P_i over the episodes (:class:`crossloco.evaluation.evaluate.EpisodeResult`: T_i = ``steps``, P_i =
    ``planned_steps``, x_i = ``key``), averaged over ``groups`` (the seeds of one method): :func:`bootstrap_groups`
    with each clip's episodes one unit (numerator sum T_i x_i, denominator sum P_i over the clip's episodes), the
    same clips drawn for every seed when the seeds hold the same clips."""
    return bootstrap_groups([([getattr(e, key) * e.steps for e in g], [e.planned_steps for e in g], [e.clip for e in g])
                             for g in groups], resamples, seed, level)


def bootstrap_mean_interval(groups: list, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                            level: float = 0.95, clips: list | None = None) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of plain values (e.g. paired differences, a judge's credits),
    averaged over ``groups`` (the seeds of one method, or one group): :func:`bootstrap_groups` with unit weights,
    so each resample's value of a group is its mean over the drawn values. With ``clips`` (per group, one clip
    label per value) the clip is the resampled unit, numerator sum_{i in c} v_i and denominator n_c (its count of
    values), so a resample's value is the mean over the drawn clips' values; paired over groups like
    :func:`bootstrap_interval`. Without, every value is resampled on its own (the correct-rate credits)."""
    if clips is not None and len(clips) != len(groups):
        raise ValueError(f"bootstrap_mean_interval: clip labels for {len(clips)} groups, values for {len(groups)}")
    return bootstrap_groups([(g, np.ones(len(g)), None if clips is None else clips[k]) for k, g in enumerate(groups)],
                            resamples, seed, level)
