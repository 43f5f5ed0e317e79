"""DIV, the diversity of the robot's motion (paper Sec. 5.2), two ways.

The paper (after Shafir et al. 2023 and Guo et al.): from the generated motions, two subsets of the same size S_d
are drawn at random, and

    DIV = 1/S_d sum_{i=1}^{S_d} ||Psi(s^r_i) - Psi(s'^r_i)||,

Psi(s^r) the features of a robot state: "robot root velocity and joint pose". Here Psi(s_r) = [root linear
velocity (3, heading frame, m/s), joint angles (12, rad)] of one policy step, in raw units, so DIV has the units
of its features (a pool of one repeated state scores 0).

:func:`diversity`, the pooled DIV (``DIV`` in every summary): the pool is every played step of every evaluated
episode (all clips, locomotion or not, whatever their length); the two subsets of S_d = 300 steps are disjoint
(drawn together without replacement); ``repeats`` seeded draws, mean +- s.d.

:func:`window_diversity`, DIV as the authors compute it (``DIV_windows``). Their released code
(EasyPaperSniper/CrossLoco, the Isaac Gym version, ``CrossLoco/utils/eval.py``, ``evaluate_diversity``) pools the
per-step features of five fixed windows of 300 frames, one saved robot rollout each, cut from LaFAN1 locomotion
takes by hand (jumps1_subject1 from frame 180, run2_subject4 from 1000, walk2_subject3 from 200, walk3_subject3
from 2100 and from 4550; one human frame per 50 Hz policy step, so 300 steps = 6 s), and draws S_d = 500 pairs:
each subset without replacement, the two independently of each other (a step may be in both, and pair with
itself), one unseeded draw, mean distance. (The file that writes those features is not in the repository; the
paper names root velocity and joint pose.) The features stay per step: their windows choose which steps enter the
pool, they are not summarised into one feature per window as in Guo et al.'s and Shafir et al.'s learned motion
features. Here, from the played steps of each episode:

* a window is ``window_steps`` (300) consecutive played steps, cut from the episode's first step with stride
  ``window_steps`` (no overlap); the remainder shorter than a window is dropped, and an episode shorter than one
  window (a short clip, or a fall before 6 s) gives none, as the authors' windows are whole 300-frame segments;
* only locomotion windows: those whose s̄_root moves at ``min_speed`` (0.2 m/s, the evaluation's locomotion
  threshold) or more on average over the window, where the authors chose walking, running and jumping takes;
* the pool is every step of those windows, M = n_windows x window_steps; S_d = min(500, M); subsets i and j, each
  drawn without replacement, independently, so that E[DIV] = 1/M^2 sum_{a, b} ||Psi_a - Psi_b|| (self pairs
  included) exactly;
* ``repeats`` seeded draws, mean +- s.d. over the draws, like the pooled DIV (the authors report one draw, and
  half the s.d. of its 500 distances).

Where the two differ: the pooled DIV also counts standing, turning-in-place and dancing clips, short clips and
the steps before a fall, and draws disjoint subsets of 300; DIV_windows counts only whole 6 s windows of
locomotion, and draws 500 pairs as the authors do. Neither is the paper's number: their features' units and their
motions are not these.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from crossloco.config import LOCOMOTION_SPEED

__all__ = ["diversity", "window_diversity", "locomotion_windows", "WindowDIV", "DIV_SUBSET", "WINDOW_STEPS",
           "WINDOW_PAIRS"]

DIV_SUBSET = 300  # the pooled DIV's S_d (Guo et al. use 200, Shafir et al. 300)
WINDOW_STEPS = 300  # the authors' windows: 300 frames, one per 50 Hz policy step (6 s)
WINDOW_PAIRS = 500  # the authors' S_d (evaluate_diversity's diversity_times)


def diversity(features: np.ndarray, subset: int | None = None, repeats: int = 10, seed: int = 0):
    """The pooled DIV (Sec. 5.2) of a pool of features Psi (M, D), in their own units: two disjoint random subsets
    of S_d = ``subset`` rows, DIV = 1/S_d sum_i ||Psi_i - Psi'_i||, over ``repeats`` draws.
    Returns ``(mean, std, S_d)``; ``(nan, nan, 0)`` for a pool of fewer than 2."""
    m = len(features)
    if m < 2:
        return float("nan"), float("nan"), 0
    subset = min(subset or DIV_SUBSET, m // 2)
    f = np.asarray(features, dtype=np.float64)
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(repeats):
        idx = rng.choice(m, size=2 * subset, replace=False)
        vals.append(np.linalg.norm(f[idx[:subset]] - f[idx[subset:]], axis=1).mean())
    return float(np.mean(vals)), float(np.std(vals)), subset


class WindowDIV(NamedTuple):
    """:func:`window_diversity`'s result: DIV's mean and s.d. over the draws, S_d, and the windows pooled."""

    mean: float
    std: float
    pairs: int  # S_d, 0 where no pool
    windows: int


def locomotion_windows(features: Sequence[np.ndarray], window_steps: int = WINDOW_STEPS,
                       reference_speed: Sequence[np.ndarray] | None = None,
                       min_speed: float = LOCOMOTION_SPEED) -> list[np.ndarray]:
    """The windows of :func:`window_diversity`, each (window_steps, D): per episode (``features[i]``, (T_i, D), its
    played steps), steps [k L, (k + 1) L) for k < T_i // L, L = ``window_steps``. With ``reference_speed`` (per
    episode, s̄_root's planar speed at each step, (T_i,)), only the windows where its mean is ``min_speed`` or more;
    None keeps every window."""
    if window_steps < 1:
        raise ValueError(f"window_steps must be at least 1, got {window_steps}")
    if reference_speed is not None and len(reference_speed) != len(features):
        raise ValueError(f"{len(reference_speed)} reference speeds for {len(features)} episodes")
    out = []
    for i, f in enumerate(features):
        f = np.asarray(f, dtype=np.float64)
        for k in range(len(f) // window_steps):
            cut = slice(k * window_steps, (k + 1) * window_steps)
            if reference_speed is None or np.mean(np.asarray(reference_speed[i])[cut]) >= min_speed:
                out.append(f[cut])
    return out


def window_diversity(features: Sequence[np.ndarray], window_steps: int = WINDOW_STEPS, pairs: int = WINDOW_PAIRS,
                     reference_speed: Sequence[np.ndarray] | None = None, min_speed: float = LOCOMOTION_SPEED,
                     repeats: int = 10, seed: int = 0) -> WindowDIV:
    """DIV as the authors compute it (module docstring): the per-step features of the locomotion windows
    (:func:`locomotion_windows`) pooled, Psi (M, D); S_d = min(``pairs``, M); per draw, index subsets i and j of
    S_d each drawn without replacement and independently of each other, and

        DIV = 1/S_d sum_{k=1}^{S_d} ||Psi_{i_k} - Psi_{j_k}||,

    mean and s.d. over ``repeats`` seeded draws. ``(nan, nan, 0, windows)`` where the pool has fewer than 2 steps
    (no window: every episode shorter than ``window_steps``, or none of locomotion)."""
    kept = locomotion_windows(features, window_steps, reference_speed, min_speed)
    if not kept or len(kept) * window_steps < 2:
        return WindowDIV(float("nan"), float("nan"), 0, len(kept))
    pool = np.concatenate(kept)
    m = len(pool)
    s_d = min(pairs, m)
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(repeats):
        i = rng.choice(m, size=s_d, replace=False)
        j = rng.choice(m, size=s_d, replace=False)  # apart from i: the two subsets may share steps
        vals.append(np.linalg.norm(pool[i] - pool[j], axis=1).mean())
    return WindowDIV(float(np.mean(vals)), float(np.std(vals)), s_d, len(kept))
