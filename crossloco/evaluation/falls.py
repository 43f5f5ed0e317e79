"""Why an evaluated episode fell: for every fallen episode, what ended it, the robot's state as it fell and over the
second before, and the human motion it was following at that moment, against the ranges of the training clips.

:class:`FallRecorder` runs beside :func:`crossloco.evaluation.evaluate.evaluate`'s loop on the device (no host
sync per step): a ring buffer of the last ``window`` steps of ||tau||, max |tau| / effort limit and the count of
joints beyond their limits, written only while the env's first episode lasts (a fallen env keeps the window up to its
fall), and, at each env's first fall, the termination bits, the final s_r and s̄_root, and every watched collider's
clearance above the ground. :meth:`FallRecorder.reports` turns
them into one row per fallen episode (``falls.csv``):

* ``cause``: the termination bits of ``kernels/terminations`` that count as a fall (contact, low base, non-finite,
  solver overflow); ``bodies``: the watched colliders (trunk, hips, thighs) within the contact margin of the ground;
* ``base_height_m``, ``roll_deg``, ``pitch_deg`` (from s_r's heading-free quaternion), ``root_distance_m`` and
  ``heading_error_deg`` (the base against s̄_root: e_root as a distance and an angle);
* over the last ``window_s``: ``torque_mean_nm`` (mean ||tau||), ``torque_peak_ratio`` (max |tau_j| over the
  joint's effort limit; 1 is saturation), ``limit_steps`` (joint-steps beyond the joint limits);
* the pushes (domain randomisation's base kicks, e.g. `crossloco robustness`'s push conditions): ``pushes`` (how
  many the episode received up to its fall), and of the last one ``since_push_s`` (from the push to the fall),
  ``push_speed_mps`` and ``push_heading_deg`` (its direction against the base's heading as it landed: 0 forwards,
  90 to the left, ±180 backwards); empty without a push;
* the human at the fall's clip frame: ``human_speed_mps`` (planar root speed), ``human_turn_dps`` (yaw rate),
  ``human_root_height_m`` (pelvis height, the clip's own metres) and the largest speed and |yaw rate| over the last
  ``window_s`` (``human_speed_max_mps``, ``human_turn_max_dps``);
* ``outside_training``: which of those leave the range that the training clips cover anywhere (the window's max
  speed or |yaw rate| above every training frame's, the pelvis height outside the training frames' [min, max]),
  and ``pose_dims_outside``: how many of the 23 p_h dimensions at the fall frame lie outside the training frames'
  [min, max]; and how rare that motion was in training, as shares of the training frames (from their recorded
  quantiles): ``train_share_faster`` (at least the window's largest speed), ``train_share_turning_faster`` (at
  least its largest |yaw rate|) and ``train_share_as_low`` (the pelvis at most this high). One fast frame sets a
  range; the share says whether training saw such motion for seconds or for a frame. The ranges are the policy's
  own record of its training clips where it has one (a run saves it,
  :func:`crossloco.motion.coverage.training_ranges`), else those of the evaluated set's training split; a set
  whose clips are all held out and a policy without the record leave both ``unknown`` (comparing the clips with
  themselves would say that nothing is outside), and a record without quantiles (written before they were kept)
  leaves the shares ``unknown``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp

from crossloco.core.rotations import quat_to_matrix
from crossloco.kernels.terminations import TERM_CONTACT, TERM_LOW_BASE, TERM_NONFINITE, TERM_OVERFLOW
from crossloco.motion.coverage import frame_motion, share_at_least, share_at_most, training_ranges
from crossloco.sim.layout import S_R_JOINT_POS

__all__ = ["FallRecorder", "FALL_CAUSES", "FALL_COLUMNS", "PUSH_SIDES", "PUSHED_S", "RARE", "UNKNOWN", "push_side",
           "summarize_falls"]

FALL_CAUSES = (("contact", int(TERM_CONTACT)), ("low base", int(TERM_LOW_BASE)), ("non-finite", int(TERM_NONFINITE)),
               ("solver overflow", int(TERM_OVERFLOW)))
FALL_COLUMNS = ("clip", "split", "start_s", "fall_s", "clip_time_s", "cause", "bodies", "base_height_m", "roll_deg",
                "pitch_deg", "root_distance_m", "heading_error_deg", "torque_mean_nm", "torque_peak_ratio",
                "limit_steps", "pushes", "since_push_s", "push_speed_mps", "push_heading_deg", "human_speed_mps",
                "human_speed_max_mps", "human_turn_dps", "human_turn_max_dps", "human_root_height_m",
                "outside_training", "pose_dims_outside", "train_share_faster", "train_share_turning_faster",
                "train_share_as_low")
DEG = 180.0 / math.pi
UNKNOWN = "unknown"  # outside_training, pose_dims_outside and the shares when no training range is known
RARE = 0.01  # a fall's motion is rare in training when fewer than this share of the training frames are like it
PUSHED_S = 1.0  # a fall this soon after a push is counted as following it (summarize_falls)
# the side a push kicked towards, by push_heading_deg: [low, high) in degrees, the rest backwards
PUSH_SIDES = (("forwards", -45.0, 45.0), ("to the left", 45.0, 135.0), ("to the right", -135.0, -45.0))
SHARES = FALL_COLUMNS[-3:]


class FallRecorder:
    """``FallRecorder(env, window_steps)``: call :meth:`record` once per evaluated step, after ``task.step``."""

    def __init__(self, env, window_steps: int):
        n, dev = env.num_envs, env.torch_device
        self.env, self.W = env, max(int(window_steps), 1)
        self.tau = wp.to_torch(env.tau)  # the torques of the step's last physics substep
        self.effort = torch.as_tensor(np.asarray(env.effort_limit), dtype=torch.float32, device=dev).clamp(min=1e-6)
        self.lower = torch.as_tensor(np.asarray(env.joint_lower), dtype=torch.float32, device=dev)
        self.upper = torch.as_tensor(np.asarray(env.joint_upper), dtype=torch.float32, device=dev)
        z = lambda *shape: torch.zeros(*shape, device=dev)  # noqa: E731
        # ||tau||, max |tau| / effort, joints beyond limits, row t % W, written only while the env is in its first
        # episode: after a fall its rows stay those of the last W steps up to the fall
        self.hist = z(3, self.W, n)
        self.valid = torch.zeros(self.W, n, dtype=torch.bool, device=dev)
        self.fall_step = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.bits = torch.zeros(n, dtype=torch.int32, device=dev)
        self.s_r = z(n, env.s_r_dim)
        self.root, self.root_ref = z(n, 5), z(n, 5)
        self.clearance = z(n, len(env.watched_bodies))
        # the last push while the env is in its first episode: its step, kick and the base heading
        self.push_step = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.push_kick, self.push_psi = z(n, 2), z(n)

    def record(self, t: int, alive: torch.Tensor, result_info: dict, final_obs: dict, kick=None, landed=None) -> None:
        """Step ``t`` (0-based) ended; ``alive``: the envs still in their first episode before it; ``kick`` (N, 2) this
        step's push [m/s] and ``landed`` (N,) where one reached the base (both None when the env does not push)."""
        env, w = self.env, t % self.W
        tau, q = self.tau, final_obs["s_r"][:, S_R_JOINT_POS]
        step = torch.stack([tau.norm(dim=1), (tau.abs() / self.effort).amax(dim=1),
                            ((q < self.lower) | (q > self.upper)).float().sum(dim=1)])
        self.hist[:, w] = torch.where(alive, step, self.hist[:, w])
        self.valid[w] |= alive
        if landed is not None:
            hit = alive & landed
            self.push_step = torch.where(hit, torch.full_like(self.push_step, t), self.push_step)
            self.push_kick = torch.where(hit[:, None], kick, self.push_kick)
            self.push_psi = torch.where(hit, final_obs["root"][:, 4], self.push_psi)
        new = alive & result_info["falls"]
        self.fall_step = torch.where(new, torch.full_like(self.fall_step, t), self.fall_step)
        self.bits = torch.where(new, result_info["term_bits"].to(self.bits.dtype), self.bits)
        col = new[:, None]
        self.s_r = torch.where(col, final_obs["s_r"], self.s_r)
        self.root = torch.where(col, final_obs["root"], self.root)
        self.root_ref = torch.where(col, env.root_reference, self.root_ref)
        self.clearance = torch.where(col, env.watched_clearance(), self.clearance)

    def reports(self, motion, clip_of_env, start_frame, margin: float, policy_dt: float, splits,
                ranges: dict | None = None, pushes=None) -> list[dict]:
        """One row (:data:`FALL_COLUMNS`) per env that fell, in env order. ``clip_of_env`` / ``start_frame``: each
        env's clip index and first frame; ``margin``: the contact margin [m] of ``ground_contacts``; ``ranges``:
        the policy's training ranges (:func:`crossloco.motion.coverage.training_ranges`; None: those of
        ``motion``'s training split); ``pushes`` (N,): the pushes each env's first episode received (None: 0)."""
        fall = self.fall_step.cpu().numpy()
        if not (fall >= 0).any():
            return []
        bits, s_r = self.bits.cpu().numpy(), self.s_r.cpu().numpy()
        root, ref, clear = self.root.cpu().numpy(), self.root_ref.cpu().numpy(), self.clearance.cpu().numpy()
        hist, valid = self.hist.cpu().numpy(), self.valid.cpu().numpy()
        pushes = np.zeros(len(fall)) if pushes is None else np.asarray(pushes)
        push_step = self.push_step.cpu().numpy()
        push_kick, push_psi = self.push_kick.cpu().numpy(), self.push_psi.cpu().numpy()
        ranges = ranges if ranges is not None else training_ranges(motion.clips, splits)
        rate = motion.cfg.rate_hz
        rows = []
        for i in np.flatnonzero(fall >= 0):
            c = int(clip_of_env[i])
            clip = motion.clips[c]
            frames_per_step = policy_dt * rate
            f_end = min(int(round(int(start_frame[i]) + (fall[i] + 1) * frames_per_step)), clip.num_frames - 1)
            f_begin = max(int(round(f_end - self.W * frames_per_step)), 0)
            speed, turn, height = frame_motion(clip)
            x, y, z, qw = s_r[i, 1:5]
            R = quat_to_matrix(np.array([x, y, z, qw]))
            roll, pitch = math.atan2(R[2, 1], R[2, 2]), math.asin(float(np.clip(-R[2, 0], -1.0, 1.0)))
            dpsi = (ref[i, 4] - root[i, 4] + math.pi) % (2 * math.pi) - math.pi
            v = valid[:, i]
            h = hist[:, v, i] if v.any() else np.zeros((3, 1))
            speed_max = float(speed[f_begin:f_end + 1].max())  # over the window before the fall
            turn_max = float(np.abs(turn[f_begin:f_end + 1]).max())
            root_h = float(height[f_end])
            outside, pose_out = _outside(ranges, speed_max, turn_max, root_h, clip.p_h[f_end])
            rows.append({
                "clip": motion.names[c], "split": splits[c], "start_s": int(start_frame[i]) / rate,
                "fall_s": float((fall[i] + 1) * policy_dt), "clip_time_s": f_end / rate,
                "cause": "+".join(name for name, bit in FALL_CAUSES if bits[i] & bit) or "other",
                "bodies": "+".join(sorted({b for b, d in zip(self.env.watched_bodies, clear[i]) if d < margin})),
                "base_height_m": float(s_r[i, 0]), "roll_deg": roll * DEG, "pitch_deg": pitch * DEG,
                "root_distance_m": float(np.hypot(*(ref[i, :2] - root[i, :2]))), "heading_error_deg": float(dpsi) * DEG,
                "torque_mean_nm": float(h[0].mean()), "torque_peak_ratio": float(h[1].max()),
                "limit_steps": int(h[2].sum()),
                **_last_push(int(pushes[i]), int(push_step[i]), push_kick[i], float(push_psi[i]), int(fall[i]),
                             policy_dt),
                "human_speed_mps": float(speed[f_end]), "human_speed_max_mps": speed_max,
                "human_turn_dps": float(turn[f_end]) * DEG, "human_turn_max_dps": turn_max * DEG,
                "human_root_height_m": root_h, "outside_training": outside, "pose_dims_outside": pose_out,
                **_shares(ranges, speed_max, turn_max, root_h),
            })  # fmt: skip
        return rows


