"""Synthetic human motion: a parametric kinematic gait model that writes BVH clips.

The project cannot ship real motion capture (licences), so the clips in ``data/synthetic`` are made
by this module (``crossloco data synth``). They are deterministic: the same code gives the same bytes.

The model
---------
A 21-joint skeleton of an adult about 1.77 m tall (thigh 0.45 m, shin 0.42 m, ankle 0.07 m above
the ground, hip joints 0.94 m up with straight legs). Each clip is built in world space, in metres:

1. **Root path.** A planar base path (x, z) and heading ``theta`` are integrated from body-frame
   velocities (forward, lateral) and a yaw rate, which ramp up smoothly from rest.
2. **Footsteps.** Each foot has a gait phase ``phi = f t + phi0`` (left 0, right 0.5); it is in
   stance for ``phi mod 1 < duty`` and swings otherwise (duty < 0.5 gives a flight phase: running).
   The foothold of a stance is the nominal foot position (the base path at mid-stance, offset
   sideways by the stance half-width) and the foot stays exactly there for the whole stance: no
   sliding. The swing foot moves between consecutive footholds on a minimum-jerk curve that starts
   after lift-off and ends before touch-down, under a ``sin`` arc whose height shrinks with the step.
   Feet stay flat and turn with the heading.
3. **Pelvis.** Shifts sideways over the stance foot, rolls and yaws with the stride and bobs. Its
   height is a nominal height *smooth-minimised* with the highest height from which both ankles are
   still within 99.5% of the leg length, so the IK below is always solvable.
4. **Legs.** Analytic two-link IK (hip-knee-ankle) with the knee pointing along the foot: the ankle
   targets are met exactly.
5. **Upper body.** Spine and chest lean and counter-rotate against the pelvis, the head stays level
   and looks along the heading, arms swing opposite to the legs (driven by the fore-aft distance
   between the feet), elbows bend more when running.

Every joint's world rotation is computed from its target bone direction and a second "hint"
direction (the knee/elbow hinge, the pelvis' left-right line, ...) mapped from the same pair in the
rest pose; local rotations are ``R_parent^T R_child``, written as ZYX Euler degrees.

File conventions (those of LaFAN1): Y up, centimetres, 30 fps, ``Hips`` with
``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other joint
``Zrotation Yrotation Xrotation`` (``R = Rz @ Ry @ Rx``, intrinsic, column vectors). Ground is the
X-Z plane at y = 0. The character starts facing **+Z**; its left is +X. A positive yaw (about +Y)
turns it to its left.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["CLIPS", "ClipSpec", "Gait", "FPS", "JOINTS", "generate", "write_all", "euler_zyx_from_matrix"]

FPS = 30
FRAME_TIME = "0.0333333"

# ----------------------------------------------------------------------------------------------
# skeleton (rest pose: T-pose facing +Z, left = +X; offsets in metres)

#: (name, parent, offset [m], End Site offset [m] or None)
_SKELETON: list[tuple[str, str | None, tuple[float, float, float], tuple[float, float, float] | None]] = [
    ("Hips", None, (0.0, 1.00, 0.0), None),
    ("Spine", "Hips", (0.0, 0.09, 0.0), None),
    ("Chest", "Spine", (0.0, 0.20, 0.0), None),
    ("Neck", "Chest", (0.0, 0.22, 0.0), None),
    ("Head", "Neck", (0.0, 0.09, 0.0), (0.0, 0.17, 0.0)),
    ("LeftShoulder", "Chest", (0.03, 0.18, 0.0), None),
    ("LeftArm", "LeftShoulder", (0.14, 0.0, 0.0), None),
    ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0), (0.09, 0.0, 0.0)),
    ("RightShoulder", "Chest", (-0.03, 0.18, 0.0), None),
    ("RightArm", "RightShoulder", (-0.14, 0.0, 0.0), None),
    ("RightForeArm", "RightArm", (-0.28, 0.0, 0.0), None),
    ("RightHand", "RightForeArm", (-0.25, 0.0, 0.0), (-0.09, 0.0, 0.0)),
    ("LeftUpLeg", "Hips", (0.09, -0.06, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.45, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -0.42, 0.0), None),
    ("LeftToe", "LeftFoot", (0.0, -0.05, 0.13), (0.0, 0.0, 0.06)),
    ("RightUpLeg", "Hips", (-0.09, -0.06, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -0.45, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -0.42, 0.0), None),
    ("RightToe", "RightFoot", (0.0, -0.05, 0.13), (0.0, 0.0, 0.06)),
]
JOINTS = [j[0] for j in _SKELETON]
_IDX = {n: i for i, n in enumerate(JOINTS)}
_OFF = {n: np.array(o) for n, _, o, _ in _SKELETON}

THIGH = 0.45
SHIN = 0.42
ANKLE_H = 0.07
HIP_OFFSET = np.array([0.09, -0.06, 0.0])  # pelvis centre -> left hip joint (right: x mirrored)
LEG_REACH = 0.995 * (THIGH + SHIN)  # never fully straight: the IK stays well conditioned
STAND_Y = ANKLE_H + 0.985 * (THIGH + SHIN) - HIP_OFFSET[1]  # nominal standing root height (soft knees)

EX, EY, EZ = np.eye(3)
MIRROR = np.diag([-1.0, 1.0, 1.0])  # left <-> right in the body frame

# ----------------------------------------------------------------------------------------------
# rotation helpers (vectorised over a leading frame axis)


def _rx(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    m[..., 0, 0] = 1
    m[..., 1, 1], m[..., 1, 2], m[..., 2, 1], m[..., 2, 2] = c, -s, s, c
    return m


def _ry(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    m[..., 1, 1] = 1
    m[..., 0, 0], m[..., 0, 2], m[..., 2, 0], m[..., 2, 2] = c, s, -s, c
    return m


def _rz(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    m[..., 2, 2] = 1
    m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1] = c, -s, s, c
    return m


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(d, h):
    """Orthonormal frame (columns d, h orthogonalised against d, d x h)."""
    d = _unit(d)
    h = _unit(h - np.sum(h * d, axis=-1, keepdims=True) * d)
    return np.stack([d, h, np.cross(d, h)], axis=-1)


def rotation_from_directions(d, h, d_rest, h_rest):
    """World rotation taking the rest bone direction ``d_rest`` to ``d`` and the rest hint ``h_rest``
    (a direction not parallel to the bone: hinge axis, left-right line...) into the plane of ``d, h``."""
    d = np.asarray(d, float)
    h = np.asarray(h, float)
    rest = _frame(np.broadcast_to(d_rest, d.shape), np.broadcast_to(h_rest, h.shape))
    return _frame(d, h) @ np.swapaxes(rest, -1, -2)


def _rotate(v, axis, angle):
    """Rodrigues: rotate ``v`` about unit ``axis`` by ``angle`` (radians); (..., 3)."""
    axis = _unit(axis)
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=-1, keepdims=True) * (1 - c)


def euler_zyx_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) degrees ``[z, y, x]`` with ``R = Rz(z) @ Ry(y) @ Rx(x)``.

    ``y`` is in [-90, 90]; at gimbal lock (|y| = 90) ``x`` is set to 0 and ``z`` takes the whole yaw.
    """
    R = np.asarray(R, float)
    cy = np.hypot(R[..., 0, 0], R[..., 1, 0])
    y = np.arctan2(-R[..., 2, 0], cy)
    lock = cy < 1e-9
    z = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    x = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    return np.rad2deg(np.stack([z, y, x], axis=-1))


