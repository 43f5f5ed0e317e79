"""The parametric kinematic gait model: a clip's specification (:class:`ClipSpec`, :class:`Gait`) -> the
per-frame tracks of its body parts (:class:`crossloco.motion.synth_rig.Tracks`), which the rig's solver turns into
a pose.

Each clip is built in world space, in metres, at :data:`FPS` (Y up, the character starts at the origin
facing +Z, its left is +X):

1. **Root path.** A planar base path (x, z) and heading ``theta`` are integrated from body-frame
   velocities (forward, lateral) and a yaw rate, which ramp up smoothly from rest.
2. **Footsteps.** Each foot has a gait phase ``phi = f t + phi0`` (left 0, right 0.5); it is in
   stance for ``phi mod 1 < duty`` and swings otherwise (duty < 0.5 gives a flight phase: running).
   The foothold of a stance is the nominal foot position (the base path at mid-stance, offset
   sideways by the stance half-width) and the foot stays exactly there for the whole stance: no
   sliding. The swing foot moves between consecutive footholds on a minimum-jerk curve that starts
   after lift-off and ends before touch-down, under a ``sin`` arc whose height shrinks with the step.
   Feet stay flat and turn with the heading: in the swing, or also in the stance for a gait that
   pivots (``Gait.pivot``: spins, where a planted foot would otherwise twist the leg).
3. **Pelvis.** Shifts sideways over the stance foot, rolls and yaws with the stride and bobs around a
   nominal height (which the rig lowers where a leg could not reach).
4. **Upper body.** Spine and chest lean and counter-rotate against the pelvis, the head stays level
   and looks along the heading, arms swing opposite to the legs (driven by the fore-aft distance
   between the feet), elbows bend more when running.

Besides ``"gait"`` clips, two in-place kinds: ``"sway"`` (side-to-side weight shifts, hip rotation,
waving raised arms) and ``"crouch"`` (down to ~0.6 of the hip height and back), both with planted feet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .synth_rig import ANKLE_H, HIP_OFFSET, STAND_Y, Tracks

__all__ = ["FPS", "Gait", "ClipSpec", "tracks", "smoothstep", "ramp"]

FPS = 30  # the clips' frame rate (LaFAN1's)

# ----------------------------------------------------------------------------------------------
# smooth profiles


def smoothstep(x):
    """C2 ramp 0 -> 1 on [0, 1] (quintic, zero velocity and acceleration at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def ramp(t, dur=1.0):
    """:func:`smoothstep` from rest at t = 0 to 1 at t = ``dur`` [s]."""
    return smoothstep(np.asarray(t, float) / dur)


# ----------------------------------------------------------------------------------------------
# clip specifications


@dataclass(frozen=True)
class Gait:
    """Stepping parameters (all lengths in metres, angles in degrees)."""

    freq: float  # gait cycles per second (one cycle = one left + one right step)
    duty: float  # stance fraction of a cycle; < 0.5 means a flight phase
    step_height: float  # swing-foot clearance of a full-length step
    width: float  # lateral ankle offset from the path centre line
    bob: float  # vertical pelvis oscillation (twice per cycle)
    running: bool = False  # bob lowest at mid-stance (running) instead of highest (walking)
    sway: float = 0.02  # pelvis shift over the stance foot
    roll: float = 3.0  # pelvis roll (swing side drops)
    yaw: float = 6.0  # pelvis yaw with the stride; the chest counter-rotates
    lean: float = 3.0  # forward trunk lean
    arm_swing: float = 20.0  # shoulder flexion amplitude
    elbow: float = 15.0  # mean elbow flexion
    arm_out: float = 8.0  # shoulder abduction
    pivot: bool = False  # stance feet turn with the heading (a spin pivots on them) instead of keeping their yaw


@dataclass(frozen=True)
class ClipSpec:
    name: str
    description: str
    duration: float  # seconds
    speed: float  # nominal speed along the path [m/s] (signed: negative = backwards); 0 in place
    kind: str  # "gait", "sway" or "crouch"
    gait: Gait | None = None
    # body-frame velocity profile: t [s] -> (forward [m/s], lateral(left) [m/s], yaw rate [rad/s])
    velocity: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = field(default=None, compare=False)
    turn_deg: float = 0.0  # total heading change (documentation and tests)


# ----------------------------------------------------------------------------------------------
# tracks, per kind of clip


def _gait_tracks(spec: ClipSpec, t: np.ndarray) -> Tracks:
    g = spec.gait
    # base path on an extended grid (footholds of steps just outside the clip need it)
    pad = 3 * FPS
    te = (np.arange(-pad, len(t) + pad)) / FPS
    vf, vl, w = spec.velocity(te)
    dt = 1.0 / FPS
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
    theta -= theta[pad]
    fwd = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)
    left = np.stack([np.cos(theta), np.zeros_like(theta), -np.sin(theta)], -1)
    vel = vf[:, None] * fwd + vl[:, None] * left
    base = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)])
    base -= base[pad]

    def at(arr, times):
        return np.stack([np.interp(times, te, arr[:, i]) for i in range(arr.shape[1])], -1) if arr.ndim == 2 else np.interp(times, te, arr)

    F = len(t)
    ankles, foot_yaw = {}, {}
    for side, sgn, phi0 in (("Left", 1.0, 0.0), ("Right", -1.0, 0.5)):
        phi = g.freq * t + phi0
        k = np.floor(phi)
        u = phi - k
        ks = np.arange(k.min(), k.max() + 2)
        mid = (ks - phi0 + g.duty / 2) / g.freq
        hold = at(base, mid) + sgn * g.width * at(left, mid)
        hold[:, 1] = ANKLE_H
        hold_yaw = at(theta, mid)
        i0 = (k - ks[0]).astype(int)
        a, b = hold[i0], hold[i0 + 1]
        swing = np.clip((u - g.duty) / (1 - g.duty), 0.0, 1.0)
        s = smoothstep((swing - 0.1) / 0.8)  # horizontal: after lift-off, before touch-down
        step = np.linalg.norm(b - a, axis=-1)
        height = g.step_height * np.clip(step / 0.03, 0.0, 1.0) * np.sin(np.pi * swing)  # even short steps clear the ground
        pos = a + s[:, None] * (b - a)
        pos[:, 1] = ANKLE_H + height
        ankles[side] = pos
        foot_yaw[side] = hold_yaw[i0] + s * (hold_yaw[i0 + 1] - hold_yaw[i0])

    frames = slice(pad, pad + F)
    th = theta[frames]
    if g.pivot:
        foot_yaw = {side: th.copy() for side in foot_yaw}
    speed = np.hypot(vf, vl)[frames]
    amp = np.clip(speed / max(abs(spec.speed), 1e-6), 0.0, 1.0)  # gait amplitude follows the speed ramp
    fw = fwd[frames]
    # fore-aft distance between the feet drives pelvis yaw and the arm swing (opposite to the legs)
    D = np.sum((ankles["Left"] - ankles["Right"]) * fw, axis=-1) / 2
    stride = np.tanh(D / 0.3)
    phiL = g.freq * t
    weight = np.cos(2 * np.pi * (phiL - g.duty / 2))  # +1 at left mid-stance, -1 at right mid-stance
    bob = np.cos(4 * np.pi * (phiL - g.duty / 2)) * (-1 if g.running else 1)
    root = base[frames] + (g.sway * amp * weight)[:, None] * left[frames]
    root_y = STAND_Y + 0.01 + g.bob * amp * bob - (0.04 if g.running else 0.0)
    yaw = np.deg2rad(g.yaw)
    lean = np.deg2rad(g.lean) * amp
    pelvis = (th - yaw * stride, 0.4 * lean, np.deg2rad(g.roll) * amp * weight)
    chest = (th + 0.6 * yaw * stride, lean, -0.5 * pelvis[2])
    head = (th, 0.3 * lean)
    A = np.deg2rad(g.arm_swing)
    el = np.deg2rad(g.elbow)
    arms = {
        "Left": (-A * stride, np.full(F, np.deg2rad(g.arm_out)), el + 0.4 * A * np.maximum(-stride, 0)),
        "Right": (A * stride, np.full(F, np.deg2rad(g.arm_out)), el + 0.4 * A * np.maximum(stride, 0)),
    }
    return Tracks(root, root_y, th, ankles, foot_yaw, pelvis, chest, head, arms)


