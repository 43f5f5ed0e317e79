"""Warp kernels that read the motion library for every env at once: ``x_h``, ``p_h`` and s̄_root.

The library stores all clips concatenated: ``table`` (total frames, 47) rows ``[p_h (23) | root velocity
(3) | root angular velocity (3) | 6 keypoint velocities (18)]`` with world-frame velocities, and
``traj`` (total frames, 5) ``[x, y, vx, vy, heading]`` of the human root (low-passed, see
``HumanClip.trajectory``). Env ``i`` plays clip ``env_clip[i]``
(first row ``clip_start[c]``, ``clip_len[c]`` rows) at frame ``env_frame[i]`` of the 50 Hz timeline.
The NumPy references are ``crossloco.motion.human.human_feature`` and ``crossloco.motion.human.reference_root``.
"""

import warp as wp

FRAME_DIM = 47
P_H_DIM = 23


@wp.func
def yaw_rotate(psi: float, x: float, y: float) -> wp.vec2:
    """Rotate the planar vector (x, y) by ``psi``."""
    c = wp.cos(psi)
    s = wp.sin(psi)
    return wp.vec2(c * x - s * y, s * x + c * y)


@wp.func
def wrap(a: float) -> float:
    return wp.atan2(wp.sin(a), wp.cos(a))


@wp.kernel
def human_features(
    table: wp.array2d(dtype=float),
    traj: wp.array2d(dtype=float),
    clip_start: wp.array(dtype=int),
    clip_len: wp.array(dtype=int),
    env_clip: wp.array(dtype=int),
    env_frame: wp.array(dtype=int),
    offsets: wp.array(dtype=float),
    x_h: wp.array2d(dtype=float),
):
    """``x_h`` (N, 47 K): for each future offset ``offsets[k]`` (frames, fractional) the interpolated
    table row, held at the clip's last frame, velocities rotated into the current heading frame
    (launch dim (N, K))."""
    i, k = wp.tid()
    c = env_clip[i]
    first = clip_start[c]
    last = float(clip_len[c] - 1)
    f = env_frame[i]
    g = wp.min(float(f) + offsets[k], last)
    g0 = int(wp.floor(g))
    g1 = wp.min(g0 + 1, clip_len[c] - 1)
    a = g - float(g0)
    r0 = first + g0
    r1 = first + g1
    out = k * FRAME_DIM
    for j in range(P_H_DIM):
        x_h[i, out + j] = (1.0 - a) * table[r0, j] + a * table[r1, j]
    # the orientation quaternion (columns 1-4) is renormalised after the linear blend
    n = float(0.0)
    for j in range(1, 5):
        n += x_h[i, out + j] * x_h[i, out + j]
    n = wp.sqrt(n)
    for j in range(1, 5):
        x_h[i, out + j] = x_h[i, out + j] / n
    psi = traj[first + f, 4]
    for v in range(8):  # root velocity, root angular velocity, 6 keypoint velocities: 3 columns each
        col = P_H_DIM + 3 * v
        vx = (1.0 - a) * table[r0, col] + a * table[r1, col]
        vy = (1.0 - a) * table[r0, col + 1] + a * table[r1, col + 1]
        vz = (1.0 - a) * table[r0, col + 2] + a * table[r1, col + 2]
        h = yaw_rotate(-psi, vx, vy)
        x_h[i, out + col] = h[0]
        x_h[i, out + col + 1] = h[1]
        x_h[i, out + col + 2] = vz


@wp.kernel
def reference_frame(
    table: wp.array2d(dtype=float),
    traj: wp.array2d(dtype=float),
    clip_start: wp.array(dtype=int),
    clip_len: wp.array(dtype=int),
    clip_scale: wp.array(dtype=float),
    env_clip: wp.array(dtype=int),
    env_frame: wp.array(dtype=int),
    env_anchor: wp.array(dtype=int),
    frame_ahead: int,
    root_ref: wp.array2d(dtype=float),
    p_h: wp.array2d(dtype=float),
):
    """s̄_root (N, 5) and ``p_h`` (N, 23) at frame ``env_frame + frame_ahead`` (held at the clip's end).

    s̄_root = [x, y, vx, vy, heading]: the human root's planar displacement since the episode's first
    frame ``env_anchor`` and its velocity, both rotated into the heading frame of that first frame and
    scaled by ``clip_scale`` (robot base height / human standing hip height); heading relative to the
    first frame's. The robot spawns at its env origin facing +x, so this is where it should be now.
    """
    i = wp.tid()
    c = env_clip[i]
    first = clip_start[c]
    r = first + wp.min(env_frame[i] + frame_ahead, clip_len[c] - 1)
    r0 = first + env_anchor[i]
    s = clip_scale[c]
    psi0 = traj[r0, 4]
    d = yaw_rotate(-psi0, traj[r, 0] - traj[r0, 0], traj[r, 1] - traj[r0, 1])
    v = yaw_rotate(-psi0, traj[r, 2], traj[r, 3])
    root_ref[i, 0] = s * d[0]
    root_ref[i, 1] = s * d[1]
    root_ref[i, 2] = s * v[0]
    root_ref[i, 3] = s * v[1]
    root_ref[i, 4] = wrap(traj[r, 4] - psi0)
    for j in range(P_H_DIM):
        p_h[i, j] = table[r, j]
