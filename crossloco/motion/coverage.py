"""What a motion set covers: the ranges of the human's speed, turn rate, pelvis height and pose p_h over every
frame of its training clips, and the quantiles of the first three. A run stores them with its policy
(``motion_ranges``), so a fall on any other motion can be judged inside or outside what the policy trained on, and
by how rare its motion was there (:mod:`crossloco.evaluation.falls`)."""

from __future__ import annotations

import numpy as np

from .clips import TRAIN, clip_names, find_clips, load_clips

__all__ = ["QUANTILE_LEVELS", "frame_motion", "share_at_least", "share_at_most", "training_ranges", "ranges_of_motions"]

# the quantile levels recorded: every 2% between, every 0.1% in the tails, where a fall's motion is rare enough to
# matter (one fast frame sets the range; the share of frames as fast says how often training saw it)
QUANTILE_LEVELS = np.unique(np.concatenate([np.linspace(0.0, 0.01, 11), np.linspace(0.02, 0.98, 49),
                                            np.linspace(0.99, 1.0, 11)])).round(4)


def frame_motion(clip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame of ``clip`` (a :class:`crossloco.motion.human.HumanClip`): the planar root speed [m/s], the yaw
    rate [rad/s, positive to the left] and the pelvis height [m]: what the training ranges and the falls are read
    in."""
    return np.linalg.norm(clip.root_vel[:, :2], axis=1), clip.root_angvel[:, 2], clip.root_pos[:, 2]


def training_ranges(clips, splits) -> dict | None:
    """What the training clips cover, over all their frames: the largest planar root speed [m/s] and |yaw rate|
    [rad/s], the pelvis height's [min, max] [m] and each p_h dimension's min and max, and the quantiles of the
    speed, |yaw rate| and pelvis height at :data:`QUANTILE_LEVELS` (``*_quantiles``), as plain floats and lists (a
    run stores them in its checkpoints and policy files). With no split at all (no clip labelled), every clip
    counts; with every clip held out, None: nothing here says what the policy trained on."""
    train = [c for c, s in zip(clips, splits) if s == TRAIN]
    if not train:
        if any(s is not None for s in splits):
            return None
        train = list(clips)
    speed, yaw, height = (np.concatenate(x) for x in zip(*(frame_motion(c) for c in train)))
    turn = np.abs(yaw)
    p_h = np.concatenate([c.p_h for c in train])
    return {"speed_max": float(speed.max()), "turn_max": float(turn.max()),
            "root_height": [float(height.min()), float(height.max())],
            "p_h_min": p_h.min(axis=0).astype(float).tolist(), "p_h_max": p_h.max(axis=0).astype(float).tolist(),
            **{f"{name}_quantiles": np.quantile(x, QUANTILE_LEVELS).astype(float).tolist()
               for name, x in (("speed", speed), ("turn", turn), ("root_height", height))}}


def share_at_least(quantiles, x: float) -> float:
    """The share of frames whose value is at least ``x``, read off their ``quantiles`` at :data:`QUANTILE_LEVELS`
    (linear between levels: exact to the spacing of the levels, 0.1% in the tails): 0 above the largest frame's."""
    return 1.0 - _cdf(quantiles, x, strict=True)


def share_at_most(quantiles, x: float) -> float:
    """The share of frames whose value is at most ``x`` (as :func:`share_at_least`): 0 below the smallest frame's."""
    return _cdf(quantiles, x, strict=False)


def _cdf(quantiles, x: float, strict: bool) -> float:
    """The share of frames below ``x`` (``strict``) or at most ``x``, from the quantiles; frames tied at one value
    (a clip standing still: many turn rates of exactly 0) count on the side the comparison puts them."""
    q = np.asarray(quantiles, dtype=float)
    # the first quantile at or above x (strict) or above x; the one before it lies below x (at or below)
    hi = int(np.searchsorted(q, x, side="left" if strict else "right"))
    if hi == 0 or hi == len(q):  # before the smallest frame, or past the largest
        return float(hi == len(q))
    lo = hi - 1
    t = (x - q[lo]) / (q[hi] - q[lo]) if q[hi] > q[lo] else 0.0
    return float(QUANTILE_LEVELS[lo] + t * (QUANTILE_LEVELS[hi] - QUANTILE_LEVELS[lo]))


def ranges_of_motions(path, motion_cfg) -> dict:
    """:func:`training_ranges` of the clips under ``path`` that a policy trained on: those named in its
    ``motion_cfg.train_clips`` (a :class:`crossloco.config.MotionConfig`; every clip where none is recorded),
    prepared as its motion library prepares them. A ``ValueError`` names ``path`` if none of them is there."""
    files = find_clips(path)
    names = clip_names(path, files)
    keep = [k for k, n in enumerate(names) if not motion_cfg.train_clips or n in motion_cfg.train_clips]
    if not keep:
        raise ValueError(f"{path}: none of its {len(names)} clips is one of the {len(motion_cfg.train_clips)} the "
                         f"policy trained on (e.g. {motion_cfg.train_clips[0]})")
    clips = load_clips([files[k] for k in keep], motion_cfg.skeleton_map, motion_cfg.rate_hz, motion_cfg.cache_dir,
                       names=[names[k] for k in keep])
    return training_ranges(clips, [TRAIN] * len(clips))