def _planted(F, width):
    ankles = {s: np.tile([sg * width, ANKLE_H, 0.0], (F, 1)) for s, sg in (("Left", 1.0), ("Right", -1.0))}
    return ankles, {"Left": np.zeros(F), "Right": np.zeros(F)}


def _sway_tracks(spec: ClipSpec, t: np.ndarray) -> Tracks:
    F = len(t)
    T = 2.0  # one full left-right-left weight shift
    amp = ramp(t, 1.5)
    w = 2 * np.pi * t / T
    ankles, foot_yaw = _planted(F, 0.14)
    shift = 0.07 * amp * np.sin(w)
    root = np.stack([shift, np.zeros(F), 0.01 * amp * np.sin(2 * w)], -1)
    root_y = STAND_Y - 0.015 - 0.035 * amp * (1 + np.cos(2 * w)) / 2  # dip as the weight passes the middle
    zero = np.zeros(F)
    hip_yaw = np.deg2rad(14) * amp * np.cos(w)
    roll = np.deg2rad(6) * amp * np.sin(w)
    pelvis = (hip_yaw, zero + np.deg2rad(3) * amp, roll)
    chest = (-0.5 * hip_yaw, np.deg2rad(4) * amp * np.sin(2 * w), -1.6 * roll)
    head = (np.deg2rad(10) * amp * np.sin(w + 0.6), np.deg2rad(6) * amp * np.sin(2 * w))
    raise_ = np.deg2rad(8) + amp * np.deg2rad(95)
    arms = {
        "Left": (np.deg2rad(15) * amp, raise_ + np.deg2rad(30) * amp * np.sin(w), np.deg2rad(20) + np.deg2rad(35) * amp * (1 + np.sin(2 * w + 1.0)) / 2),
        "Right": (np.deg2rad(15) * amp, raise_ - np.deg2rad(30) * amp * np.sin(w), np.deg2rad(20) + np.deg2rad(35) * amp * (1 - np.sin(2 * w + 1.0)) / 2),
    }
    return Tracks(root, root_y, zero, ankles, foot_yaw, pelvis, chest, head, arms)


