"""Streaming control: human poses arrive one frame at a time, the robot gets joint targets every 50 Hz step.

A trained policy needs ``x_h``, the human's *future* (1/30, 2/30, 1/3 and 1 s ahead). A live stream has
no future, so :class:`FeatureStream` predicts it from the recent past with a constant-twist model: the
human keeps the current pose relative to the root (``p_h``), the current root velocity and yaw rate in
its heading frame, and every keypoint keeps its velocity relative to that frame. Then for an offset
``d`` the future ``p_h`` is today's, the future velocities are today's rotated by ``yaw_rate * d`` (the
heading turns under them), and the result is expressed in the current heading frame like the true
``x_h`` (``crossloco.motion.human.human_feature``). Velocities are backward differences over ``velocity_window_s``
of the stream's own timestamps, so any input rate works.

The stream also gives s̄_root, where the robot should be (:meth:`FeatureStream.root_reference`): the
human's planar path since the first frame, scaled and rotated as in training. The simulated robot's
r_root scores it, and a policy trained with ``env.observe_root_error`` sees e_root from it.

Input frames (JSON lines on stdin or as UDP datagrams, one frame each)::

    {"t": 12.34, "joints": {"root": [x, y, z], "spine": [...], ..., "right_foot": [...]}}
    {"t": 12.36, "positions": [[x, y, z], ... 15 rows in crossloco.motion.skeleton.CANONICAL order]}

``t`` in seconds (any origin, increasing), positions in metres, Z up. Malformed lines, NaN/inf, missing
joints, positions beyond 10 km, times beyond 1e10 s, frames older than the newest one and frames more than
5 s ahead of the stream's clock (:class:`FeatureStream`), and on a live source all but the newest
:data:`MAX_FRAMES_PER_STEP` frames of one control step (:func:`live`), are dropped and counted, never fatal: whatever
bytes arrive are a frame or a counted drop. A frame is at most 16 kB long (``drive_io.MAX_FRAME_BYTES``)
and holds at most :data:`MAX_BRACKETS` brackets, which bounds its nesting before it is parsed; a number
that does not fit a float (a 400-digit integer) makes it malformed. When no frame has been accepted for
``stale_s`` of the receiver's clock the controller holds its last command (or the default pose) and says
so in its output (``"held": true``).

Output, one JSON line per control step: ``{"t", "q_target" (12, rad, JOINT order), "action" (12),
"held", "frames", "dropped"}``. The robot state ``s_r`` comes from the policy's robot, simulated; the controller
steps it with its own targets (a hardware bridge would put the real robot's state here instead).
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch
import warp as wp

from crossloco.core.rotations import heading_of_matrix, yaw_matrix
from crossloco.learn.mappers import score_pairs
from crossloco.motion.human import (MIN_HIP_HEIGHT, angular_velocity, human_pose, pelvis_frame, reference_root,
                                    standing_hip_height)
from crossloco.motion.skeleton import CANONICAL
from crossloco.sim import reward_terms
from crossloco.sim.history import SRHistory
from crossloco.sim.layout import S_R_JOINT_POS, policy_input

from .drive_io import MAX_FRAME_BYTES

__all__ = ["parse_frame", "FeatureStream", "DriveController", "StreamStats", "extrapolated_features", "replay", "live", "recording"]

MAX_BRACKETS = 64  # '[' and '{' in a frame (17 in either format): bounds its nesting before json parses it
MAX_COORD = 1e4  # [m] a frame with a position farther than this from the origin is dropped as malformed
MAX_TIME = 1e10  # [s] |t| beyond this is refused like NaN (Unix time is 1.8e9 s; float keeps 2 us up to here)
MAX_FRAMES_PER_STEP = 8  # live frames parsed per control step, the newest; more (a flood) would slow the loop down
def usable_time(t: float) -> bool:
    """A frame time the stream can order: finite and within ±:data:`MAX_TIME`."""
    return math.isfinite(t) and abs(t) <= MAX_TIME


_KP = [CANONICAL.index(k) for k in ("left_hand", "right_hand", "left_elbow", "right_elbow", "left_foot", "right_foot")]


@dataclass
class StreamStats:
    frames: int = 0  # accepted
    malformed: int = 0  # not JSON, wrong shape, missing joints, collapsed legs, positions beyond MAX_COORD
    nonfinite: int = 0  # NaN or inf in the time or a position, or |t| > MAX_TIME
    out_of_order: int = 0  # not after the newest accepted frame
    far_ahead: int = 0  # more than FeatureStream.max_ahead_s ahead of the stream's clock
    superseded: int = 0  # a live source sent more than MAX_FRAMES_PER_STEP frames in one control step: the older ones
    held_steps: int = 0  # control steps that held the last command
    restarts: int = 0  # a stale stream started again at a frame out of its order (FeatureStream.push)

    @property
    def dropped(self) -> int:
        return self.malformed + self.nonfinite + self.out_of_order + self.far_ahead + self.superseded


def parse_frame(line: str | bytes | dict) -> tuple[float, np.ndarray]:
    """``(t, joints (15, 3))`` from one JSON frame (see the module docstring); raises ValueError, and nothing else,
    for anything that is not one (too long, nested too deep, numbers too large for a float, wrong types)."""
    if not isinstance(line, (dict, str, bytes, bytearray)):
        raise ValueError(f"a frame is a JSON line, not {type(line).__name__}")
    if not isinstance(line, dict):
        raw = line.encode("utf-8", "replace") if isinstance(line, str) else bytes(line)
        if len(raw) > MAX_FRAME_BYTES:
            raise ValueError(f"a frame is at most {MAX_FRAME_BYTES} bytes, got {len(raw)}")
        if raw.count(b"[") + raw.count(b"{") > MAX_BRACKETS:
            raise ValueError(f"a frame holds at most {MAX_BRACKETS} brackets")
    try:
        return _frame_fields(line if isinstance(line, dict) else json.loads(raw))
    except (TypeError, KeyError, OverflowError, RecursionError) as exc:  # whatever the bytes were: a drop
        raise ValueError(f"not a frame ({type(exc).__name__}: {exc})") from None


def _frame_fields(msg) -> tuple[float, np.ndarray]:
    if not isinstance(msg, dict) or "t" not in msg:
        raise ValueError("a frame is a JSON object with a time 't'")
    if "positions" in msg:
        pos = np.asarray(msg["positions"], dtype=np.float64)
    elif isinstance(msg.get("joints"), dict):
        missing = [c for c in CANONICAL if c not in msg["joints"]]
        if missing:
            raise ValueError(f"frame lacks joints {missing}")
        pos = np.asarray([msg["joints"][c] for c in CANONICAL], dtype=np.float64)
    else:
        raise ValueError("a frame needs 'positions' (15 x 3) or 'joints' {name: [x, y, z]}")
    if pos.shape != (len(CANONICAL), 3):
        raise ValueError(f"positions must be {len(CANONICAL)} x 3, got {pos.shape}")
    return float(msg["t"]), pos


def extrapolated_features(p_h: np.ndarray, v_h: np.ndarray, w: np.ndarray, kp_v_h: np.ndarray, offsets_s) -> np.ndarray:
    """``x_h`` (47 K) under the constant-twist model: ``p_h`` (23), root velocity ``v_h`` (3) and keypoint
    velocities ``kp_v_h`` (6, 3) in the current heading frame, world angular velocity ``w`` (3)."""
    out = []
    for d in offsets_s:
        R = yaw_matrix(np.array(w[2] * d))
        out.append(np.concatenate([p_h, R @ v_h, w, (kp_v_h @ R.T).reshape(18)]))
    return np.concatenate(out)


class FeatureStream:
    """Human frames in, ``p_h`` (23) and predicted ``x_h`` (188) out.

    Times: a frame's ``t`` is the sender's clock. The *stream's clock* is the receiver's: a live source passes
    ``now`` (the receiver's clock at arrival, in stream time: :func:`live` aligns the wall clock to the first
    frame) to :meth:`push`; a replayed one has no other clock than its frames' times. A time that is not
    finite or beyond ±:data:`MAX_TIME` (1e10 s) is refused (``nonfinite``), and so is a frame whose ``t`` is
    more than ``max_ahead_s`` (5 s) ahead of the stream's clock (``far_ahead``; the clock is the newest
    accepted frame's ``t``, or ``now`` if later): one frame at t = 1e300 must not put every later frame out
    of order. Staleness is measured on the receiver's clock too: the stream is stale when no frame has been
    *accepted* for ``stale_s`` of it, whatever the frames' own times say, so a stream that stops (or whose
    frames are all refused, or repeat the last one) is always held. A live stream that is stale starts again at
    its next valid frame more than ``max_ahead_s`` behind or ahead of the newest accepted one (the sender
    restarted its clock, or the last accepted frame was wrong): the velocity window restarts there, ``stats.restarts`` counts
    it. A late or repeated frame never restarts it."""

    def __init__(self, offsets_s=(1 / 30, 2 / 30, 10 / 30, 1.0), velocity_window_s: float = 0.1, stale_s: float = 0.5,
                 robot_base_height: float | None = None, max_ahead_s: float = 5.0):
        self.offsets_s = tuple(offsets_s)
        if robot_base_height is None:  # the default robot's (crossloco.robot.embodiment.motion_base_height)
            from crossloco.config import EnvConfig, MotionConfig
            from crossloco.robot.embodiment import motion_base_height

            robot_base_height = motion_base_height(MotionConfig(), EnvConfig.robot)
        self.robot_base_height = robot_base_height  # numerator of s̄_root's scale (MotionConfig.robot_base_height)
        self.window = velocity_window_s
        self.stale_s = stale_s
        self.max_ahead_s = max_ahead_s
        self.frames: deque[tuple[float, np.ndarray]] = deque()
        self._received = None  # the stream's clock when the newest frame was accepted
        self.stats = StreamStats()
        self._anchor = None  # ([x, y, vx, vy, heading], scale) of the frame s̄_root starts from
        self._last = None  # _window() of the newest frame

    def clock(self, now: float | None = None) -> float | None:
        """The stream's clock: the newest accepted frame's time, or ``now`` (the receiver's) if later."""
        if not self.frames:
            return now
        return self.frames[-1][0] if now is None else max(self.frames[-1][0], now)

    def is_far_ahead(self, t: float, now: float | None = None) -> bool:
        """Whether a frame at ``t`` is more than ``max_ahead_s`` ahead of the stream's clock (never before the first
        frame, when there is no clock yet)."""
        clock = self.clock(now)
        return clock is not None and t > clock + self.max_ahead_s

    def push(self, t: float, joints: np.ndarray, now: float | None = None) -> bool:
        """Add a frame received at the stream's clock ``now`` (None: at its own time ``t``, as in a replay);
        returns False (and counts why) if it is dropped (class docstring)."""
        joints = np.asarray(joints, dtype=np.float64)
        if not (usable_time(t) and np.isfinite(joints).all()):
            self.stats.nonfinite += 1
            return False
        if np.abs(joints).max() > MAX_COORD or not standing_hip_height(joints[None]) > MIN_HIP_HEIGHT:
            self.stats.malformed += 1  # collapsed legs: no scale for s̄_root (it divides by the hip height)
            return False
        restart = False
        if self.frames and (t <= self.frames[-1][0] or self.is_far_ahead(t, now)):
            far = abs(t - self.frames[-1][0]) > self.max_ahead_s  # a new clock, not a late or repeated frame
            if now is None or not far or not self.is_stale(now):
                if t <= self.frames[-1][0]:
                    self.stats.out_of_order += 1
                else:
                    self.stats.far_ahead += 1
                return False
            self.frames.clear()  # a stale live stream starts again here, on the sender's clock (live() realigns)
            self._last = None
            self.stats.restarts += 1
            restart = True
        self.frames.append((t, joints))
        self._received = t if now is None or restart else now
        while len(self.frames) > 2 and self.frames[1][0] <= t - max(self.window, 1e-9) * 3:
            self.frames.popleft()
        self.stats.frames += 1
        return True

    def push_line(self, line, now: float | None = None) -> bool:
        try:
            t, joints = parse_frame(line)
        except ValueError:  # parse_frame raises nothing else
            self.stats.malformed += 1
            return False
        return self.push(t, joints, now)

    @property
    def latest_time(self) -> float | None:
        return self.frames[-1][0] if self.frames else None

    def is_stale(self, now: float) -> bool:
        """No frame accepted for more than ``stale_s`` of the stream's clock ``now`` (class docstring)."""
        return not self.frames or now - self._received > self.stale_s

    def _window(self):
        """``(t0, c0, t1, c1, R)``: the newest frame, the one ``velocity_window_s`` before it (itself if alone) and
        their pelvis frames R (2, 3, 3). Computed once per newest frame: features() and root_reference() share it."""
        t1, c1 = self.frames[-1]
        if self._last is None or self._last[2] != t1:  # times strictly increase, so t1 names the newest frame
            old = [f for f in self.frames if f[0] <= t1 - self.window] or [self.frames[0]]
            t0, c0 = old[-1]
            self._last = (t0, c0, t1, c1, pelvis_frame(np.stack([c0, c1])))
        return self._last

    def features(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(x_h (188,), p_h (23,))`` float32 from the newest frame and the one ``velocity_window_s`` before."""
        if not self.frames:
            return None
        t0, c0, t1, c1, R = self._window()
        p_h = human_pose(c1[None], R[1:])[0]
        dt = t1 - t0
        if dt <= 0:  # one frame so far: standing still
            v = np.zeros(3)
            w = np.zeros(3)
            kp_v = np.zeros((6, 3))
        else:
            v = (c1[0] - c0[0]) / dt
            w = angular_velocity(R, dt)[1]
            kp_v = (c1[_KP] - c0[_KP]) / dt
        yaw_inv = yaw_matrix(-heading_of_matrix(R[1]))
        x_h = extrapolated_features(p_h, yaw_inv @ v, w, kp_v @ yaw_inv.T, self.offsets_s)
        return x_h.astype(np.float32), p_h.astype(np.float32)

    def reanchor(self) -> None:
        """Start s̄_root again at the newest frame (the robot was reset to its spawn pose)."""
        self._anchor = None

    def root_reference(self) -> np.ndarray | None:
        """s̄_root (5,) float32 ``[x, y, vx, vy, heading]`` of the newest frame, the stream's version of
        ``crossloco.kernels.motion.reference_frame`` (by :func:`crossloco.motion.human.reference_root`): the human
        root's planar displacement since the anchor frame and its velocity, rotated into the anchor's heading
        frame and scaled by robot base height / human standing hip height; the heading relative to the anchor's. The robot spawns at its origin facing +x,
        so this is where it should be now. The anchor is the first frame (again after :meth:`reanchor`); the
        hip height is measured on it (:func:`crossloco.motion.human.standing_hip_height`, from the leg lengths).
        Unlike training, the trajectory is not low-passed (a live stream has no future to smooth with)."""
        if not self.frames:
            return None
        t0, c0, t1, c1, R = self._window()
        v = (c1[0, :2] - c0[0, :2]) / (t1 - t0) if t1 > t0 else np.zeros(2)
        now = np.array([*c1[0, :2], *v, heading_of_matrix(R[1])])  # [x, y, vx, vy, heading]
        if self._anchor is None:
            self._anchor = (now, self.robot_base_height / standing_hip_height(c1[None]))
        anchor, scale = self._anchor
        return reference_root(np.stack([anchor, now]), 1, 0, scale).astype(np.float32)


@dataclass
class DriveController:
    """Policy + simulated robot + feature stream; :meth:`step` is one 50 Hz control step."""

    policy: torch.nn.Module  # ActorCritic (act_inference)
    env: object  # QuadrupedEnv with one env (s_r source, and the live simulation)
    stream: FeatureStream
    last_action: torch.Tensor = field(default=None)
    record: bool = False  # keep every step's robot and human pose for :meth:`recording` (USD export)
    noise: torch.Generator | None = None  # sample the actions from pi with it (networks.action_noise); None: the mean
    mappers: object = None  # Mappers: score r_cpd of the recorded steps (0 without)
    cpd_mode: str = "crossloco"  # MapperConfig.cpd_mode of the policy's run

    def __post_init__(self):
        if self.last_action is None:
            self.last_action = torch.zeros(1, self.env.num_joints)
        self.env.reset()
        # a policy that reads its last k s_r (crossloco/sim/history.py)
        self.history = SRHistory.starting_at(self.env.obs["s_r"], self.env.cfg.s_r_history)
        self._frames: list[tuple] = []

    def step(self, now: float) -> dict:
        """One control step at stream time ``now``: a fresh command, or the last one held if the stream is stale."""
        held = self.stream.is_stale(now)
        feats = None if held else self.stream.features()
        if feats is None:
            held = True
            self.stream.stats.held_steps += 1
            action = self.last_action
        else:
            # s̄_root from the stream: the env's r_root scores it, and the policy may observe e_root (3)
            self.env.root_reference[0] = torch.from_numpy(self.stream.root_reference())
            e_root = self.env.root_error(self.env.root_ref) if self.env.cfg.observe_root_error else None
            history = None if self.history is None else self.history.flat()
            obs = policy_input(self.env.obs["s_r"], torch.from_numpy(feats[0])[None], e_root, history)
            with torch.no_grad():
                action = self.policy.act_inference(obs, self.noise)
            if not bool(torch.isfinite(action).all()):
                held, action = True, self.last_action
                self.stream.stats.held_steps += 1
            self.last_action = action.clone()
        if self.history is not None:  # every control step, held or not: the robot's state moves on either way
            self.history.push(self.env.obs["s_r"])
        step = self.env.step(action)
        rewards, dones = step.rewards, step.dones
        if self.history is not None:
            self.history.restart(self.env.obs["s_r"], dones)
        if bool(dones[0]):  # the robot fell and respawned at its origin: s̄_root starts again from here
            self.stream.reanchor()
        if self.record and self.stream.frames:
            nb = self.env.bodies_per_env
            bq = wp.to_torch(self.env.state_0.body_q)[:nb].double().numpy().copy()
            r_cpd = 0.0
            if self.mappers is not None and feats is not None:  # the pair of the step: the stream's p_h, p_r before any reset
                r_cpd = float(score_pairs(self.mappers, torch.from_numpy(feats[1])[None], step.final_obs["p_r"],
                                          self.cpd_mode)[0][0])
            terms = {"r_cpd": r_cpd, **{k: float(rewards[k][0]) for k in reward_terms.ENV_TERMS}}
            total = reward_terms.total({"r_cpd": r_cpd}, reward_terms.weights(self.env.cfg.reward), float(rewards["total"][0]))
            r = [total, *(terms[k] for k in reward_terms.PAPER_TERMS)]  # the recording's columns (export.rollout)
            self._frames.append((bq, self.env.obs["s_r"][0, S_R_JOINT_POS].double().numpy().copy(),
                                 action[0].double().numpy().copy(), r, self.stream.frames[-1][1].copy()))
        q = self.env.pd_targets(action)[0]
        s = self.stream.stats
        return {"t": round(now, 4), "q_target": [round(v, 5) for v in q.tolist()], "action": [round(v, 5) for v in action[0].tolist()],
                "held": held, "frames": s.frames, "dropped": s.dropped}


CANONICAL_PARENTS = np.array([-1, 0, 1, 1, 3, 4, 1, 6, 7, 0, 9, 10, 0, 12, 13])  # the canonical joints as a stick figure


def recording(controller: DriveController, name: str = "drive"):
    """The controller's recorded steps as a :class:`crossloco.export.rollout.Recording` (for ``write_usd``): robot body
    poses relative to the env origin, and the streamed human anchored at its first recorded frame."""
    from crossloco.export.rollout import Recording, body_names, foot_offsets

    if not controller._frames:
        raise ValueError("nothing was recorded (DriveController(record=True) and at least one step with a frame)")
    env = controller.env
    names = body_names(env)
    origin = env.env_origin.numpy()[0].astype(np.float64)
    bq = np.stack([f[0] for f in controller._frames])
    human = np.stack([f[4] for f in controller._frames])
    R0 = pelvis_frame(human[:1].copy())[0]
    yaw0 = yaw_matrix(-heading_of_matrix(R0))
    human = (human - np.array([*human[0, 0, :2], 0.0])) @ yaw0.T
    markers = [CANONICAL.index(k) for k in ("left_foot", "right_foot", "left_hand", "right_hand")]
    return Recording(
        clip=name, fps=50.0, body_names=names, body_pos=bq[:, :, :3] - origin,
        body_quat=bq[:, :, 3:7] / np.linalg.norm(bq[:, :, 3:7], axis=2, keepdims=True),
        joint_angles=np.stack([f[1] for f in controller._frames]), actions=np.stack([f[2] for f in controller._frames]),
        rewards=np.array([f[3] for f in controller._frames]), human_pos=human, human_parents=CANONICAL_PARENTS,
        human_names=list(CANONICAL), termination="stream_end", human_markers=markers,
        foot_offsets=foot_offsets(names, env.robot.asset()),
    )  # fmt: skip


def replay(controller: DriveController, frames, rate_hz: float = 50.0, emit=print, max_seconds: float | None = None,
           realtime: bool = False, should_stop=None) -> StreamStats:
    """Drive from recorded or piped frames (raw JSON lines or ``(t, joints)`` tuples), on the frames' own clock.

    Before a frame at time ``t`` is accepted, every control step due before ``t`` runs on what had arrived
    until then, so a gap in the stream is seen as one (stale frames, held commands) and frames that come
    late or out of order are dropped, and so are frames more than ``max_ahead_s`` after the newest accepted
    one (:class:`FeatureStream`; the shipped recorded sources are evenly timed). ``realtime`` paces the steps
    to the wall clock. ``should_stop()`` (if given) is asked before every step; True ends the replay there.
    """
    stream, dt = controller.stream, 1.0 / rate_hz
    next_step = t0 = None
    wall0 = time.perf_counter()
    stop = should_stop or (lambda: False)

    def run_until(t_stop):
        nonlocal next_step
        while next_step < t_stop and (max_seconds is None or next_step - t0 < max_seconds) and not stop():
            if realtime:
                delay = (next_step - t0) - (time.perf_counter() - wall0)
                if delay > 0:
                    time.sleep(delay)
            emit(controller.step(next_step))
            next_step += dt

    for item in frames:
        try:
            t, joints = item if isinstance(item, tuple) else parse_frame(item)
        except ValueError:  # parse_frame raises nothing else
            stream.stats.malformed += 1
            continue
        if not usable_time(t):  # checked before the steps up to t run (push checks it again, with the joints)
            stream.stats.nonfinite += 1
            continue
        if stream.is_far_ahead(t):  # the frames' times are the only clock: a jump to t = 1e300 would never end
            stream.stats.far_ahead += 1
            continue
        if next_step is None:
            next_step = t0 = t
        run_until(t)
        if stop():
            break
        stream.push(t, joints)
        if max_seconds is not None and next_step - t0 >= max_seconds:
            break
    if next_step is not None and stream.latest_time is not None and not stop():
        run_until(stream.latest_time + 1e-9)
    return stream.stats


def live(controller: DriveController, poll, rate_hz: float = 50.0, emit=print, max_seconds: float | None = None,
         should_stop=None) -> StreamStats:
    """Drive from a live source: ``poll()`` returns the raw frames that arrived since the last call (maybe none).
    Steps run on the wall clock; stream time is aligned to it at the first accepted frame (again when a stale
    stream restarts), and each frame is pushed with its arrival on that clock, which the stream's far-ahead and
    stale checks use (:class:`FeatureStream`). Of the frames that arrived since the last step only the newest
    :data:`MAX_FRAMES_PER_STEP` are parsed, the others counted (``superseded``), so a flood costs the loop a bounded
    time per step. A step that starts late (the machine was busy) delays the ones after it: missed ticks are
    dropped, never caught up in a burst. ``should_stop()`` (if given) is asked before every step; True ends the
    loop there."""
    stream, dt = controller.stream, 1.0 / rate_hz
    wall0 = time.perf_counter()
    offset = None  # stream time - wall time
    tick = 0.0  # wall time (since wall0) the next step is due
    stop = should_stop or (lambda: False)
    while (max_seconds is None or tick < max_seconds) and not stop():
        arrived = poll()
        if len(arrived) > MAX_FRAMES_PER_STEP:
            stream.stats.superseded += len(arrived) - MAX_FRAMES_PER_STEP
            arrived = arrived[-MAX_FRAMES_PER_STEP:]
        for line in arrived:
            arrival, restarts = time.perf_counter() - wall0, stream.stats.restarts
            accepted = stream.push_line(line, None if offset is None else arrival + offset)
            if accepted and (offset is None or stream.stats.restarts != restarts):
                offset = stream.latest_time - arrival
        now = (time.perf_counter() - wall0) + (offset if offset is not None else 0.0)
        emit(controller.step(now))
        # the next tick from the schedule, or from now if that is past: a late loop never catches up in a burst
        tick = max(tick + dt, time.perf_counter() - wall0)
        delay = tick - (time.perf_counter() - wall0)
        if delay > 0:
            time.sleep(delay)
    return stream.stats
