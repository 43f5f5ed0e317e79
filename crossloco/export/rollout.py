"""Deterministic policy rollouts on one clip, recorded for export (USD stages, previews, sidecar ``.npz``).

:func:`record` plays clip ``c`` from its first frame in env 0 of a :class:`~crossloco.sim.task.CrossLocoTask` (build
it with ``num_envs=1``, e.g. :func:`crossloco.learn.trained.load_trained`) with the policy's mean action, and keeps per
policy step (50 Hz):

* the 13 robot bodies' poses (body frame origin and orientation, relative to the env origin; quaternions xyzw),
* the joint angles (``p_r``'s 12 joints, JOINT order: FR, FL, RR, RL x hip, thigh, calf), the actions and the
  five reward terms (total, r_cpd, r_root, r_tor, r_lim),
* the human skeleton at the same clip frames, anchored like the robot's reference: planar displacement since
  the episode's first frame, rotated so the human's (smoothed) heading at that frame points along +x, heights
  kept, *not* scaled (the robot's reference is scaled by ``clip_scale``; the human is drawn at its own size).

Frame ``k`` of a recording is the state after policy step ``k + 1``; its human frame is clip frame ``k + 1``
(the reward of step ``k + 1`` compares the robot with that frame). The rollout stops when the clip ends,
``seconds`` have been recorded, or the episode terminates (fall, non-finite state, solver overflow). A step
that ends the episode (``dones``) has already reset the env, so its poses belong to the next episode: that
step is *not* a frame; its rewards are kept as ``terminal_rewards`` (NaN when the rollout stopped on
``seconds``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from crossloco.core.io import atomic_output
from crossloco.learn.mappers import score_pairs
from crossloco.sim.layout import S_R_JOINT_POS
from crossloco.sim import reward_terms
from crossloco.sim.reward_terms import PAPER_TERMS

__all__ = ["Recording", "record", "REWARD_TERMS", "robot_skeleton", "foot_offsets", "TERMINATIONS"]

REWARD_TERMS = ("total", *PAPER_TERMS)  # the recording's reward columns
# termination reasons, in the order they are reported when several bits are set
TERMINATIONS = ("fall", "nonfinite", "overflow", "root_distance", "clip_end", "seconds")
DEFAULT_FOOT = (0.0, 0.0, -0.25)  # the calf's length: where the URDF's fixed foot joint sits in the calf frame


@dataclass
class Recording:
    """A recorded rollout; ``T`` frames at ``fps`` (see the module docstring for the alignment)."""

    clip: str
    fps: float
    body_names: list[str]  # (13,) names of the prims under the asset's /<robot>
    body_pos: np.ndarray  # (T, 13, 3) float64, metres, relative to the env origin
    body_quat: np.ndarray  # (T, 13, 4) float64, xyzw, renormalised in float64
    joint_angles: np.ndarray  # (T, 12) rad, JOINT order
    actions: np.ndarray  # (T, 12) raw policy actions
    rewards: np.ndarray  # (T, 5) REWARD_TERMS
    human_pos: np.ndarray  # (T, J, 3) anchored human joint positions
    human_parents: np.ndarray  # (J,)
    human_names: list[str]
    termination: str  # one of TERMINATIONS
    terminal_rewards: np.ndarray = field(default_factory=lambda: np.full(5, np.nan))  # (5,) the ending step's
    clip_frames: np.ndarray | None = None  # (T,) clip frame of each recorded frame
    human_markers: list[int] = field(default_factory=list)  # feet and hands, for previews
    foot_offsets: np.ndarray | None = None  # (4, 3) foot position in each calf frame (FR, FL, RR, RL order of calves found)
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.body_pos.shape[0])

    @property
    def duration(self) -> float:
        return self.num_frames / self.fps

    def save_npz(self, path: str | Path) -> Path:
        """Write everything as one ``.npz`` (atomically); :meth:`load_npz` reads it back."""
        path = Path(path)
        meta = dict(clip=self.clip, fps=self.fps, body_names=list(self.body_names), human_names=list(self.human_names),
                    termination=self.termination, reward_terms=list(REWARD_TERMS), human_markers=list(self.human_markers),
                    quaternion_order="xyzw", joint_order="FR, FL, RR, RL x hip, thigh, calf", **self.meta)
        arrays = dict(body_pos=self.body_pos, body_quat=self.body_quat, joint_angles=self.joint_angles,
                      actions=self.actions, rewards=self.rewards, terminal_rewards=self.terminal_rewards,
                      human_pos=self.human_pos, human_parents=self.human_parents)
        if self.clip_frames is not None:
            arrays["clip_frames"] = self.clip_frames
        if self.foot_offsets is not None:
            arrays["foot_offsets"] = self.foot_offsets
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, meta=json.dumps(meta), **arrays)
        return path

    @classmethod
    def load_npz(cls, path: str | Path) -> "Recording":
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        known = {"clip", "fps", "body_names", "human_names", "termination", "human_markers", "reward_terms",
                 "quaternion_order", "joint_order"}
        return cls(meta["clip"], meta["fps"], meta["body_names"], z["body_pos"], z["body_quat"], z["joint_angles"],
                   z["actions"], z["rewards"], z["human_pos"], z["human_parents"], meta["human_names"],
                   meta["termination"], z["terminal_rewards"], z["clip_frames"] if "clip_frames" in z else None,
                   meta.get("human_markers", []), z["foot_offsets"] if "foot_offsets" in z else None,
                   {k: v for k, v in meta.items() if k not in known})


def body_names(env) -> list[str]:
    """The robot's body names in env order (the prim names under the asset's /<robot>)."""
    return [label.rsplit("/", 1)[-1] for label in env.model.body_label[: env.bodies_per_env]]


def clip_index(task, clip: str | int) -> int:
    """Index of ``clip`` (name or index) in the task's motion set; ``KeyError`` lists the names."""
    names = task.motion.names
    if isinstance(clip, int):
        if not 0 <= clip < len(names):
            raise KeyError(f"clip index {clip} out of range: {len(names)} clips")
        return clip
    if clip not in names:
        raise KeyError(f"unknown clip {clip!r}; available: {', '.join(names)}")
    return names.index(clip)


