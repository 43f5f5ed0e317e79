"""The motion library: every clip of a motion set on the env's device, and each env's place in its clip.

All clips are concatenated into two device arrays (see ``crossloco.kernels.motion``): the frame table
(total frames, 47) and the root trajectory (total frames, 5), with per-clip offsets, lengths and root
scales (robot standing base height / human standing hip height). Per env the library keeps the clip,
the current frame and the episode's first frame; one kernel launch returns ``x_h`` for all envs, another
s̄_root and ``p_h`` one step ahead (no Python loop over envs, no host sync).

Episodes sample ``(clip, start)`` uniformly over clips, then uniformly over start frames that leave at
least ``min_remaining_s`` of the clip; they end at the clip's last frame (:meth:`episode_steps`).

Held-out split (:func:`held_out`): a share of every motion set is never trained on, chosen by each clip's name
alone, so the same clip is held out in every run, seed and preset; evaluation reports both parts.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
import warp as wp

from crossloco.kernels import motion as motion_k

from .config import REPO_ROOT, MotionConfig, TrainConfig, override
from .human import FRAME_DIM, P_H_DIM, HumanClip, clip_from_motion
from .bvh import load_bvh
from .interop import launch_on_torch_stream, torch_device_of
from .skeleton import resolve

__all__ = ["MotionLibrary", "find_clips", "load_clips", "load_motion_file", "default_motions", "held_out", "X_H_DIM",
           "TRAIN", "HELD_OUT", "SPLITS"]

X_H_DIM = 4 * FRAME_DIM  # 188 for the paper's four future offsets
CACHE_VERSION = 2  # bump when HumanClip's preparation changes
TRAIN, HELD_OUT = "train", "held-out"  # the two parts of a motion set (MotionLibrary.splits)
SPLITS = (TRAIN, HELD_OUT)


def default_motions() -> Path:
    """The shipped synthetic clips: ``data/synthetic`` of the checkout."""
    return REPO_ROOT / "data" / "synthetic"


def find_clips(path: str | Path) -> list[Path]:
    """Motion files of a motion set: BVH files and HumanML3D joint arrays (``.npy``, see
    :mod:`crossloco.humanml3d`). One file, a folder (``*.bvh`` and ``*.npy`` searched recursively, sorted),
    or a ``.txt`` list (one path per line, relative to the list, naming either kind; ``#`` comments)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such motion file or folder")
    if path.is_dir():
        files = sorted(f for f in path.rglob("*") if f.suffix in (".bvh", ".npy") and f.is_file())
        if not files:
            raise FileNotFoundError(f"{path}: folder contains no .bvh files (nor HumanML3D .npy files)")
        return files
    if path.suffix.lower() == ".txt":
        files = []
        for n, line in enumerate(path.read_text().splitlines(), 1):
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


def _name_key(name: str) -> float:
    """A clip name's fixed place in [0, 1): the first 8 bytes of its SHA-256."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big") / 2**64


def held_out(names: list[str], fraction: float = 0.2, explicit: tuple[str, ...] = ()) -> list[bool]:
    """Which clips of a motion set are held out of training (one flag per name).

    ``explicit`` names the held-out clips (each must be in ``names``). Otherwise a clip is held out when its name's
    hash (:func:`_name_key`) falls below ``fraction``: a property of the name, not of the set, so a clip held out
    in one run is held out in every run. With ``fraction > 0`` and two or more clips, at least one clip is held
    out (the lowest hash) and at least one trains (the highest).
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
    keys = [_name_key(n) for n in names]
    flags = [k < fraction for k in keys]
    if fraction > 0 and len(set(names)) >= 2:
        if not any(flags):
            flags = [k == min(keys) for k in keys]
        if all(flags):
            flags = [k != max(keys) for k in keys]
    return flags


def _cache_key(file: Path, skeleton_map, rate_hz: float) -> str:
    h = hashlib.sha256(file.read_bytes())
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
               progress=None) -> list[HumanClip]:
    """Prepare each BVH file (:func:`crossloco.human.clip_from_motion`), reusing ``.npz`` caches, and each
    ``.npy`` file as HumanML3D joints (:func:`crossloco.humanml3d.load_humanml3d`; ``skeleton_map`` does
    not apply to them, and they are not cached: loading one is a ``np.load`` and a resample).

    Caches live outside the repo (``~/.cache/crossloco/motions`` by default): converted licensed mocap
    must never be committed.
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
    from .io import atomic_output

    meta = dict(name=clip.name, skeleton=clip.skeleton, source_fps=clip.source_fps, names=clip.names)
    try:
        npz.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(npz) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, meta=json.dumps(meta), parents=clip.parents, positions=clip.positions,
                         rotations=clip.rotations, canonical=clip.canonical, canonical_index=clip.canonical_index)
    except OSError:
        pass  # a read-only cache folder only costs time


class MotionLibrary:
    """``MotionLibrary(clips, device)``; :meth:`from_path` loads a motion set; :meth:`bind` gives it N envs."""

    def __init__(self, clips: list[HumanClip], device: str = "cpu", cfg: MotionConfig | None = None,
                 splits: list[str] | None = None, held_out_names: list[str] | None = None, reference=None):
        if not clips:
            raise ValueError("a motion library needs at least one clip")
        self.cfg = cfg = cfg or MotionConfig()
        if cfg.robot_base_height is None:  # a library without a task: scaled to the default robot (EnvConfig.robot)
            from .embodiment import motion_base_height

            self.cfg = override(cfg, robot_base_height=motion_base_height(TrainConfig(motion=cfg)))
        if self.cfg.retarget and reference is None:
            raise ValueError("MotionConfig.retarget needs the robot's reference function (crossloco.retarget.retarget)")
        self.clips = clips
        self.names = [c.name for c in clips]
        # per clip: TRAIN or HELD_OUT (the part of the motion set it belongs to; evaluation reports each)
        self.splits = list(splits) if splits is not None else [TRAIN] * len(clips)
        if len(self.splits) != len(clips):
            raise ValueError(f"{len(self.splits)} split labels for {len(clips)} clips")
        # the motion set's held-out clips, whether this library plays them (part "all") or not (part "train")
        self.held_out_names = (list(held_out_names) if held_out_names is not None
                               else [n for n, s in zip(self.names, self.splits) if s == HELD_OUT])
        self.device = wp.get_device(device)
        self.torch_device = torch_device_of(self.device)
        rate = self.cfg.rate_hz
        for c in clips:
            if abs(c.rate_hz - rate) > 1e-9:
                raise ValueError(f"{c.source}: prepared at {c.rate_hz} Hz, the library runs at {rate} Hz")
        lengths = np.array([c.num_frames for c in clips])
        self.clip_len_np = lengths
        self.clip_start_np = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.clip_scale_np = np.array([self.cfg.robot_base_height / c.standing_hip_height for c in clips])
        self.offsets_frames = np.array(self.cfg.future_offsets_s) * rate
        with wp.ScopedDevice(self.device):
            self.table = wp.array(np.concatenate([c.frame_table() for c in clips]), dtype=float)
            self.traj = wp.array(np.concatenate([c.trajectory(self.cfg.root_smoothing_s) for c in clips]), dtype=float)
            self.clip_start = wp.array(self.clip_start_np, dtype=int)
            self.clip_len = wp.array(lengths, dtype=int)
            self.clip_scale = wp.array(self.clip_scale_np, dtype=float)
            self.offsets = wp.array(self.offsets_frames, dtype=float)
        self.ref_table = None  # the DeepMimic baseline's robot reference, (total frames, 37), if cfg.retarget
        if self.cfg.retarget:
            ref = np.concatenate([reference(c, s) for c, s in zip(clips, self.clip_scale_np)])
            self.ref_table = torch.as_tensor(ref, device=self.torch_device)
            self.clip_start_t = torch.as_tensor(self.clip_start_np, device=self.torch_device)
        self.x_h_dim = FRAME_DIM * len(self.offsets_frames)
        self.num_envs = 0

    @classmethod
    def from_path(cls, path: str | Path | None = None, device: str = "cpu", cfg: MotionConfig | None = None,
                  progress=None, part: str = "all", reference=None) -> MotionLibrary:
        """The motion set at ``path`` (default ``cfg.motions``, else the shipped clips), each clip labelled with
        its split: a trained run's record ``cfg.train_clips`` if it has one (every other clip is held out), else
        :func:`held_out` with ``cfg.holdout_fraction`` / ``cfg.holdout_clips``. ``part``: "all" keeps every clip,
        "train" only the training split (what a training run sees). ``reference(clip, scale)``: the robot's
        reference (T, 37) of a clip, which ``cfg.retarget`` needs (the task passes the robot's retargeting)."""
        cfg = cfg or MotionConfig()
        if part not in ("all", TRAIN):
            raise ValueError(f"part must be 'all' or 'train', not {part!r}")
        files = find_clips(path or cfg.motions or default_motions())
        clips = load_clips(files, cfg.skeleton_map, cfg.rate_hz, cfg.cache_dir, progress)
        names = [c.name for c in clips]
        try:
            flags = ([n not in cfg.train_clips for n in names] if cfg.train_clips
                     else held_out(names, cfg.holdout_fraction, tuple(cfg.holdout_clips)))
        except ValueError as exc:
            raise ValueError(f"{path or cfg.motions or default_motions()}: {exc}") from None
        splits = [HELD_OUT if f else TRAIN for f in flags]
        held = [c.name for c, f in zip(clips, flags) if f]
        if part == TRAIN:
            clips = [c for c, f in zip(clips, flags) if not f]
            splits = [TRAIN] * len(clips)
        return cls(clips, device, cfg, splits, held, reference)

    @property
    def num_clips(self) -> int:
        return len(self.clips)

    @property
    def total_seconds(self) -> float:
        return float(sum(c.duration for c in self.clips))

    # ------------------------------------------------------------------ per-env playback
    def bind(self, num_envs: int, seed: int = 0) -> None:
        """Allocate the per-env state for ``num_envs`` envs and sample every env's first episode."""
        self.num_envs = num_envs
        with wp.ScopedDevice(self.device):
            self.env_clip = wp.zeros(num_envs, dtype=int)
            self.env_frame = wp.zeros(num_envs, dtype=int)
            self.env_anchor = wp.zeros(num_envs, dtype=int)
            self.x_h_wp = wp.zeros((num_envs, self.x_h_dim), dtype=float)
            self.root_ref_wp = wp.zeros((num_envs, 5), dtype=float)
            self.p_h_wp = wp.zeros((num_envs, P_H_DIM), dtype=float)
        t = wp.to_torch
        self.clip_t, self.frame_t, self.anchor_t = t(self.env_clip), t(self.env_frame), t(self.env_anchor)
        self.x_h, self.root_ref, self.p_h = t(self.x_h_wp), t(self.root_ref_wp), t(self.p_h_wp)
        self.clip_len_t = torch.as_tensor(self.clip_len_np, device=self.torch_device, dtype=torch.int32)
        self.generator = torch.Generator(device=self.torch_device)
        self.generator.manual_seed(seed)
        self.reset(None)

    def reset(self, mask: torch.Tensor | None) -> None:
        """Start a new episode in the envs where ``mask`` (N,) is true (all if None): sample clip and start."""
        n, dev, g = self.num_envs, self.torch_device, self.generator
        clip = torch.randint(0, self.num_clips, (n,), device=dev, generator=g, dtype=torch.int64)
        length = self.clip_len_t[clip]
        margin = int(round(self.cfg.min_remaining_s * self.cfg.rate_hz))
        high = torch.clamp(length - 1 - margin, min=0)  # last allowed start frame
        start = (torch.rand(n, device=dev, generator=g) * (high + 1).float()).long().clamp(max=high.long())
        if mask is None:
            mask = torch.ones(n, dtype=torch.bool, device=dev)
        self.clip_t.copy_(torch.where(mask, clip.int(), self.clip_t))
        self.anchor_t.copy_(torch.where(mask, start.int(), self.anchor_t))
        self.frame_t.copy_(torch.where(mask, start.int(), self.frame_t))

    def advance(self, dones: torch.Tensor) -> None:
        """One policy step passed: envs move one frame on, those that ended (``dones``) start anew."""
        self.frame_t.add_(1)
        self.reset(dones)

    def episode_steps(self) -> torch.Tensor:
        """(N,) int32: policy steps from each env's first frame to its clip's last frame."""
        return (self.clip_len_t[self.clip_t.long()] - 1 - self.anchor_t).int()

    def features(self) -> torch.Tensor:
        """``x_h`` (N, 188) at each env's current frame (a view, overwritten by the next call)."""
        launch_on_torch_stream(
            motion_k.human_features, (self.num_envs, len(self.offsets_frames)), self.device,
            [self.table, self.traj, self.clip_start, self.clip_len, self.env_clip, self.env_frame, self.offsets],
            [self.x_h_wp],
        )
        return self.x_h

    def reference(self, frames_ahead: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """s̄_root (N, 5) and ``p_h`` (N, 23) ``frames_ahead`` frames on (views): where each env's human
        will be when the coming policy step ends, the target of r_root and r_cpd."""
        launch_on_torch_stream(
            motion_k.reference_frame, self.num_envs, self.device,
            [self.table, self.traj, self.clip_start, self.clip_len, self.clip_scale, self.env_clip, self.env_frame,
             self.env_anchor, int(frames_ahead)],
            [self.root_ref_wp, self.p_h_wp],
        )
        return self.root_ref, self.p_h

    def imitation_reference(self, frames_ahead: int = 1, out: torch.Tensor | None = None) -> torch.Tensor:
        """The retargeted robot reference (N, 37) ``frames_ahead`` frames on (held at the clip's end), into
        ``out`` (N, 37) if given (a fixed buffer a kernel reads every step)."""
        if self.ref_table is None:
            raise RuntimeError("the motion library was built without retarget=True (MotionConfig.retarget)")
        clip = self.clip_t.long()
        frame = torch.minimum(self.frame_t.long() + frames_ahead, self.clip_len_t[clip].long() - 1)
        rows = self.clip_start_t[clip] + frame
        return torch.index_select(self.ref_table, 0, rows, out=out) if out is not None else self.ref_table[rows]

    def state_dict(self) -> dict:
        return {"clip": self.clip_t.cpu(), "frame": self.frame_t.cpu(), "anchor": self.anchor_t.cpu(),
                "generator": self.generator.get_state(), "names": list(self.names)}

    def load_state_dict(self, state: dict) -> None:
        if list(state["names"]) != self.names:
            raise ValueError("checkpoint was trained on a different motion set (clip names differ)")
        self.clip_t.copy_(state["clip"])
        self.frame_t.copy_(state["frame"])
        self.anchor_t.copy_(state["anchor"])
        self.generator.set_state(state["generator"])
