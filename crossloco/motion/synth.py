"""Synthetic human motion: the shipped clip set and the scripted character controller, written as BVH.

The project cannot ship real motion capture (licences), so the clips in ``data/synthetic`` are made
by this module (``crossloco data synth``). They are deterministic: the same code gives the same bytes.
Each clip (:data:`CLIPS`, or :func:`command_clip` for scripted commands) is a specification of the gait
model (:mod:`crossloco.motion.synth_gait`), posed on the synthetic rig (:mod:`crossloco.motion.synth_rig`); the world
rotations become local ones, ``R_parent^T R_child``, written as ZYX Euler degrees.

File conventions (those of LaFAN1): Y up, centimetres, 30 fps, ``Hips`` with
``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other joint
``Zrotation Yrotation Xrotation`` (``R = Rz @ Ry @ Rx``, intrinsic, column vectors). Ground is the
X-Z plane at y = 0. The character starts facing **+Z**; its left is +X. A positive yaw (about +Y)
turns it to its left.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from crossloco.core.rotations import euler_zyx_from_matrix

from .synth_gait import FPS, ClipSpec, Gait, ramp, smoothstep, tracks
from .synth_rig import JOINTS, SKELETON, solve

__all__ = ["CLIPS", "SETS", "SPINS", "command_clip", "frames", "generate", "write_all"]

FRAME_TIME = "0.0333333"  # 1 / FPS as LaFAN1 writes it

# ----------------------------------------------------------------------------------------------
# the clip set: velocity profiles and specifications


def _bump(t, t0, dur):
    """Raised-cosine pulse on [t0, t0 + dur] with unit integral."""
    u = (np.asarray(t, float) - t0) / dur
    return np.where((u > 0) & (u < 1), (1 - np.cos(2 * np.pi * u)) / dur, 0.0)


def _straight(speed, ramp_s=1.0):
    def vel(t):
        v = speed * ramp(t, ramp_s)
        return v, np.zeros_like(v), np.zeros_like(v)

    return vel


def _arc(speed, turn_deg, t0, dur):
    def vel(t):
        v = speed * ramp(t)
        return v, np.zeros_like(v), np.deg2rad(turn_deg) * _bump(t, t0, dur)

    return vel


def _side(speed, t_switch, ramp_s=0.8):
    def vel(t):
        t = np.asarray(t, float)
        lat = speed * (ramp(t, ramp_s) - 2 * smoothstep((t - t_switch + ramp_s / 2) / ramp_s))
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
                 _straight(2.8, ramp_s=1.5)),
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
# poses and scripted commands


def _spec(name: str | ClipSpec) -> ClipSpec:
    if isinstance(name, ClipSpec):
        return name
    for clips in SETS.values():
        if name in clips:
            return clips[name]
    raise KeyError(f"no synthetic clip {name!r}; known: {', '.join(n for c in SETS.values() for n in c)}")


def frames(name: str | ClipSpec) -> tuple[np.ndarray, np.ndarray]:
    """A clip's root positions (F, 3) [m] and world joint rotations (F, J, 3, 3)."""
    return solve(tracks(_spec(name)))


def command_clip(segments: list[tuple[float, float, float]], name: str = "scripted", gait: Gait | None = None,
                 description: str | None = None) -> ClipSpec:
    """A scripted "character controller": walk (or run) following commands ``(seconds, speed m/s, turn deg/s)``
    one segment after another, with smooth (0.8 s) transitions; the gait follows the commanded speed unless
    ``gait`` is given."""
    if not segments or any(d <= 0 for d, _, _ in segments):
        raise ValueError("give one or more segments of positive duration")
    ends = np.cumsum([d for d, _, _ in segments])
    speeds = np.array([v for _, v, _ in segments], float)
    turns = np.deg2rad([w for _, _, w in segments])

    def schedule(t, values):
        t = np.asarray(t, float)
        out = np.full_like(t, values[0]) * ramp(t)
        for k in range(1, len(values)):
            out = out + (values[k] - values[k - 1]) * smoothstep((t - ends[k - 1] + 0.4) / 0.8)
        return out

    def vel(t):
        return schedule(t, speeds), np.zeros_like(np.asarray(t, float)), schedule(t, turns)

    if gait is None:
        gait = CLIPS["run"].gait if float(np.max(np.abs(speeds))) > 2.0 else WALK
    return ClipSpec(name, description or f"scripted commands {segments}", float(ends[-1]), float(speeds.max()), "gait",
                    gait, vel, turn_deg=float(sum(d * w for d, _, w in segments)))


# Spins at the turn rates where the shipped Aliengo fell on the CMU dances (221-467 deg/s in the second before each
# fall, docs/RESULTS.md), rare in the training clips (4% of frames turn faster than 200 deg/s): quick short steps
# that pivot on the stance foot, as a person spinning does.
SPIN = Gait(freq=1.6, duty=0.55, step_height=0.07, width=0.10, bob=0.01, yaw=3.0, lean=2.0, arm_swing=10.0,
            elbow=35.0, arm_out=15.0, pivot=True)