# ----------------------------------------------------------------------------------------------
# smooth profiles


def smoothstep(x):
    """C2 ramp 0 -> 1 on [0, 1] (quintic, zero velocity and acceleration at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def _bump(t, t0, dur):
    """Raised-cosine pulse on [t0, t0 + dur] with unit integral."""
    u = (np.asarray(t, float) - t0) / dur
    return np.where((u > 0) & (u < 1), (1 - np.cos(2 * np.pi * u)) / dur, 0.0)


def _smin(values, k):
    """Smooth minimum (log-sum-exp), always <= the true minimum."""
    v = np.stack(values)
    m = v.min(axis=0)
    return m - k * np.log(np.sum(np.exp(-(v - m) / k), axis=0))


def _heading_matrix(theta):
    return _ry(theta)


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


def _ramp(t, dur=1.0):
    return smoothstep(np.asarray(t, float) / dur)


def _straight(speed, ramp=1.0):
    def vel(t):
        v = speed * _ramp(t, ramp)
        return v, np.zeros_like(v), np.zeros_like(v)

    return vel


def _arc(speed, turn_deg, t0, dur):
    def vel(t):
        v = speed * _ramp(t)
        return v, np.zeros_like(v), np.deg2rad(turn_deg) * _bump(t, t0, dur)

    return vel


def _side(speed, t_switch, ramp=0.8):
    def vel(t):
        t = np.asarray(t, float)
        lat = speed * (_ramp(t, ramp) - 2 * smoothstep((t - t_switch + ramp / 2) / ramp))
        return np.zeros_like(t), lat, np.zeros_like(t)

    return vel


WALK = Gait(freq=0.95, duty=0.6, step_height=0.10, width=0.10, bob=0.02)
CLIPS: dict[str, ClipSpec] = {
    s.name: s
    for s in [
        ClipSpec("walk", "straight walk along +Z at 1.2 m/s", 8.0, 1.2, "gait", WALK, _straight(1.2)),
        ClipSpec("run", "straight run along +Z at 2.8 m/s, with a flight phase (duty 0.35)", 7.0, 2.8, "gait",
                 Gait(freq=1.4, duty=0.35, step_height=0.22, width=0.08, bob=0.03, running=True, sway=0.01,
                      roll=2.0, yaw=10.0, lean=10.0, arm_swing=32.0, elbow=80.0, arm_out=10.0),
                 _straight(2.8, ramp=1.5)),
        ClipSpec("turn_left", "walk at 1.0 m/s turning 90 degrees to the left on a ~1.9 m radius arc", 8.0, 1.0,
                 "gait", Gait(freq=0.9, duty=0.6, step_height=0.09, width=0.10, bob=0.02),
                 _arc(1.0, 90.0, 2.0, 3.5), turn_deg=90.0),
        ClipSpec("turn_right", "walk at 1.0 m/s turning 90 degrees to the right on a ~1.9 m radius arc", 8.0, 1.0,
                 "gait", Gait(freq=0.9, duty=0.6, step_height=0.09, width=0.10, bob=0.02),
                 _arc(1.0, -90.0, 2.0, 3.5), turn_deg=-90.0),
        ClipSpec("side_step", "side steps to the left (0.25 m/s) for ~3.6 s, then back to the right", 8.0, 0.25,
                 "gait", Gait(freq=0.9, duty=0.65, step_height=0.07, width=0.15, bob=0.01, sway=0.0, roll=2.0,
                              yaw=0.0, lean=1.0, arm_swing=0.0, elbow=20.0, arm_out=12.0),
                 _side(0.25, 3.8)),
        ClipSpec("sway", "in-place dance: side-to-side weight shifts, hip rotation and roll, waving raised arms",
                 8.0, 0.0, "sway"),
        ClipSpec("crouch", "standing, crouching down to ~0.6 of hip height and back up, three times", 7.5, 0.0,
                 "crouch"),
        ClipSpec("walk_back", "backward walk (towards -Z) at 0.8 m/s", 8.0, -0.8, "gait",
                 Gait(freq=0.85, duty=0.62, step_height=0.08, width=0.10, bob=0.015, lean=-1.0, arm_swing=15.0),
                 _straight(-0.8)),
    ]
}

# ----------------------------------------------------------------------------------------------
# tracks: what a clip builder produces (per frame, world space, metres, radians)


@dataclass
class _Tracks:
    root_xz: np.ndarray  # (F, 3) pelvis position without height (y ignored)
    root_y: np.ndarray  # (F,) nominal pelvis height before the reach limit
    heading: np.ndarray  # (F,) path heading
    ankles: dict[str, np.ndarray]  # "Left"/"Right" -> (F, 3)
    foot_yaw: dict[str, np.ndarray]  # (F,)
    pelvis: tuple[np.ndarray, np.ndarray, np.ndarray]  # yaw, pitch, roll (world yaw includes heading)
    chest: tuple[np.ndarray, np.ndarray, np.ndarray]  # yaw (world), lean, roll
    head: tuple[np.ndarray, np.ndarray]  # yaw (world), pitch (world)
    arms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # flexion, abduction, elbow


def _gait_tracks(spec: ClipSpec, t: np.ndarray) -> _Tracks:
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
    return _Tracks(root, root_y, th, ankles, foot_yaw, pelvis, chest, head, arms)


def _planted(F, width):
    ankles = {s: np.tile([sg * width, ANKLE_H, 0.0], (F, 1)) for s, sg in (("Left", 1.0), ("Right", -1.0))}
    return ankles, {"Left": np.zeros(F), "Right": np.zeros(F)}


def _sway_tracks(spec: ClipSpec, t: np.ndarray) -> _Tracks:
    F = len(t)
    T = 2.0  # one full left-right-left weight shift
    amp = _ramp(t, 1.5)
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
    return _Tracks(root, root_y, zero, ankles, foot_yaw, pelvis, chest, head, arms)


def _crouch_tracks(spec: ClipSpec, t: np.ndarray) -> _Tracks:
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
    return _Tracks(root, root_y, zero, ankles, foot_yaw, pelvis, chest, head, arms)


_BUILDERS = {"gait": _gait_tracks, "sway": _sway_tracks, "crouch": _crouch_tracks}

# ----------------------------------------------------------------------------------------------
# solving the pose


def _two_link_ik(hip, ankle, pole):
    """Knee position with |knee - hip| = THIGH, |ankle - knee| = SHIN, bending towards ``pole``."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1)
    if np.any(d > THIGH + SHIN) or np.any(d < abs(THIGH - SHIN)):
        raise AssertionError("leg target out of reach (a clip specification bug)")
    u = d_vec / d[:, None]
    v = _unit(pole - np.sum(pole * u, -1, keepdims=True) * u)
    a = (THIGH**2 - SHIN**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(THIGH**2 - a**2, 0.0))
    return hip + a[:, None] * u + h[:, None] * v, v


