"""More human motion from the same clips: mirror images and faster or slower copies, for training only.

Falls of the shipped policies came in fast spins and turns that few training clips have (docs/RESULTS.md, "Why the
shipped Aliengo falls"); a mirrored clip turns the other way, a sped-up one turns and walks faster. Both are made
from a :class:`~crossloco.motion.human.HumanClip`'s joints, and every vector the policy sees (p_h, x_h, s̄_root) is
derived again from them, so the copies obey the same conventions as a recorded clip:

* mirror: every joint reflected through the world x-z plane (y -> -y) and the left and right joints swapped, so that
  "left_hand" is again the body's left hand; rotations (xyzw) become (-x, y, -z, w), the reflection of a rotation;
* speed s: the clip played s times as fast (time t of the copy is time s t of the clip), resampled at the policy rate.

Copies are named ``<clip>~mirror``, ``<clip>~x<s>`` and ``<clip>~mirror~x<s>``; they are made of the training split
only (:meth:`crossloco.sim.motion_library.MotionLibrary.from_path`), so no held-out clip reaches training in any form.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .human import HumanClip, resample
from .skeleton import CANONICAL

__all__ = ["mirrored", "time_scaled", "augment", "MIRROR_SUFFIX"]

MIRROR_SUFFIX = "~mirror"
_REFLECT = np.array([1.0, -1.0, 1.0])
# each canonical joint's mirror partner: left_* <-> right_*, the midline joints map to themselves
_PARTNER = np.array([CANONICAL.index(n.replace("left_", "@").replace("right_", "left_").replace("@", "right_"))
                     for n in CANONICAL])


def mirrored(clip: HumanClip) -> HumanClip:
    """The mirror image of ``clip`` (module docstring): the same motion with left and right exchanged."""
    rot = clip.rotations * np.array([-1.0, 1.0, -1.0, 1.0])
    index = None if clip.canonical_index is None else np.asarray(clip.canonical_index)[_PARTNER]
    return dataclasses.replace(clip, name=clip.name + MIRROR_SUFFIX, positions=clip.positions * _REFLECT,
                               rotations=rot, canonical=(clip.canonical * _REFLECT)[:, _PARTNER],
                               canonical_index=index)


def time_scaled(clip: HumanClip, speed: float) -> HumanClip:
    """``clip`` played ``speed`` times as fast, at its own rate (``speed`` > 0; 2 halves its duration)."""
    if not speed > 0:
        raise ValueError(f"a speed scale must be positive, not {speed}")
    t_src = np.arange(clip.num_frames) / (clip.rate_hz * speed)  # when each frame of the clip is shown in the copy
    pos, rot = resample(t_src, clip.positions, clip.rotations, clip.rate_hz)
    if clip.canonical_index is not None:
        canonical = pos[:, clip.canonical_index]
    else:  # joints without a source skeleton (HumanML3D): the canonical joints resampled alike
        identity = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (clip.num_frames, 1, 4))
        canonical, _ = resample(t_src, clip.canonical, identity, clip.rate_hz)
    return dataclasses.replace(clip, name=f"{clip.name}~x{speed:g}", positions=pos, rotations=rot, canonical=canonical)


def augment(clips: list[HumanClip], mirror: bool = False, speeds: tuple[float, ...] = ()) -> list[HumanClip]:
    """``clips`` followed by their copies: with ``mirror`` every clip's mirror image, and for each of ``speeds``
    (besides 1) every clip (and mirror image) at that speed. Clips too short to leave two frames at a speed are
    left out of that speed."""
    base = list(clips) + ([mirrored(c) for c in clips] if mirror else [])
    out = list(base)
    for s in speeds:
        if s == 1:
            continue
        out += [time_scaled(c, s) for c in base if c.duration / s >= 1.0 / c.rate_hz]
    return out