def _spins() -> dict[str, ClipSpec]:
    specs = [
        ("spin_left", [(1.5, 0.6, 0.0), (1.2, 0.4, 300.0), (1.5, 0.6, 0.0), (1.2, 0.4, 300.0), (1.6, 0.6, 0.0)],
         "walk at 0.6 m/s with two full turns to the left at up to 300 deg/s"),
        ("spin_right", [(1.5, 0.6, 0.0), (1.2, 0.4, -300.0), (1.5, 0.6, 0.0), (1.2, 0.4, -300.0), (1.6, 0.6, 0.0)],
         "walk at 0.6 m/s with two full turns to the right at up to 300 deg/s"),
        ("zigzag", [(1.2, 1.0, 0.0), (0.9, 1.0, 220.0), (0.9, 1.0, -220.0), (0.9, 1.0, 220.0), (0.9, 1.0, -220.0),
                    (1.2, 1.0, 0.0)], "walk at 1.0 m/s, swerving left and right four times at up to 220 deg/s"),
        ("pirouette", [(1.0, 0.1, 0.0), (1.0, 0.1, 400.0), (1.2, 0.1, 0.0), (1.0, 0.1, -400.0), (1.3, 0.1, 0.0)],
         "in place: a full turn to the left and one to the right at up to 400 deg/s"),
    ]
    return {n: command_clip(seg, n, gait=SPIN, description=d) for n, seg, d in specs}


SPINS: dict[str, ClipSpec] = _spins()
# the clip sets `crossloco data synth --set` writes: the shipped one (data/synthetic) and the spins
SETS: dict[str, dict[str, ClipSpec]] = {"shipped": CLIPS, "spins": SPINS}


# ----------------------------------------------------------------------------------------------
# BVH text


def _hierarchy() -> str:
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _, _) in enumerate(SKELETON):
        children.setdefault(parent, []).append(i)
    out: list[str] = ["HIERARCHY"]

    def cm(v):
        return " ".join(f"{100 * x + 0.0:.4f}" for x in v)

    def emit(i, depth):
        name, parent, off, end = SKELETON[i]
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
    parents = [(JOINTS.index(p) if p is not None else -1) for _, p, _, _ in SKELETON]
    local = np.empty_like(Rw)
    for j, p in enumerate(parents):
        local[:, j] = Rw[:, j] if p < 0 else np.swapaxes(Rw[:, p], -1, -2) @ Rw[:, j]
    eul = euler_zyx_from_matrix(local)
    return np.rad2deg(np.unwrap(np.deg2rad(eul), axis=0))


def generate(name: str | ClipSpec) -> str:
    """The BVH text of clip ``name`` (or of a :class:`ClipSpec`; LF line endings, deterministic)."""
    root, Rw = frames(name)
    eul = _local_euler(Rw)  # (F, J, 3) [z, y, x]
    values = np.concatenate([100.0 * root, eul.reshape(len(root), -1)], axis=1)
    values = np.round(values, 3) + 0.0  # no "-0.000"
    lines = [_hierarchy(), "MOTION", f"Frames: {len(values)}", f"Frame Time: {FRAME_TIME}"]
    lines += [" ".join(f"{v:.3f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def _readme(clips: dict[str, ClipSpec], clip_set: str = "shipped") -> str:
    if clip_set == "shipped":
        made_by = command = "crossloco data synth"
        check = "; a test checks that the files here are byte-identical\nto what the code produces"
    else:
        made_by = f"crossloco data synth --set {clip_set}"
        command, check = f"{made_by} --out FOLDER", " (deterministic:\nthe same code gives the same bytes)"
    rows = "\n".join(
        f"| `{n}.bvh` | {c.duration:g} s | {int(round(c.duration * FPS))} | {c.description} |" for n, c in clips.items()
    )
    return f"""# Synthetic human motion clips

These clips are **synthetic, not motion capture**: they are made by `{made_by}` from the
parametric kinematic gait model in `crossloco/motion/synth_gait.py` (root path, planted footholds, smooth
swing arcs, counter-swinging arms), posed on the rig of `crossloco/motion/synth_rig.py` (analytic two-link leg
IK). Regenerate them with `{command}`{check}.

Conventions (as LaFAN1): Y up, centimetres, {FPS} fps, `Hips` with 6 channels
(`Xposition Yposition Zposition Zrotation Yrotation Xrotation`), other joints `Zrotation Yrotation Xrotation`
(R = Rz Ry Rx). Ground is y = 0; the character starts at the origin facing +Z (its left is +X).
Skeleton: {len(JOINTS)} joints, adult ~1.77 m tall, hip joints 0.94 m up with straight legs.

| file | duration | frames | motion |
|---|---|---|---|
{rows}
"""


def write_all(out_dir: str | Path, names: list[str] | None = None, clip_set: str = "shipped") -> list[Path]:
    """Write ``<name>.bvh`` for each clip of ``clip_set`` (default: all of it; :data:`SETS`) and that set's
    README.md into ``out_dir``, atomically."""
    from crossloco.core.io import write_text_atomic

    if clip_set not in SETS:
        raise KeyError(f"no clip set {clip_set!r}; known: {', '.join(SETS)}")
    clips = SETS[clip_set]
    out_dir = Path(out_dir)
    names = list(clips) if not names else list(names)
    for n in names:
        if n not in clips:
            raise KeyError(f"no synthetic clip {n!r} in the {clip_set} set; known: {', '.join(clips)}")
    paths = [write_text_atomic(out_dir / f"{n}.bvh", generate(clips[n])) for n in names]
    write_text_atomic(out_dir / "README.md", _readme(clips, clip_set))
    return paths