def _solve(tr: _Tracks) -> tuple[np.ndarray, np.ndarray]:
    """Tracks -> (root positions (F, 3) m, world rotations (F, J, 3, 3))."""
    F = len(tr.root_y)
    Rw = np.empty((F, len(JOINTS), 3, 3))
    py, pp, pr = tr.pelvis
    R_hips = _ry(py) @ _rx(pp) @ _rz(pr)
    hip_off = {"Left": R_hips @ HIP_OFFSET, "Right": R_hips @ (MIRROR @ HIP_OFFSET)}

    # pelvis height: nominal, smoothly limited so both ankles stay within LEG_REACH of the hips
    limits = [tr.root_y]
    for side in ("Left", "Right"):
        hxz = tr.root_xz + hip_off[side]
        dh = np.hypot(hxz[:, 0] - tr.ankles[side][:, 0], hxz[:, 2] - tr.ankles[side][:, 2])
        if np.any(dh >= LEG_REACH):
            raise AssertionError("foot too far from the hips horizontally (a clip specification bug)")
        limits.append(tr.ankles[side][:, 1] - hip_off[side][:, 1] + np.sqrt(LEG_REACH**2 - dh**2))
    root = tr.root_xz.copy()
    root[:, 1] = _smin(limits, 0.015)

    # pelvis: the bone to the Spine is +Y, the hint is the left-right line (+X)
    Rw[:, _IDX["Hips"]] = rotation_from_directions(R_hips @ EY, R_hips @ EX, EY, EX)

    # spine, chest, neck, head: directions from lean/roll/yaw angles
    cy, cl, cr = tr.chest
    R_chest = _ry(cy) @ _rx(cl) @ _rz(cr)
    R_spine = _ry((py + cy) / 2) @ _rx((pp + cl) / 2) @ _rz((pr + cr) / 2)
    hy, hp = tr.head
    R_neck = _ry((cy + hy) / 2) @ _rx((cl + hp) / 2)
    R_head = _ry(hy) @ _rx(hp)
    for name, R in (("Spine", R_spine), ("Chest", R_chest), ("Neck", R_neck), ("Head", R_head)):
        Rw[:, _IDX[name]] = rotation_from_directions(R @ EY, R @ EX, EY, EX)

    # arms, built for the left side in the chest frame and mirrored for the right
    for side, M in (("Left", np.eye(3)), ("Right", MIRROR)):
        flex, abd, elbow = tr.arms[side]
        elev = 0.12 * np.maximum(abd - np.deg2rad(60), 0.0)  # the clavicle lifts with a raised arm
        R_sh = _rz(elev)
        R_arm = _rx(-flex) @ _rz(abd - np.pi / 2)  # from hanging down (abd 0) to T-pose (abd 90 deg)
        d_arm, hinge = R_arm @ EX, R_arm @ EY  # hinge: the elbow axis
        d_fore = _rotate(d_arm, hinge, -elbow)  # elbow flexion brings the forearm forward/inward
        rest_d, rest_h = M @ EX, M @ EY
        for joint, d, h in ((f"{side}Shoulder", R_sh @ EX, R_sh @ EY), (f"{side}Arm", d_arm, hinge),
                            (f"{side}ForeArm", d_fore, hinge), (f"{side}Hand", d_fore, hinge)):
            d_w = np.einsum("fab,fb->fa", R_chest, d @ M.T)
            h_w = np.einsum("fab,fb->fa", R_chest, h @ M.T)
            Rw[:, _IDX[joint]] = rotation_from_directions(d_w, h_w, rest_d, rest_h)

    # legs: analytic two-link IK, knee towards the foot's forward direction; feet flat
    toe_dir = _unit(_OFF["LeftToe"])
    for side in ("Left", "Right"):
        hip = root + hip_off[side]
        ankle = tr.ankles[side]
        yaw = tr.foot_yaw[side]
        foot_fwd = np.stack([np.sin(yaw), np.zeros(F), np.cos(yaw)], -1)
        knee, pole = _two_link_ik(hip, ankle, foot_fwd)
        R_foot = _ry(yaw)
        Rw[:, _IDX[f"{side}UpLeg"]] = rotation_from_directions(knee - hip, pole, -EY, EZ)
        Rw[:, _IDX[f"{side}Leg"]] = rotation_from_directions(ankle - knee, pole, -EY, EZ)
        Rw[:, _IDX[f"{side}Foot"]] = rotation_from_directions(R_foot @ toe_dir, R_foot @ EX, toe_dir, EX)
        Rw[:, _IDX[f"{side}Toe"]] = Rw[:, _IDX[f"{side}Foot"]]
    return root, Rw


