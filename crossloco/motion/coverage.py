"""What a motion set covers: the ranges of the human's speed, turn rate, pelvis height and pose p_h over every
frame of its training clips. A run stores them with its policy (``motion_ranges``), so a fall on any other motion
can be judged inside or outside what the policy trained on (:mod:`crossloco.evaluation.falls`)."""

from __future__ import annotations

import numpy as np

from .clips import TRAIN, clip_names, find_clips, load_clips

__all__ = ["training_ranges", "ranges_of_motions"]


def training_ranges(clips, splits) -> dict | None:
    """What the training clips cover, over all their frames: the largest planar root speed [m/s] and |yaw rate|
    [rad/s], the pelvis height's [min, max] [m] and each p_h dimension's min and max, as plain floats and lists (a
    run stores them in its checkpoints and policy files). With no split at all (no clip labelled), every clip
    counts; with every clip held out, None: nothing here says what the policy trained on."""
    train = [c for c, s in zip(clips, splits) if s == TRAIN]
    if not train:
        if any(s is not None for s in splits):
            return None
        train = list(clips)
    speed = np.concatenate([np.linalg.norm(c.root_vel[:, :2], axis=1) for c in train])
    turn = np.concatenate([np.abs(c.root_angvel[:, 2]) for c in train])
    height = np.concatenate([c.root_pos[:, 2] for c in train])
    p_h = np.concatenate([c.p_h for c in train])
    return {"speed_max": float(speed.max()), "turn_max": float(turn.max()),
            "root_height": [float(height.min()), float(height.max())],
            "p_h_min": p_h.min(axis=0).astype(float).tolist(), "p_h_max": p_h.max(axis=0).astype(float).tolist()}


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
