"""HumanML3D-format joint positions: the output of common text-to-motion models, as a :class:`HumanClip`.

Format (what ``new_joints/*.npy`` of HumanML3D holds and what MDM / T2M-GPT / MoMask-style models emit
after ``recover_from_ric``): an ``(F, 22, 3)`` float array of world joint positions, 20 fps, Y-up, metres,
the body facing +Z in its first frame with its left towards +X, the floor at about y = 0. Also accepted:
``(1, F, 22, 3)`` (a batch of one) and ``(F, 66)`` (flattened joints). Anything else, a pickled object
(MDM's ``results.npy`` is a dict: take one sample ``motion[i].transpose(2, 0, 1)``) or the 263-dim
feature vectors (``new_joint_vecs``: convert them with ``recover_from_ric`` first) is an error naming
the file and the shape.

Joint order (SMPL's first 22 joints), checked against HumanML3D's own code,
``EricGuo5513/HumanML3D`` ``src/humanml3d_utils/core/skeletons.py`` (= ``paramUtil.py``)::

    t2m_kinematic_chain = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15],
                           [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]]

(right leg, left leg, spine to head, right arm, left arm) with ``t2m_raw_offsets`` giving joint 1 the
direction +X and joint 2 -X (left hip / right hip: left is +X) and joints 10/11 (the feet) +Z
(forward); ``raw_pose_processing.py`` samples AMASS at ``ex_fps = 20``. :data:`SMPL22_PARENTS` is
that tree (each chain's previous joint is the parent, as HumanML3D's ``Skeleton`` builds it).

Mapping onto :data:`crossloco.motion.skeleton.CANONICAL` (:data:`CANONICAL_FROM_SMPL22`): root = pelvis,
hips / knees = hip / knee joints, feet = **ankles** (7/8, like every BVH map here, whose foot joint is
the ankle), shoulders = the shoulder joints 16/17 (not the collars), elbows 18/19, hands = wrists
20/21, head = head, spine = **spine3** (9). spine3 is the joint the neck and both collars hang from,
i.e. the same place as ``Chest`` of the synthetic and Bandai Namco rigs; it is also the farthest spine
joint from the pelvis, so the pelvis frame's up vector (spine - root, :func:`crossloco.motion.human.pelvis_frame`)
has the longest baseline. spine2 would tilt the frame slightly less when the chest bends, but only
``spine - root``'s direction is used, and for the synthetic clips spine3 reproduces the BVH exactly.

Loading (:func:`load_humanml3d`): Y-up -> Z-up with :func:`crossloco.motion.kinematics.to_z_up_metres` (``(x, y, z)
-> (x, -z, y)``, a proper rotation; scale 1, the file is already in metres), then linear resampling to
``rate_hz``. Heights are kept as given (HumanML3D puts the lowest joint of the clip on the floor; a
model's output may float a little): nothing is lifted or lowered. The format has no rotations, so every
joint's rotation is the identity (``(0, 0, 0, 1)`` xyzw); nothing downstream reads them except previews.

:func:`humanml3d_from_bvh` turns one of this project's synthetic BVH clips into such an array (no
external model needed), :func:`write_humanml3d` writes one atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .bvh import MAX_CLIP_S, load_bvh
from .human import HumanClip, resample
from .kinematics import Y_UP_TO_Z_UP, forward_kinematics, to_z_up_metres
from .skeleton import CANONICAL

__all__ = [
    "SMPL22",
    "SMPL22_PARENTS",
    "CANONICAL_FROM_SMPL22",
    "CANONICAL_INDEX",
    "HUMANML3D_FPS",
    "SKELETON_NAME",
    "load_humanml3d",
    "as_joints",
    "write_humanml3d",
    "humanml3d_from_bvh",
]

HUMANML3D_FPS = 20.0
SKELETON_NAME = "humanml3d"
MAX_NPY_BYTES = 256 * 2**20  # an hour at 20 fps is 38 MB of float64 joints

SMPL22 = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip

_CHAINS = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15], [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]]


def _parents() -> np.ndarray:
    p = np.full(len(SMPL22), -1, dtype=np.int64)
    for chain in _CHAINS:
        for a, b in zip(chain[:-1], chain[1:]):
            p[b] = a
    return p


#: (22,) parent of each SMPL22 joint, -1 for the pelvis (from HumanML3D's ``t2m_kinematic_chain``)
SMPL22_PARENTS = _parents()

#: canonical joint -> SMPL22 joint name (see the module docstring for the choices)
CANONICAL_FROM_SMPL22: dict[str, str] = {
    "root": "pelvis", "spine": "spine3", "head": "head",
    "left_shoulder": "left_shoulder", "left_elbow": "left_elbow", "left_hand": "left_wrist",
    "right_shoulder": "right_shoulder", "right_elbow": "right_elbow", "right_hand": "right_wrist",
    "left_hip": "left_hip", "left_knee": "left_knee", "left_foot": "left_ankle",
    "right_hip": "right_hip", "right_knee": "right_knee", "right_foot": "right_ankle",
}  # fmt: skip

#: (15,) SMPL22 index of each canonical joint, in CANONICAL order
CANONICAL_INDEX = np.array([SMPL22.index(CANONICAL_FROM_SMPL22[c]) for c in CANONICAL], dtype=np.int64)

# Z-up -> Y-up, the inverse of Y_UP_TO_Z_UP: (x, y, z) -> (x, z, -y)
_Z_UP_TO_Y_UP = Y_UP_TO_Z_UP.T


def as_joints(arr, source: str | Path = "array") -> np.ndarray:
    """(F, 22, 3) float64 from an (F, 22, 3), (1, F, 22, 3) or (F, 66) array; errors name ``source``."""
    a = np.asarray(arr)
    shape = tuple(a.shape)
    if a.dtype == object or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{source}: HumanML3D joints must be a numeric array, got dtype {a.dtype} shape {shape}")
    if a.ndim == 4 and shape[0] == 1 and shape[2:] == (22, 3):
        a = a[0]
    elif a.ndim == 2 and shape[1] == 66:
        a = a.reshape(shape[0], 22, 3)
    elif not (a.ndim == 3 and shape[1:] == (22, 3)):
        hint = ""
        if shape[-1:] == (263,):
            hint = " (263-dim HumanML3D feature vectors: convert them with recover_from_ric first)"
        raise ValueError(f"{source}: expected HumanML3D joint positions of shape (F, 22, 3), (1, F, 22, 3) or (F, 66), "
                         f"got shape {shape}{hint}")
    a = a.astype(np.float64)
    if a.shape[0] < 2:
        raise ValueError(f"{source}: a clip needs at least 2 frames of motion, got {a.shape[0]}")
    bad = ~np.isfinite(a).all(axis=(1, 2))
    if bad.any():
        f = int(np.argmax(bad))
        raise ValueError(f"{source}: non-finite joint positions (NaN or inf) from frame {f} on "
                         f"({int(bad.sum())} of {a.shape[0]} frames bad)")
    return a


def _read_npy(path: Path) -> np.ndarray:
    """The array of a ``.npy`` file, its header checked before anything is allocated: a header may claim any shape
    (np.load would allocate what (1e11, 22, 3) needs), so its size must be the bytes the file holds."""
    import io

    from numpy.lib import format as npy

    from crossloco.core.io import read_bounded

    try:
        data = read_bounded(path, MAX_NPY_BYTES, "a HumanML3D .npy file")
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror or e})") from None
    f = io.BytesIO(data)
    try:
        version = npy.read_magic(f)
        read_header = {(1, 0): npy.read_array_header_1_0, (2, 0): npy.read_array_header_2_0}.get(version)
        if read_header is None:
            raise ValueError(f"unsupported .npy format version {version}")
        shape, fortran, dtype = read_header(f)
    except (ValueError, SyntaxError, TypeError) as e:
        raise ValueError(f"{path}: cannot read as .npy: {e}") from None
    if dtype.hasobject:
        raise ValueError(f"{path}: holds a pickled object, not a HumanML3D joint array (MDM's results.npy is a "
                         "dict: save one sample motion[i].transpose(2, 0, 1) as (F, 22, 3))")
    count = int(np.prod(shape, dtype=object))  # Python ints: a claimed shape may overflow int64
    if count * dtype.itemsize != len(data) - f.tell():
        raise ValueError(f"{path}: its header claims shape {tuple(shape)} ({count * dtype.itemsize} bytes of data) "
                         f"but it holds {len(data) - f.tell()}: truncated or not a .npy file")
    try:
        return np.frombuffer(data, dtype, count, offset=f.tell()).reshape(shape, order="F" if fortran else "C")
    except ValueError as e:  # a zero-size dtype, say
        raise ValueError(f"{path}: cannot read as .npy: {e}") from None


def load_humanml3d(path: str | Path, rate_hz: float = 50.0, fps: float = HUMANML3D_FPS, up: str = "y") -> HumanClip:
    """A HumanML3D joint-position ``.npy`` as a :class:`HumanClip` at ``rate_hz`` (Z-up metres).

    ``fps`` is the file's frame rate (HumanML3D: 20), ``up`` its up axis (``"y"``; ``"z"`` for arrays
    already Z-up, taken as they are). Heights are not changed. Errors name the file.
    """
    path = Path(path)
    if not path.exists():  # a device or FIFO is there, and refused in one line by the bounded read
        raise FileNotFoundError(f"{path}: no such HumanML3D file")
    if not fps > 0:
        raise ValueError(f"{path}: fps must be positive, got {fps}")
    up = str(up).lower()
    if up not in ("y", "z"):
        raise ValueError(f"{path}: up must be \"y\" or \"z\", got {up!r}")
    pos = as_joints(_read_npy(path), path)
    if (pos.shape[0] - 1) / fps > MAX_CLIP_S:  # resampling allocates by duration
        raise ValueError(f"{path}: {pos.shape[0]} frames at {fps:g} fps are {(pos.shape[0] - 1) / fps / 3600:.3g} hours; "
                         f"a clip may be at most {MAX_CLIP_S / 3600:g} hour long (cut it into shorter clips)")
    if up == "y":
        pos, _ = to_z_up_metres(pos, None, scale=1.0)
    F, J = pos.shape[:2]
    quat = np.zeros((F, J, 4))
    quat[..., 3] = 1.0
    t_src = np.arange(F) / float(fps)
    pos, quat = resample(t_src, pos, quat, rate_hz)
    return HumanClip(path.stem, str(path), SKELETON_NAME, float(rate_hz), float(fps), list(SMPL22),
                     SMPL22_PARENTS.copy(), pos, quat, pos[:, CANONICAL_INDEX], CANONICAL_INDEX.copy())


def _resample_positions(pos: np.ndarray, fps_src: float, fps_dst: float) -> np.ndarray:
    quat = np.zeros(pos.shape[:2] + (4,))
    quat[..., 3] = 1.0
    out, _ = resample(np.arange(len(pos)) / fps_src, pos, quat, fps_dst)
    return out


def write_humanml3d(clip_or_positions, path: str | Path) -> Path:
    """Write an (F, 22, 3) float32 Y-up 20 fps HumanML3D array to ``path`` atomically.

    ``clip_or_positions``: a :class:`HumanClip` on the SMPL22 skeleton (e.g. from :func:`load_humanml3d`;
    converted back to Y-up and resampled to 20 fps), or an array in the file's own convention (Y-up,
    20 fps; any accepted shape), written as (F, 22, 3).
    """
    from crossloco.core.io import atomic_output

    path = Path(path)
    if isinstance(clip_or_positions, HumanClip):
        clip = clip_or_positions
        if list(clip.names) != list(SMPL22):
            raise ValueError(f"{clip.source}: only a clip on the SMPL22 skeleton can be written as HumanML3D "
                             f"(this one is {clip.skeleton!r}, {len(clip.names)} joints)")
        pos = _resample_positions(np.asarray(clip.positions, np.float64), clip.rate_hz, HUMANML3D_FPS) @ _Z_UP_TO_Y_UP.T
    else:
        pos = as_joints(clip_or_positions, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:  # a file object: np.save adds no ".npy" to the temp name
            np.save(f, pos.astype(np.float32))
    return path


# synthetic rig (crossloco.motion.synth_rig) -> SMPL22; spine1/spine2 are points along Spine -> Chest (below)
_FROM_SYNTH = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "left_knee": "LeftLeg",
    "right_knee": "RightLeg", "left_ankle": "LeftFoot", "right_ankle": "RightFoot", "spine3": "Chest",
    "left_foot": "LeftToe", "right_foot": "RightToe", "neck": "Neck", "left_collar": "LeftShoulder",
    "right_collar": "RightShoulder", "head": "Head", "left_shoulder": "LeftArm", "right_shoulder": "RightArm",
    "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
}  # fmt: skip
#: fraction of the way from Spine to Chest: SMPL's spine1 sits ~0.1 m above the pelvis (the synthetic
#: Spine is 0.09 m), spine2 ~0.14 m above spine1 and spine3 ~0.06 m above spine2
_SPINE1, _SPINE2 = 0.0, 0.7


def humanml3d_from_bvh(path: str | Path, scale: float = 0.01) -> np.ndarray:
    """(F, 22, 3) HumanML3D-format joints (Y-up metres, 20 fps) from one of this project's synthetic BVH clips.

    Joints are picked from the rig (pelvis = Hips, hips = UpLeg, knees = Leg, ankles = Foot, feet = Toe,
    neck = Neck, head = Head, collars = Shoulder, shoulders = Arm, elbows = ForeArm, wrists = Hand,
    spine3 = Chest; spine1 = Spine, spine2 = 70% of the way Spine -> Chest), scaled by ``scale`` (metres
    per file unit) and resampled linearly from the file's rate to 20 fps. The synthetic rig faces +Z with
    its left at +X, as HumanML3D does, so no axis change is needed.
    """
    motion = load_bvh(path)
    missing = sorted((set(_FROM_SYNTH.values()) | {"Spine"}) - set(motion.names))
    if missing:
        raise ValueError(f"{path}: not a crossloco synthetic skeleton, missing joints {', '.join(missing)}")
    wp, _ = forward_kinematics(motion)
    idx = {n: motion.names.index(n) for n in motion.names}
    out = np.empty((wp.shape[0], 22, 3))
    for j, name in enumerate(SMPL22):
        if name in _FROM_SYNTH:
            out[:, j] = wp[:, idx[_FROM_SYNTH[name]]]
    spine, chest = wp[:, idx["Spine"]], wp[:, idx["Chest"]]
    out[:, SMPL22.index("spine1")] = spine + _SPINE1 * (chest - spine)
    out[:, SMPL22.index("spine2")] = spine + _SPINE2 * (chest - spine)
    return _resample_positions(out * scale, motion.fps, HUMANML3D_FPS)