# ----------------------------------------------------------------------------------------------
# BVH text


def _hierarchy() -> str:
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _, _) in enumerate(_SKELETON):
        children.setdefault(parent, []).append(i)
    out: list[str] = ["HIERARCHY"]

    def cm(v):
        return " ".join(f"{100 * x + 0.0:.4f}" for x in v)

    def emit(i, depth):
        name, parent, off, end = _SKELETON[i]
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if parent is None else 'JOINT'} {name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {cm(off)}")
        if parent is None:
            out.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            out.append(f"{ind}\tCHANNELS 3 Zrotation Yrotation Xrotation")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if end is not None:
            out.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {cm(end)}", f"{ind}\t}}"])
        out.append(f"{ind}}}")

    emit(0, 0)
    return "\n".join(out)


def _local_euler(Rw: np.ndarray) -> np.ndarray:
    """World rotations (F, J, 3, 3) -> local ZYX Euler degrees (F, J, 3), unwrapped over time."""
    parents = [(_IDX[p] if p is not None else -1) for _, p, _, _ in _SKELETON]
    local = np.empty_like(Rw)
    for j, p in enumerate(parents):
        local[:, j] = Rw[:, j] if p < 0 else np.swapaxes(Rw[:, p], -1, -2) @ Rw[:, j]
    eul = euler_zyx_from_matrix(local)
    return np.rad2deg(np.unwrap(np.deg2rad(eul), axis=0))