def anchored_human(task, c: int) -> np.ndarray:
    """(T, J, 3) clip ``c``'s joints anchored at its first frame like the robot reference (unscaled)."""
    from crossloco.core.rotations import yaw_matrix

    clip = task.motion.clips[c]
    traj = clip.trajectory(task.cfg.motion.root_smoothing_s)
    R = yaw_matrix(-float(traj[0, 4]))  # (3, 3): the anchor's smoothed heading onto +x
    rel = clip.positions.astype(np.float64).copy()
    rel[..., :2] -= traj[0, :2].astype(np.float64)
    return rel @ R.T


def _termination(bits: int) -> str:
    from crossloco.kernels import terminations as term_k

    if bits & (int(term_k.TERM_CONTACT) | int(term_k.TERM_LOW_BASE)):
        return "fall"
    if bits & int(term_k.TERM_NONFINITE):
        return "nonfinite"
    if bits & int(term_k.TERM_OVERFLOW):
        return "overflow"
    if bits & int(term_k.TERM_ROOT_DISTANCE):
        return "root_distance"
    return "clip_end"


def record(task, policy, mappers, clip: str | int, seconds: float | None = None, noise: torch.Generator | None = None,
           quiet: bool = True) -> Recording:
    """Roll ``policy`` out deterministically in env 0 of ``task`` on ``clip`` from its start (see the module
    docstring), r_cpd scored with ``mappers``; with a ``noise`` generator (``networks.action_noise``), with
    actions sampled from pi.
    ``quiet=False`` shows a progress bar on a terminal (:func:`crossloco.core.progress.progress`).
    Raises ``KeyError`` for an unknown clip, ``ValueError`` for ``seconds <= 0``."""
    import warp as wp

    from crossloco.core.progress import progress

    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")
    c = clip_index(task, clip)
    env, motion = task.env, task.motion
    fps = float(motion.cfg.rate_hz)
    weights, cpd_mode = task.reward_weights, task.cfg.mapper.cpd_mode
    max_frames = None if seconds is None else max(1, int(round(seconds * fps)))
    nb = env.bodies_per_env
    names = body_names(env)

    task.start_episodes(c, env_ids=[0])
    origin = env.env_origin.numpy()[0].astype(np.float64)
    planned = int(env.episode_limit_t[0])  # the bar's length: the clip's end or the episode length
    planned = planned if max_frames is None else min(planned, max_frames)

    # per step, on the device (a host sync every 25 steps, to stop at the episode's end):
    # [body_q of env 0 (nb x 7) | joint angles (12) | action (12) | reward terms (5) | done | termination bits]
    log = []
    obs = task.observations()
    with torch.no_grad(), progress(planned, desc=f"rollout {motion.names[c]}", unit="step", quiet=quiet) as bar:
        while max_frames is None or len(log) < max_frames:
            actions = policy.act_inference(obs, noise).clone()
            obs, rewards, dones, info = task.step(actions)
            r_cpd, _ = score_pairs(mappers, info["p_h"][:1], info["p_r"][:1], cpd_mode)
            terms = {"r_cpd": r_cpd, **info["terms"]}
            total = reward_terms.total({"r_cpd": r_cpd}, weights, rewards[:1])
            bq = wp.to_torch(env.state_0.body_q)[:nb]
            log.append(torch.cat([bq.reshape(-1), env.obs["s_r"][0, S_R_JOINT_POS], actions[0], total,
                                  torch.stack([terms[k][0] for k in PAPER_TERMS]),
                                  dones[:1].to(obs.dtype), info["term_bits"][:1].to(obs.dtype)]))
            bar.update()
            if len(log) % 25 == 0 and bool(torch.stack(log[-25:])[:, -2].any()):
                break
    o = nb * 7
    nj = env.num_joints
    J, A, R = slice(o, o + nj), slice(o + nj, o + 2 * nj), slice(o + 2 * nj, o + 2 * nj + len(REWARD_TERMS))
    rows = torch.stack(log).double().cpu().numpy() if log else np.zeros((0, R.stop + 2))
    terminal = np.full(len(REWARD_TERMS), np.nan)
    reason = "seconds"
    ended = np.flatnonzero(rows[:, -2] > 0)
    if len(ended):  # the step that ended the episode gives the terminal rewards; the env reset after it
        terminal, reason = rows[ended[0], R], _termination(int(rows[ended[0], -1]))
        rows = rows[: ended[0]]
    bq = rows[:, :o].reshape(-1, nb, 7)
    pos = bq[:, :, :3] - origin
    quat = bq[:, :, 3:7] / np.linalg.norm(bq[:, :, 3:7], axis=2, keepdims=True)
    joints, acts, rews = rows[:, J], rows[:, A], rows[:, R]
    T = len(pos)
    clip_obj = motion.clips[c]
    frames = np.arange(1, T + 1)
    human = anchored_human(task, c)[np.minimum(frames, clip_obj.num_frames - 1)]
    markers = []
    if clip_obj.canonical_index is not None:
        from crossloco.motion.skeleton import CANONICAL

        markers = [int(clip_obj.canonical_index[CANONICAL.index(k)])
                   for k in ("left_foot", "right_foot", "left_hand", "right_hand")]
    return Recording(
        clip=clip_obj.name, fps=fps, body_names=names, body_pos=pos, body_quat=quat, joint_angles=joints,
        actions=acts, rewards=rews, human_pos=human,
        human_parents=np.asarray(clip_obj.parents, dtype=np.int64), human_names=list(clip_obj.names),
        termination=reason, terminal_rewards=terminal, clip_frames=frames, human_markers=markers,
        foot_offsets=foot_offsets(names, env.robot.asset()),
        meta={"clip_scale": float(motion.clip_scale_np[c]), "source": str(clip_obj.source), "robot": env.robot.name},
    )  # fmt: skip