def _last_push(pushes: int, step: int, kick, psi: float, fall_step: int, policy_dt: float) -> dict:
    """The push columns of one fall: the count and, of the last push (landed before step ``step``'s physics), the
    time to the fall's step end, its speed and its direction in the base's heading frame (empty without a push)."""
    if step < 0:
        return {"pushes": pushes, "since_push_s": "", "push_speed_mps": "", "push_heading_deg": ""}
    heading = (math.atan2(float(kick[1]), float(kick[0])) - psi + math.pi) % (2 * math.pi) - math.pi
    return {"pushes": pushes, "since_push_s": (fall_step - step + 1) * policy_dt,
            "push_speed_mps": float(np.hypot(*kick)), "push_heading_deg": heading * DEG}


def _outside(ranges: dict | None, speed_max: float, turn_max: float, root_h: float, p_h) -> tuple[str, object]:
    """``(outside_training, pose_dims_outside)`` of one fall against ``ranges`` (:data:`UNKNOWN` without)."""
    if ranges is None:
        return UNKNOWN, UNKNOWN
    outside = []
    if speed_max > ranges["speed_max"]:
        outside.append("speed")
    if turn_max > ranges["turn_max"]:
        outside.append("turn")
    if not ranges["root_height"][0] <= root_h <= ranges["root_height"][1]:
        outside.append("root height")
    pose_out = int(((p_h < np.asarray(ranges["p_h_min"])) | (p_h > np.asarray(ranges["p_h_max"]))).sum())
    return "+".join(outside), pose_out