def _crouch_tracks(spec: ClipSpec, t: np.ndarray) -> Tracks:
    F = len(t)
    T = 2.5
    c = (1 - np.cos(2 * np.pi * t / T)) / 2  # crouch depth 0 -> 1 -> 0 per cycle
    ankles, foot_yaw = _planted(F, 0.11)
    root = np.stack([np.zeros(F), np.zeros(F), -0.13 * c], -1)  # hips back to keep the balance
    hip_stand = STAND_Y + HIP_OFFSET[1]
    root_y = STAND_Y - c * 0.42 * hip_stand  # hip joints down to ~0.58 of their standing height
    zero = np.zeros(F)
    pelvis = (zero, np.deg2rad(28) * c, zero)
    chest = (zero, np.deg2rad(40) * c, zero)
    head = (zero, np.deg2rad(5) * c)
    flex = np.deg2rad(5) + np.deg2rad(65) * c  # arms forward for balance
    arms = {s: (flex, np.full(F, np.deg2rad(8)), np.deg2rad(12) + np.deg2rad(20) * c) for s in ("Left", "Right")}
    return Tracks(root, root_y, zero, ankles, foot_yaw, pelvis, chest, head, arms)


_BUILDERS = {"gait": _gait_tracks, "sway": _sway_tracks, "crouch": _crouch_tracks}


def tracks(spec: ClipSpec) -> Tracks:
    """The tracks of ``spec`` at :data:`FPS`, ``round(duration * FPS)`` frames from t = 0."""
    F = int(round(spec.duration * FPS))
    t = np.arange(F) / FPS
    return _BUILDERS[spec.kind](spec, t)
