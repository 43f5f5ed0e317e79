"""The motion library: every clip of a motion set on the env's device, and each env's place in its clip.

All clips are concatenated into two device arrays (see ``crossloco.kernels.motion``): the frame table
(total frames, 47) and the root trajectory (total frames, 5), with per-clip offsets, lengths and root
scales (robot standing base height / human standing hip height). Per env the library keeps the clip,
the current frame and the episode's first frame; one kernel launch returns ``x_h`` for all envs, another
s̄_root and ``p_h`` one step ahead (no Python loop over envs, no host sync).

Episodes sample ``(clip, start)`` uniformly over clips, then uniformly over start frames that leave at
least ``min_remaining_s`` of the clip; they end at the clip's last frame (:meth:`episode_steps`). With
``MotionConfig.fast_turn_boost`` b > 0 a start is drawn with probability proportional to
(1 / starts of its clip) (1 + b [the human turns faster than ``fast_turn_dps`` within ``fast_turn_window_s`` after it]),
by inverse transform sampling on the cumulative weights (:func:`start_weights`): the clips keep their shares when
no clip turns fast, and the starts before fast turns gain.

The clips come from the motion set's files (:mod:`crossloco.motion.clips`: loading, caches, the held-out split
that :meth:`MotionLibrary.from_path` applies; evaluation reports both parts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import warp as wp

from crossloco.config import EnvConfig, MotionConfig, override
from crossloco.core.interop import launch_on_torch_stream, torch_device_of
from crossloco.kernels import motion as motion_k
from crossloco.motion.augment import augment
from crossloco.motion.clips import HELD_OUT, TRAIN, clip_names, default_motions, find_clips, load_clips, split_flags
from crossloco.motion.human import FRAME_DIM, P_H_DIM, HumanClip

__all__ = ["MotionLibrary", "X_H_DIM", "fast_turn_ahead", "start_weights"]

X_H_DIM = 4 * FRAME_DIM  # 188 for the paper's four future offsets


def fast_turn_ahead(clip: HumanClip, dps: float, window_s: float) -> np.ndarray:
    """(T,) bool: whether the human of ``clip`` turns faster than ``dps`` [deg/s] (|yaw rate|) at some frame of
    [f, f + window_s] after frame f, from the running count of fast frames (one pass, no loop over frames)."""
    fast = np.abs(np.degrees(clip.root_angvel[:, 2])) > dps
    window = max(int(round(window_s * clip.rate_hz)), 0)
    counts = np.concatenate([[0], np.cumsum(fast)])
    f = np.arange(clip.num_frames)
    return counts[np.minimum(f + window + 1, clip.num_frames)] > counts[f]


def start_weights(clips: list[HumanClip], cfg: MotionConfig) -> np.ndarray:
    """(total frames,) float64: each frame's probability of starting an episode under ``cfg.fast_turn_boost``
    (module docstring), frames that leave less than ``min_remaining_s`` of their clip 0; sums to 1."""
    margin = int(round(cfg.min_remaining_s * cfg.rate_hz))
    out = []
    for c in clips:
        ahead = fast_turn_ahead(c, cfg.fast_turn_dps, cfg.fast_turn_window_s)
        starts = max(c.num_frames - 1 - margin, 0) + 1
        w = np.zeros(c.num_frames)
        w[:starts] = (1.0 + cfg.fast_turn_boost * ahead[:starts]) / starts
        out.append(w)
    w = np.concatenate(out)
    return w / w.sum()


class MotionLibrary:
    """``MotionLibrary(clips, device)``; :meth:`from_path` loads a motion set; :meth:`bind` gives it N envs."""

    def __init__(self, clips: list[HumanClip], device: str = "cpu", cfg: MotionConfig | None = None,
                 splits: list[str] | None = None, held_out_names: list[str] | None = None, reference=None):
        if not clips:
            raise ValueError("a motion library needs at least one clip")
        self.cfg = cfg = cfg or MotionConfig()
        if cfg.robot_base_height is None:  # a library without a task: scaled to the default robot (EnvConfig.robot)
            from crossloco.robot.embodiment import motion_base_height

            self.cfg = override(cfg, robot_base_height=motion_base_height(cfg, EnvConfig.robot))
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
        self.clip_start_t = torch.as_tensor(self.clip_start_np, device=self.torch_device)  # each clip's first row
        self.x_h_dim = FRAME_DIM * len(self.offsets_frames)
        self.num_envs = 0
        # the cumulative start probabilities when fast turns are favoured (None: clips, then starts, uniformly)
        self._start_cdf = None
        if self.cfg.fast_turn_boost > 0:
            self._start_cdf = torch.as_tensor(np.cumsum(start_weights(clips, self.cfg)), device=self.torch_device)

    @classmethod
    def from_path(cls, path: str | Path | None = None, device: str = "cpu", cfg: MotionConfig | None = None,
                  progress=None, part: str = "all", reference=None) -> MotionLibrary:
        """The motion set at ``path`` (default ``cfg.motions``, else the shipped clips), each clip labelled with
        its split: a trained run's record ``cfg.train_clips`` if it has one (every other clip is held out), else
        :func:`crossloco.motion.clips.held_out` with ``cfg.holdout_fraction`` / ``cfg.holdout_clips``. ``part``: "all"
        keeps every clip as recorded, "train" only the training split (what a training run sees), with the copies
        ``cfg.mirror`` and ``cfg.speed_scales`` ask for (crossloco/motion/augment.py). ``reference(clip, scale)``: the
        robot's reference (T, 37) of a clip, which ``cfg.retarget`` needs (the task passes the robot's retargeting)."""
        cfg = cfg or MotionConfig()
        if part not in ("all", TRAIN):
            raise ValueError(f"part must be 'all' or 'train', not {part!r}")
        where = path or cfg.motions or default_motions()
        files = find_clips(where)
        clips = load_clips(files, cfg.skeleton_map, cfg.rate_hz, cfg.cache_dir, progress, names=clip_names(where, files))
        flags = split_flags([c.name for c in clips], cfg, path or cfg.motions or default_motions())
        splits = [HELD_OUT if f else TRAIN for f in flags]
        held = [c.name for c, f in zip(clips, flags) if f]
        if part == TRAIN:  # the copies (mirror images, other speeds) of training clips only
            clips = augment([c for c, f in zip(clips, flags) if not f], cfg.mirror, cfg.speed_scales)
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
        # per clip, once: the last frame, the last allowed start frame and the number of allowed starts (the
        # per-step lookups index them rather than computing them for every env at every step)
        self._last_frame_t = self.clip_len_t - 1  # int32
        margin = int(round(self.cfg.min_remaining_s * self.cfg.rate_hz))
        self._start_high_t = torch.clamp(self._last_frame_t.long() - margin, min=0)
        self._start_span_t = (self._start_high_t + 1).float()
        self.generator = torch.Generator(device=self.torch_device)
        self.generator.manual_seed(seed)
        self.reset(None)

    def reset(self, mask: torch.Tensor | None) -> None:
        """Start a new episode in the envs where ``mask`` (N,) is true (all if None): sample clip and start."""
        n, dev, g = self.num_envs, self.torch_device, self.generator
        if self._start_cdf is not None:  # inverse transform sampling of a start frame over the whole set
            cdf = self._start_cdf
            u = torch.rand(n, device=dev, generator=g, dtype=cdf.dtype) * cdf[-1]
            frame = torch.searchsorted(cdf, u, right=True).clamp(max=len(cdf) - 1)
            clip = torch.searchsorted(self.clip_start_t, frame, right=True) - 1
            start = frame - self.clip_start_t[clip]
        else:
            clip = torch.randint(0, self.num_clips, (n,), device=dev, generator=g, dtype=torch.int64)
            start = (torch.rand(n, device=dev, generator=g) * self._start_span_t[clip]).long()
            start = torch.minimum(start, self._start_high_t[clip])  # u * span can round up to span itself
        if mask is None:
            mask = torch.ones(n, dtype=torch.bool, device=dev)
        clip, start = clip.int(), start.int()
        # in place (where's out= is its own input): every env draws each step, so every op here is one per step
        torch.where(mask, clip, self.clip_t, out=self.clip_t)
        torch.where(mask, start, self.anchor_t, out=self.anchor_t)
        torch.where(mask, start, self.frame_t, out=self.frame_t)

    def advance(self, dones: torch.Tensor) -> None:
        """One policy step passed: envs move one frame on, those that ended (``dones``) start anew."""
        self.frame_t.add_(1)
        self.reset(dones)

    def episode_steps(self) -> torch.Tensor:
        """(N,) int32: policy steps from each env's first frame to its clip's last frame."""
        return self._last_frame_t[self.clip_t.long()] - self.anchor_t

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
        frame = torch.minimum(self.frame_t.long() + frames_ahead, self._last_frame_t[clip].long())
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