def foot_offsets(body_names, asset_path=None) -> np.ndarray:
    """(n_calves, 3) where each calf's foot sits in the calf frame, read from the asset's foot collider
    (``collision_*_foot`` sphere under the calf); (0, 0, -0.25) where the asset has none."""
    from crossloco.robot.embodiment import default_asset

    calves = [n for n in body_names if n.endswith("_calf")]
    out = np.tile(np.array(DEFAULT_FOOT), (len(calves), 1))
    try:
        from pxr import Usd, UsdGeom

        stage = Usd.Stage.Open(str(asset_path or default_asset()))
        root = stage.GetDefaultPrim()
        for k, name in enumerate(calves):
            calf = root.GetChild(name)
            for child in calf.GetChildren() if calf else ():
                if child.GetName().endswith("_foot"):
                    m = UsdGeom.Xformable(child).GetLocalTransformation()
                    out[k] = np.array(m.ExtractTranslation())
    except Exception:  # pragma: no cover - a missing pxr or asset only loses the exact calf length
        pass
    return out


def robot_skeleton(rec: Recording) -> tuple[np.ndarray, list[int], list[str]]:
    """The robot as a stick figure: ``(positions (T, 13 + feet, 3), parents, names)``; the trunk (the first body)
    is the root, hip -> trunk, thigh -> hip, calf -> thigh, and one foot point per calf (its calf frame's foot
    offset)."""
    from crossloco.core.rotations import quat_to_matrix  # xyzw

    names = list(rec.body_names)
    idx = {n: k for k, n in enumerate(names)}
    parents = []
    for n in names:
        leg, _, kind = n.partition("_")
        parent = {"hip": names[0], "thigh": f"{leg}_hip", "calf": f"{leg}_thigh"}.get(kind)
        parents.append(idx[parent] if parent in idx else -1)
    calves = [k for k, n in enumerate(names) if n.endswith("_calf")]
    offs = rec.foot_offsets if rec.foot_offsets is not None else np.tile(DEFAULT_FOOT, (len(calves), 1))
    R = quat_to_matrix(rec.body_quat[:, calves])  # (T, 4, 3, 3)
    feet = rec.body_pos[:, calves] + np.einsum("tkab,kb->tka", R, np.asarray(offs, dtype=np.float64))
    pos = np.concatenate([rec.body_pos, feet], axis=1)
    parents += calves
    names += [names[k].replace("_calf", "_foot") for k in calves]
    return pos, parents, names