def frames(name: str | ClipSpec) -> tuple[np.ndarray, np.ndarray]:
    """A clip's root positions (F, 3) [m] and world joint rotations (F, J, 3, 3)."""
    spec = name if isinstance(name, ClipSpec) else CLIPS[name]
    F = int(round(spec.duration * FPS))
    t = np.arange(F) / FPS
    return _solve(_BUILDERS[spec.kind](spec, t))


def command_clip(segments: list[tuple[float, float, float]], name: str = "scripted") -> ClipSpec:
    """A scripted "character controller": walk (or run) following commands ``(seconds, speed m/s, turn deg/s)``
    one segment after another, with smooth (0.8 s) transitions; the gait follows the commanded speed."""
    if not segments or any(d <= 0 for d, _, _ in segments):
        raise ValueError("give one or more segments of positive duration")
    ends = np.cumsum([d for d, _, _ in segments])
    speeds = np.array([v for _, v, _ in segments], float)
    turns = np.deg2rad([w for _, _, w in segments])

    def schedule(t, values):
        t = np.asarray(t, float)
        out = np.full_like(t, values[0]) * _ramp(t)
        for k in range(1, len(values)):
            out = out + (values[k] - values[k - 1]) * smoothstep((t - ends[k - 1] + 0.4) / 0.8)
        return out

    def vel(t):
        return schedule(t, speeds), np.zeros_like(np.asarray(t, float)), schedule(t, turns)

    fast = float(np.max(np.abs(speeds))) > 2.0
    gait = CLIPS["run"].gait if fast else WALK
    return ClipSpec(name, f"scripted commands {segments}", float(ends[-1]), float(speeds.max()), "gait", gait, vel)


