"""A motion set on disk: its clip files, each loaded as a :class:`~crossloco.motion.human.HumanClip` (cached), and
its held-out split.

A motion set is one BVH or HumanML3D ``.npy`` file, a folder of them or a ``.txt`` list (:func:`find_clips`);
:func:`load_clips` prepares each clip at the policy rate, reusing ``.npz`` caches outside the repo. The device
side, every clip on the env's device and each env's place in its clip, is :mod:`crossloco.sim.motion_library`.

Held-out split (:func:`held_out`): a share of every motion set is never trained on, chosen by each clip's name
alone, so the same clip is held out in every run, seed and preset; evaluation reports both parts. Clips of one
recording (:func:`recording_key`: one take by several actors, one take in several exports) fall on one side
together, so a held-out clip is never a near-copy of a trained one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from pathlib import Path

import numpy as np

from crossloco.config import REPO_ROOT

from .bvh import load_bvh, read_bvh_bytes
from .human import HumanClip, clip_from_motion, physical_problems
from .skeleton import resolve

__all__ = ["find_clips", "clip_names", "clip_file_stem", "load_clips", "load_motion_file", "default_motions", "held_out", "recording_key", "TRAIN", "HELD_OUT", "SPLITS"]

CACHE_VERSION = 2  # bump when HumanClip's preparation changes
TRAIN, HELD_OUT = "train", "held-out"  # the two parts of a motion set (MotionLibrary.splits)
SPLITS = (TRAIN, HELD_OUT)
MOTION_SUFFIXES = (".bvh", ".npy")  # matched whatever their case (WALK.BVH)
MAX_LIST_BYTES = 16 * 2**20  # a .txt list of clips: a million paths


def default_motions() -> Path:
    """The shipped synthetic clips: ``data/synthetic`` of the checkout."""
    return REPO_ROOT / "data" / "synthetic"


def find_clips(path: str | Path) -> list[Path]:
    """Motion files of a motion set: BVH files and HumanML3D joint arrays (``.npy``, see
    :mod:`crossloco.motion.humanml3d`). One file, a folder (``*.bvh`` and ``*.npy`` searched recursively, sorted),
    or a ``.txt`` list (one path per line, relative to the list, naming either kind; ``#`` comments)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such motion file or folder")
    if path.is_dir():
        files = sorted(f for f in path.rglob("*") if f.suffix.lower() in MOTION_SUFFIXES and f.is_file())
        if not files:
            raise FileNotFoundError(f"{path}: folder contains no .bvh files (nor HumanML3D .npy files)")
        return files
    if path.suffix.lower() == ".txt":
        from crossloco.core.io import read_bounded

        try:
            text = read_bounded(path, MAX_LIST_BYTES, "a list of clips").decode("utf-8", "replace")
        except OSError as exc:
            raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
        files = []
        for n, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if line:
                f = (path.parent / line).resolve()
                if not f.is_file():
                    raise FileNotFoundError(f"{path}:{n}: listed clip {line} does not exist")
                files.append(f)
        if not files:
            raise FileNotFoundError(f"{path}: the list names no clips")
        return files
    return [path]


def clip_names(path: str | Path, files: list[Path] | None = None) -> list[str]:
    """The name of each clip of the motion set ``path`` (``files``: its :func:`find_clips`, given to save a search):
    its file's path relative to the set's root, without the extension, "/"-separated. The root is the folder
    searched, a ``.txt`` list's clips' common folder, or a single file's folder, so the clips of a flat folder
    are named by their file names (``walk``) and two ``walk.bvh`` in different subfolders stay apart
    (``a/walk``, ``b/walk``). Splits, reports and exports name clips by this."""
    path = Path(path)
    files = find_clips(path) if files is None else [Path(f) for f in files]
    if path.is_dir():
        root = path
    elif len(files) > 1:
        root = Path(os.path.commonpath([str(Path(f).resolve().parent) for f in files]))
        files = [Path(f).resolve() for f in files]
    else:
        root = files[0].parent if files else path.parent
    rel = [Path(os.path.relpath(f, root)) for f in files]
    names = [r.with_suffix("").as_posix() for r in rel]
    taken = {n: names.count(n) for n in names}
    # the same name from two extensions of one file name (walk.bvh, walk.npy): the extension tells them apart
    return [r.as_posix() if taken[n] > 1 and len({x.suffix for x, m in zip(rel, names) if m == n}) > 1 else n
            for r, n in zip(rel, names)]


def clip_file_stem(name: str) -> str:
    """A file name for clip ``name`` (:func:`clip_names`) in one folder: its "/" as "__"."""
    return name.replace("/", "__")


def _name_key(name: str) -> float:
    """A clip name's fixed place in [0, 1): the first 8 bytes of its SHA-256."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big") / 2**64


# the name suffixes that mark one recording's copies: LaFAN1's actors (``dance1_subject1`` / ``dance1_subject2``
# perform one take) and CMU's exports of one take for different tools (``05_20-daz``, ``05_20-mb``, ``05_20-max``)
_COPY_SUFFIX = re.compile(r"(_subject\d+|-(daz|mb|max|3dsmax))$")


def recording_key(name: str) -> str:
    """The recording a clip comes from: its name without an actor or export suffix (:data:`_COPY_SUFFIX`)."""
    return _COPY_SUFFIX.sub("", name)


def held_out(names: list[str], fraction: float = 0.2, explicit: tuple[str, ...] = ()) -> list[bool]:
    """Which clips of a motion set are held out of training (one flag per name).

    ``explicit`` names the held-out clips (each must be in ``names``). Otherwise a recording
    (:func:`recording_key`) is held out when its key's hash (:func:`_name_key`) falls below ``fraction``, and with it
    every clip of that recording: a property of the name, not of the set, so a clip held out in one run is held out
    in every run. With ``fraction > 0`` and two or more recordings, at least one recording is held out (the lowest
    hash) and at least one trains (the highest); a set of one recording trains on all of it.
    """
    if explicit:
        unknown = sorted(set(explicit) - set(names))
        if unknown:
            raise ValueError(f"held-out clip(s) {', '.join(unknown)} not in the motion set ({len(names)} clips)")
        flags = [n in explicit for n in names]
        if all(flags):
            raise ValueError("every clip of the motion set is held out: nothing to train on")
        return flags
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"holdout fraction must be in [0, 1), not {fraction}")
    keys = [_name_key(recording_key(n)) for n in names]
    if len(set(keys)) < 2:
        return [False] * len(names)  # too small to split: train on all of it
    flags = [k < fraction for k in keys]
    if fraction > 0:
        if not any(flags):
            flags = [k == min(keys) for k in keys]
        if all(flags):
            flags = [k != max(keys) for k in keys]
    return flags


def split_flags(names: list[str], cfg, where) -> list[bool]:
    """Which of the clips ``names`` are held out under ``cfg`` (a :class:`crossloco.config.MotionConfig`): those not in
    a run's record ``cfg.train_clips`` if it has one, else :func:`held_out` with ``cfg.holdout_fraction`` /
    ``cfg.holdout_clips``. A ``ValueError`` names ``where`` (the motion set)."""
    try:
        return ([n not in cfg.train_clips for n in names] if cfg.train_clips
                else held_out(names, cfg.holdout_fraction, tuple(cfg.holdout_clips)))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def resolve_split(cfg):
    """``cfg`` (a :class:`crossloco.config.MotionConfig`) with ``train_clips`` set: the clips a run trains on, named
    by :func:`clip_names`, in the motion set's order; ``cfg`` itself if it has them (a
    resumed run's record)."""
    if cfg.train_clips:
        return cfg
    path = cfg.motions or default_motions()
    names = clip_names(path)
    flags = split_flags(names, cfg, path)
    return dataclasses.replace(cfg, train_clips=tuple(n for n, f in zip(names, flags) if not f))


def _cache_key(file: Path, skeleton_map, rate_hz: float) -> str:
    h = hashlib.sha256(read_bvh_bytes(file))  # bounded: a device or an endless file is refused here, not hashed
    h.update(json.dumps([CACHE_VERSION, str(skeleton_map), rate_hz]).encode())
    return h.hexdigest()[:24]


def load_motion_file(file: str | Path, skeleton_map=None, rate_hz: float = 50.0) -> HumanClip:
    """One motion file as a clip: ``.npy`` as HumanML3D joints, anything else as BVH (no cache)."""
    file = Path(file)
    if file.suffix.lower() == ".npy":
        from .humanml3d import load_humanml3d

        return load_humanml3d(file, rate_hz)
    motion = load_bvh(file)
    return clip_from_motion(motion, resolve(motion, skeleton_map), rate_hz)


def load_clips(files, skeleton_map=None, rate_hz: float = 50.0, cache_dir: str | Path | None = None,
               progress=None, names: list[str] | None = None, check: bool = True) -> list[HumanClip]:
    """Prepare each BVH file (:func:`crossloco.motion.human.clip_from_motion`), reusing ``.npz`` caches, and each
    ``.npy`` file as HumanML3D joints (:func:`crossloco.motion.humanml3d.load_humanml3d`; ``skeleton_map`` does
    not apply to them, and they are not cached: loading one is a ``np.load`` and a resample).

    Caches live outside the repo (``~/.cache/crossloco/motions`` by default): converted licensed mocap
    must never be committed.

    ``names``: each clip's name (:func:`clip_names`; default its file's stem). ``check``: refuse a clip with
    non-physical values (:func:`crossloco.motion.human.physical_problems`), a ``ValueError`` naming its file.
    """
    cache = Path(cache_dir).expanduser() if cache_dir else Path("~/.cache/crossloco/motions").expanduser()
    clips = []
    for k, file in enumerate(files):
        file = Path(file)
        if file.suffix.lower() == ".npy":
            clip = load_motion_file(file, rate_hz=rate_hz)
        else:
            npz = cache / f"{file.stem}-{_cache_key(file, skeleton_map, rate_hz)}.npz"
            clip = _read_cache(npz, file, rate_hz)
            if clip is None:
                clip = load_motion_file(file, skeleton_map, rate_hz)
                _write_cache(npz, clip)
        if names is not None and clip.name != names[k]:
            clip = dataclasses.replace(clip, name=names[k])
        if check:
            problems = physical_problems(clip)
            if problems:
                raise ValueError(f"{file}: {'; '.join(problems)}; not used (crossloco data inspect lists every clip's problems)")
        clips.append(clip)
        if progress:
            progress(k + 1, len(files), clip)
    return clips


def _read_cache(npz: Path, file: Path, rate_hz: float) -> HumanClip | None:
    if not npz.is_file():
        return None
    try:
        z = np.load(npz, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        return HumanClip(meta["name"], str(file), meta["skeleton"], rate_hz, meta["source_fps"], meta["names"],
                         z["parents"], z["positions"], z["rotations"], z["canonical"], z["canonical_index"])
    except Exception:  # a stale or damaged cache is rebuilt, never trusted
        return None


def _write_cache(npz: Path, clip: HumanClip) -> None:
    from crossloco.core.io import atomic_output

    meta = dict(name=clip.name, skeleton=clip.skeleton, source_fps=clip.source_fps, names=clip.names)
    try:
        npz.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(npz) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, meta=json.dumps(meta), parents=clip.parents, positions=clip.positions,
                         rotations=clip.rotations, canonical=clip.canonical, canonical_index=clip.canonical_index)
    except OSError:
        pass  # a read-only cache folder only costs time
