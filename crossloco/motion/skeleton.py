"""Skeleton maps: which joint of a BVH skeleton is which canonical joint, and the file's units and axes.

Every skeleton is reduced to the same 15 canonical joints (:data:`CANONICAL`), so the rest of the
project never sees source-specific names. Built-in maps cover the skeletons of ``shared/data``
(LaFAN1, Bandai Namco, the CMU MotionBuilder-, 3dsMax- and Daz-friendly conversions) and this
project's synthetic clips; they are detected from joint names. Any other skeleton takes a JSON map::

    {"name": "my-rig", "scale": 0.01, "up": "y", "drop_first_frame": false,
     "joints": {"root": "pelvis", "spine": "spine_02", "head": "head", "left_shoulder": "upperarm_l", ...}}

``scale`` is metres per file unit, ``up`` the file's up axis (``"y"`` or ``"z"``), and
``drop_first_frame`` drops a static reference pose stored as frame 0 (the CMU MotionBuilder- and
Daz-friendly files do this). The arm joints are the shoulder (upper-arm) joint, not the clavicle.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bvh import Motion
from .kinematics import SCALE_CM, SCALE_CMU

__all__ = ["CANONICAL", "SkeletonMap", "SkeletonError", "BUILTIN_MAPS", "detect", "load_map", "resolve"]

CANONICAL = (
    "root", "spine", "head",
    "left_shoulder", "left_elbow", "left_hand", "right_shoulder", "right_elbow", "right_hand",
    "left_hip", "left_knee", "left_foot", "right_hip", "right_knee", "right_foot",
)  # fmt: skip


class SkeletonError(ValueError):
    """A skeleton that no map fits, or a map that does not fit its skeleton."""


@dataclass(frozen=True)
class SkeletonMap:
    name: str
    joints: dict[str, str]  # canonical name -> joint name in the file
    scale: float = SCALE_CM  # metres per file unit
    up: str = "y"
    drop_first_frame: bool = False
    signature: tuple[str, ...] = field(default=())  # extra joint names that tell this skeleton apart

    def missing(self, names) -> list[str]:
        """Canonical joints whose mapped name is not in ``names``, as ``canonical (file name)``."""
        have = set(names)
        return [f"{c} ({self.joints.get(c, '?')})" for c in CANONICAL if self.joints.get(c) not in have]

    def indices(self, motion: Motion) -> np.ndarray:
        """(15,) joint indices of the canonical joints in ``motion``; raises naming what is missing."""
        missing = self.missing(motion.names)
        if missing:
            raise SkeletonError(f"{motion.source}: skeleton map {self.name!r} does not fit, missing {', '.join(missing)}")
        return np.array([motion.names.index(self.joints[c]) for c in CANONICAL])


def _lr(prefix_l: str, prefix_r: str, **parts: str) -> dict[str, str]:
    """Expand ``left_x``/``right_x`` entries from one template with ``{s}`` (side) placeholders."""
    out = {}
    for key, tmpl in parts.items():
        if "{s}" in tmpl:
            out[f"left_{key}"], out[f"right_{key}"] = tmpl.format(s=prefix_l), tmpl.format(s=prefix_r)
        else:
            out[key] = tmpl
    return out


_ARM_LEG_LAFAN = dict(shoulder="{s}Arm", elbow="{s}ForeArm", hand="{s}Hand", hip="{s}UpLeg", knee="{s}Leg", foot="{s}Foot")

BUILTIN_MAPS: dict[str, SkeletonMap] = {
    m.name: m
    for m in [
        SkeletonMap("lafan1", _lr("Left", "Right", root="Hips", spine="Spine1", head="Head", **_ARM_LEG_LAFAN),
                    signature=("Spine2", "LeftToe")),
        SkeletonMap("bandai-namco", _lr("L", "R", root="Hips", spine="Chest", head="Head", shoulder="UpperArm_{s}",
                    elbow="LowerArm_{s}", hand="Hand_{s}", hip="UpperLeg_{s}", knee="LowerLeg_{s}", foot="Foot_{s}"),
                    signature=("joint_Root",)),
        SkeletonMap("cmu-motionbuilder", _lr("Left", "Right", root="Hips", spine="Spine1", head="Head", **_ARM_LEG_LAFAN),
                    scale=SCALE_CMU, drop_first_frame=True, signature=("LHipJoint", "LeftToeBase")),
        SkeletonMap("cmu-3dsmax", _lr("Left", "Right", root="Hips", spine="Chest2", head="Head", shoulder="{s}Shoulder",
                    elbow="{s}Elbow", hand="{s}Wrist", hip="{s}Hip", knee="{s}Knee", foot="{s}Ankle"),
                    scale=SCALE_CMU, signature=("LeftCollar", "lowerback")),
        SkeletonMap("cmu-daz", _lr("l", "r", root="hip", spine="chest", head="head", shoulder="{s}Shldr",
                    elbow="{s}ForeArm", hand="{s}Hand", hip="{s}Thigh", knee="{s}Shin", foot="{s}Foot"),
                    drop_first_frame=True, signature=("abdomen", "lButtock")),
        SkeletonMap("crossloco-synthetic", _lr("Left", "Right", root="Hips", spine="Chest", head="Head", **_ARM_LEG_LAFAN),
                    signature=("LeftToe",)),
    ]
}  # fmt: skip


def detect(motion: Motion) -> SkeletonMap:
    """The built-in map whose joints and signature are all in ``motion`` (the most specific if several).

    Raises :class:`SkeletonError` listing, for the closest map, the canonical joints that were not found.
    """
    names = set(motion.names)
    fits = [m for m in BUILTIN_MAPS.values() if not m.missing(names) and set(m.signature) <= names]
    if fits:
        return max(fits, key=lambda m: len(m.signature))
    closest = min(BUILTIN_MAPS.values(), key=lambda m: len(m.missing(names)))
    raise SkeletonError(
        f"{motion.source}: unknown skeleton ({len(motion.names)} joints, root {motion.names[0]!r}); closest built-in "
        f"map {closest.name!r} lacks {', '.join(closest.missing(names))}. Pass a JSON map with --skeleton-map."
    )


def load_map(path: str | Path) -> SkeletonMap:
    """A :class:`SkeletonMap` from a JSON file (format in the module docstring)."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SkeletonError(f"{path}: cannot read skeleton map: {e}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("joints"), dict):
        raise SkeletonError(f"{path}: a skeleton map is a JSON object with a \"joints\" object")
    joints = raw["joints"]
    missing = [c for c in CANONICAL if c not in joints]
    unknown = sorted(set(joints) - set(CANONICAL))
    if missing or unknown:
        raise SkeletonError(f"{path}: \"joints\" must name exactly {', '.join(CANONICAL)}; missing {missing}, unknown {unknown}")
    up = str(raw.get("up", "y")).lower()
    if up not in ("y", "z"):
        raise SkeletonError(f"{path}: \"up\" must be \"y\" or \"z\", got {up!r}")
    try:
        scale = float(raw.get("scale", SCALE_CM))
    except (TypeError, ValueError):
        raise SkeletonError(f"{path}: \"scale\" must be a number (metres per file unit)") from None
    if not scale > 0:
        raise SkeletonError(f"{path}: \"scale\" must be positive, got {scale}")
    return SkeletonMap(str(raw.get("name", path.stem)), {c: str(joints[c]) for c in CANONICAL}, scale, up,
                       bool(raw.get("drop_first_frame", False)))


def resolve(motion: Motion, skeleton_map: SkeletonMap | str | Path | None = None) -> SkeletonMap:
    """``skeleton_map`` as a :class:`SkeletonMap`: None detects, a built-in name or a JSON path loads."""
    if skeleton_map is None:
        return detect(motion)
    if isinstance(skeleton_map, SkeletonMap):
        return skeleton_map
    if str(skeleton_map) in BUILTIN_MAPS:
        return BUILTIN_MAPS[str(skeleton_map)]
    return load_map(skeleton_map)