def generate(name: str | ClipSpec) -> str:
    """The BVH text of clip ``name`` (or of a :class:`ClipSpec`; LF line endings, deterministic)."""
    if not isinstance(name, ClipSpec) and name not in CLIPS:
        raise KeyError(f"no synthetic clip {name!r}; known: {', '.join(CLIPS)}")
    root, Rw = frames(name)
    eul = _local_euler(Rw)  # (F, J, 3) [z, y, x]
    values = np.concatenate([100.0 * root, eul.reshape(len(root), -1)], axis=1)
    values = np.round(values, 3) + 0.0  # no "-0.000"
    lines = [_hierarchy(), "MOTION", f"Frames: {len(values)}", f"Frame Time: {FRAME_TIME}"]
    lines += [" ".join(f"{v:.3f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def _readme(names: list[str]) -> str:
    rows = "\n".join(
        f"| `{n}.bvh` | {CLIPS[n].duration:g} s | {int(round(CLIPS[n].duration * FPS))} | {CLIPS[n].description} |"
        for n in names
    )
    return f"""# Synthetic human motion clips

These clips are **synthetic, not motion capture**: they are made by `crossloco data synth` from the
parametric kinematic gait model in `crossloco/synth.py` (root path, planted footholds, smooth swing
arcs, analytic two-link leg IK, counter-swinging arms). Regenerate them with `crossloco data synth`;
a test checks that the files here are byte-identical to what the code produces.

Conventions (as LaFAN1): Y up, centimetres, {FPS} fps, `Hips` with 6 channels
(`Xposition Yposition Zposition Zrotation Yrotation Xrotation`), other joints `Zrotation Yrotation Xrotation`
(R = Rz Ry Rx). Ground is y = 0; the character starts at the origin facing +Z (its left is +X).
Skeleton: {len(JOINTS)} joints, adult ~1.77 m tall, hip joints 0.94 m up with straight legs.

| file | duration | frames | motion |
|---|---|---|---|
{rows}
"""


def write_all(out_dir: str | Path, names: list[str] | None = None) -> list[Path]:
    """Write ``<name>.bvh`` for each clip (default: all) and a README.md into ``out_dir``, atomically."""
    from crossloco.io import write_text_atomic

    out_dir = Path(out_dir)
    names = list(CLIPS) if not names else list(names)
    for n in names:
        if n not in CLIPS:
            raise KeyError(f"no synthetic clip {n!r}; known: {', '.join(CLIPS)}")
    paths = [write_text_atomic(out_dir / f"{n}.bvh", generate(n)) for n in names]
    write_text_atomic(out_dir / "README.md", _readme(list(CLIPS)))
    return paths