def _shares(ranges: dict | None, speed_max: float, turn_max: float, root_h: float) -> dict:
    """The share of training frames at least as fast, turning at least as fast and with the pelvis at most as high
    as one fall's motion (:data:`UNKNOWN` without the recorded quantiles)."""
    if ranges is None or "speed_quantiles" not in ranges:
        return dict.fromkeys(SHARES, UNKNOWN)
    return {"train_share_faster": share_at_least(ranges["speed_quantiles"], speed_max),
            "train_share_turning_faster": share_at_least(ranges["turn_quantiles"], turn_max),
            "train_share_as_low": share_at_most(ranges["root_height_quantiles"], root_h)}


def summarize_falls(rows: list[dict], episodes: int) -> dict:
    """Counts over ``rows`` (:meth:`FallRecorder.reports`) of ``episodes`` evaluated episodes: falls, per cause, per
    body touching, how many fell while the human left the training range (any of speed, turn, root height;
    ``outside_unknown``: those without a known range), and how many fell in motion that fewer than :data:`RARE` of
    the training frames match in one of the three shares (``rare_in_training``; None where no share is known),
    and how many came within :data:`PUSHED_S` of a push (``after_push``; None where no episode was pushed) with
    those counted by the side the push kicked towards (``after_push_by_side``, :data:`PUSH_SIDES`)."""
    by_cause, by_body = {}, {}
    for r in rows:
        for c in r["cause"].split("+"):
            by_cause[c] = by_cause.get(c, 0) + 1
        for b in filter(None, r["bodies"].split("+")):
            by_body[b] = by_body.get(b, 0) + 1
    return {"episodes": episodes, "falls": len(rows), "by_cause": by_cause, "by_body": by_body,
            "outside_training": sum(1 for r in rows if r["outside_training"] not in ("", UNKNOWN)),
            "outside_unknown": sum(1 for r in rows if r["outside_training"] == UNKNOWN),
            "rare_in_training": _rare(rows), **_after_push(rows)}


def push_side(heading_deg: float) -> str:
    """The side of the base a push kicked towards (:data:`PUSH_SIDES`, else "backwards")."""
    return next((name for name, low, high in PUSH_SIDES if low <= heading_deg < high), "backwards")


def _after_push(rows: list[dict]) -> dict:
    if not any(r.get("pushes") for r in rows):
        return {"after_push": None, "after_push_by_side": None}
    soon = [r for r in rows if r.get("since_push_s") not in (None, "") and float(r["since_push_s"]) <= PUSHED_S]
    sides = [push_side(float(r["push_heading_deg"])) for r in soon]
    return {"after_push": len(soon),
            "after_push_by_side": {name: sides.count(name) for name in (*(n for n, _, _ in PUSH_SIDES), "backwards")}}


def _rare(rows: list[dict]) -> int | None:
    known = [r for r in rows if all(r.get(k, UNKNOWN) != UNKNOWN for k in SHARES)]
    if rows and not known:
        return None
    return sum(1 for r in known if min(r[k] for k in SHARES) < RARE)
