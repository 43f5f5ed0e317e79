"""How the robot's root follows the human's over time, with no learned model: motion following (MF).

ACR needs a mapper to say whether a robot pose corresponds to a human pose, and each method's own mappers are part
of what it trained. MF asks only whether the robot moves when, where and how fast the human does. Per played step,
:class:`~crossloco.evaluation.evaluate.Evaluation` records three root signals of the robot and of s̄_root (the
human's scaled root trajectory, which RTR tracks): forward and lateral velocity, each in its own heading frame
[m/s], and heading rate [rad/s] (``Evaluation.follow``, :data:`~crossloco.evaluation.evaluate.FOLLOW_COLUMNS`).
Per channel c, Lin's concordance correlation coefficient over the pooled played steps of a set of episodes:

    CCC_c = 2 cov(x, y) / (var x + var y + (mean x - mean y)^2),    x the robot's signal, y the human's

1 when the robot's signal equals the human's; 0 when it is unrelated to it (a robot that stands still, or walks one
gait whatever the human does); below 0 when it moves against it. Unlike a correlation, it also falls when the robot
moves at another scale (too slowly) or with an offset. MF is the mean of the three channels' CCC. The steps of all
episodes are pooled, so walking on the walking clips and standing on the standing ones counts as following, as
do the speed changes within a clip. Falls: only the played steps count (upright is reported beside it).

Intervals: a percentile bootstrap over clips (every episode of a drawn clip enters), since the episodes of one
clip are not independent. Each episode is reduced to its sufficient statistics (:func:`episode_moments`), so a
resample costs a sum, not a pass over the steps.
"""

from __future__ import annotations

import math

import numpy as np

from .stats import BOOTSTRAP_RESAMPLES

__all__ = ["FOLLOW_CHANNELS", "concordance", "episode_moments", "following", "following_by_split"]

FOLLOW_CHANNELS = ("forward", "lateral", "heading_rate")  # robot column c pairs with human column c + 3

_N, _SX, _SY, _SXX, _SYY, _SXY = range(6)  # the moments of one channel: count, sums, sums of squares, cross sum


def episode_moments(signals: np.ndarray) -> np.ndarray:
    """(3, 6) float64: per channel, [n, sum x, sum y, sum x^2, sum y^2, sum x y] of one episode's (T, 6) signals."""
    s = np.asarray(signals, dtype=np.float64).reshape(-1, 6)
    x, y = s[:, :3], s[:, 3:]
    return np.stack([np.full(3, len(s), dtype=np.float64), x.sum(0), y.sum(0), (x * x).sum(0), (y * y).sum(0),
                     (x * y).sum(0)], axis=1)


def concordance(moments: np.ndarray) -> np.ndarray:
    """CCC (..., 3) from pooled moments (..., 3, 6) (population moments, as Lin's estimator); NaN where the
    pool is empty or both signals are constant and equal (0/0)."""
    m = np.asarray(moments, dtype=np.float64)
    n = m[..., _N]
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = m[..., _SX] / n, m[..., _SY] / n
        vx, vy = m[..., _SXX] / n - mx**2, m[..., _SYY] / n - my**2
        cov = m[..., _SXY] / n - mx * my
        return 2 * cov / (vx + vy + (mx - my) ** 2)


def following(follow: list[np.ndarray], clips: list[str], resamples: int = BOOTSTRAP_RESAMPLES,
              seed: int = 0) -> dict:
    """MF and its channels over episodes with root signals ``follow`` (each (T, 6)) from ``clips`` (one name per
    episode): ``{"MF", "MF_bootstrap95", "forward", "lateral", "heading_rate", "steps"}``; None where there are no
    steps. The interval resamples clips with replacement (:data:`BOOTSTRAP_RESAMPLES`, seeded)."""
    if len(follow) != len(clips):
        raise ValueError(f"{len(follow)} episodes of root signals but {len(clips)} clip names")
    names = list(dict.fromkeys(clips))
    per_clip = np.zeros((len(names), 3, 6))
    for sig, clip in zip(follow, clips):
        per_clip[names.index(clip)] += episode_moments(sig)
    steps = int(per_clip[:, 0, _N].sum()) if len(names) else 0
    if steps == 0:
        return {"MF": None, "MF_bootstrap95": None, **{c: None for c in FOLLOW_CHANNELS}, "steps": 0}
    ccc = concordance(per_clip.sum(0))
    draws = np.random.default_rng(seed).integers(0, len(names), size=(resamples, len(names)))
    mf_draws = np.nanmean(concordance(per_clip[draws].sum(1)), axis=-1) if len(names) > 1 else np.full(1, np.nanmean(ccc))
    lo, hi = np.nanpercentile(mf_draws, [2.5, 97.5])
    finite = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731  (JSON has no NaN)
    return {"MF": finite(np.nanmean(ccc)) if np.isfinite(ccc).any() else None,
            "MF_bootstrap95": [float(lo), float(hi)], **{c: finite(v) for c, v in zip(FOLLOW_CHANNELS, ccc)},
            "steps": steps}


def following_by_split(ev, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> dict:
    """:func:`following` of an :class:`~crossloco.evaluation.evaluate.Evaluation` over all its episodes ("all") and
    per split; {} for an evaluation without root signals (a report written before they were recorded)."""
    if len(ev.follow) != len(ev.episodes):
        return {}
    out = {"all": following(ev.follow, [e.clip for e in ev.episodes], resamples, seed)}
    for name in ev.split_names():
        idx = [i for i, e in enumerate(ev.episodes) if e.split == name]
        out[name] = following([ev.follow[i] for i in idx], [ev.episodes[i].clip for i in idx], resamples, seed)
    return out
