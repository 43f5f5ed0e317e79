# SPDX-License-Identifier: BSD-3-Clause
"""Warp kernels of the domain randomisation (crossloco/sim/randomization.py drives them; ranges and sources there).

Every sample comes from a counter-based generator: ``env_rng(seed, stream, env, episode, step)`` hashes the run's
seed, what is being sampled (a ``STREAM_*`` tag), the env index and the env's episode and step counters into a
fresh Warp RNG state. No generator state is carried between launches, so a sample depends only on those five
numbers: the same seed gives the same samples on every device and after a checkpoint resume (the counters are
part of the env's state), another seed gives others. Each kernel draws the same count of numbers whatever the
ranges, so fixing one quantity (a range ``(x, x)``) does not shift the samples of the others.

Ranges arrive as ``wp.vec2`` (low, high); a uniform sample is ``low + (high - low) u`` with u ~ U[0, 1), exactly
``low`` when the range is a point.
"""

import warp as wp

from .common import NUM_JOINTS, TWO_PI

STREAM_BODY = wp.constant(1)  # trunk mass, centre of mass, joint armature (once per env)
STREAM_EPISODE = wp.constant(2)  # friction, motor strength, damping, latency, first push (every reset)
STREAM_PUSH = wp.constant(3)  # each push's kick and the wait to the next
STREAM_NOISE = wp.constant(4)  # observation noise (every observation)


@wp.func
def env_rng(seed: int, stream: int, env: int, episode: int, step: int) -> wp.uint32:
    """A fresh RNG state for (seed, stream, env, episode, step): PCG hashes chained through Warp's ``rand_init``."""
    s = wp.rand_init(seed, stream)
    s = wp.rand_init(int(s), env)
    s = wp.rand_init(int(s), episode)
    return wp.rand_init(int(s), step)


@wp.func
def uniform(r: wp.vec2, u: float) -> float:
    """``r[0] + (r[1] - r[0]) u``: a U(r) sample from u ~ U[0, 1) (Warp functions take the RNG state by value, so
    the kernels draw u themselves, one draw per sample whatever the range)."""
    return r[0] + (r[1] - r[0]) * u


@wp.func
def steps_between(r: wp.vec2, u: float) -> int:
    """A wait of U(r) policy steps, rounded, at least 1."""
    return wp.max(1, int(wp.round(uniform(r, u))))


@wp.kernel
def apply_body_params(
    seed: int,
    mass_range: wp.vec2,
    com_offset: float,
    armature_range: wp.vec2,
    trunk_mass: float,
    trunk_com: wp.vec3,
    trunk_inertia: wp.mat33,
    bodies_per_env: int,
    dofs_per_env: int,
    joint_dof: wp.array(dtype=int),
    body_mass: wp.array(dtype=float),
    body_inv_mass: wp.array(dtype=float),
    body_com: wp.array(dtype=wp.vec3),
    body_inertia: wp.array(dtype=wp.mat33),
    body_inv_inertia: wp.array(dtype=wp.mat33),
    joint_armature: wp.array(dtype=float),
    mass_delta: wp.array(dtype=float),
    com_delta: wp.array(dtype=wp.vec3),
    armature: wp.array2d(dtype=float),
):
    """Per env (launch dim N): trunk mass + U(mass_range), its centre of mass + U(-c, c) per axis, the inertia
    tensor scaled with the mass (a payload spread like the trunk), and every leg joint's armature U(armature_range),
    written into Newton's model arrays; the samples are kept in ``mass_delta``, ``com_delta`` and ``armature``."""
    i = wp.tid()
    rng = env_rng(seed, STREAM_BODY, i, 0, 0)
    dm = uniform(mass_range, wp.randf(rng))
    dc = wp.vec3(
        uniform(wp.vec2(-com_offset, com_offset), wp.randf(rng)),
        uniform(wp.vec2(-com_offset, com_offset), wp.randf(rng)),
        uniform(wp.vec2(-com_offset, com_offset), wp.randf(rng)),
    )
    b = i * bodies_per_env
    m = trunk_mass + dm
    inertia = trunk_inertia * (m / trunk_mass)
    body_mass[b] = m
    body_inv_mass[b] = 1.0 / m
    body_com[b] = trunk_com + dc
    body_inertia[b] = inertia
    body_inv_inertia[b] = wp.inverse(inertia)
    mass_delta[i] = dm
    com_delta[i] = dc
    for j in range(NUM_JOINTS):
        a = uniform(armature_range, wp.randf(rng))
        joint_armature[i * dofs_per_env + joint_dof[j]] = a
        armature[i, j] = a


@wp.kernel
def sample_episode_params(
    reset: wp.array(dtype=wp.int32),
    seed: int,
    friction_range: wp.vec2,
    kp_range: wp.vec2,
    kd_range: wp.vec2,
    effort_range: wp.vec2,
    damping_range: wp.vec2,
    latency_range: wp.vec2i,
    push_wait_range: wp.vec2,
    default_q: wp.array(dtype=float),
    difficulty: wp.array(dtype=float),
    episode: wp.array(dtype=wp.int32),
    friction: wp.array(dtype=float),
    gains: wp.array3d(dtype=float),
    latency: wp.array(dtype=wp.int32),
    push_next: wp.array(dtype=wp.int32),
    held_targets: wp.array2d(dtype=float),
):
    """Envs with ``reset[i] != 0`` start episode ``episode[i] + 1`` with fresh samples (launch dim N).

    ``gains[i, j]`` holds joint j's factors of kp, kd and the effort limit and its damping [N m s/rad];
    ``latency[i]`` is the substeps the PD targets lag (uniform over ``latency_range``, both ends included);
    ``push_next[i]`` the episode step of the first push. The latency buffer starts at the spawn targets.
    The friction is drawn at ``difficulty[0]`` in [0, 1] of the way from 1 (the assets' own) to the sample: the
    curriculum's share of the range (1: the whole range).
    """
    i = wp.tid()
    if reset[i] == 0:
        return
    e = episode[i] + 1
    episode[i] = e
    rng = env_rng(seed, STREAM_EPISODE, i, e, 0)
    friction[i] = 1.0 + difficulty[0] * (uniform(friction_range, wp.randf(rng)) - 1.0)
    for j in range(NUM_JOINTS):
        gains[i, j, 0] = uniform(kp_range, wp.randf(rng))
        gains[i, j, 1] = uniform(kd_range, wp.randf(rng))
        gains[i, j, 2] = uniform(effort_range, wp.randf(rng))
        gains[i, j, 3] = uniform(damping_range, wp.randf(rng))
        held_targets[i, j] = default_q[j]
    span = latency_range[1] - latency_range[0] + 1
    latency[i] = latency_range[0] + wp.min(int(wp.randf(rng) * float(span)), span - 1)
    push_next[i] = steps_between(push_wait_range, wp.randf(rng))


@wp.kernel
def write_episode_params(
    friction: wp.array(dtype=float),
    gains: wp.array3d(dtype=float),
    kp: wp.array(dtype=float),
    kd: wp.array(dtype=float),
    effort: wp.array(dtype=float),
    shapes_per_env: int,
    dofs_per_env: int,
    joint_dof: wp.array(dtype=int),
    shape_mu: wp.array(dtype=float),
    joint_target_ke: wp.array(dtype=float),
    joint_target_kd: wp.array(dtype=float),
    joint_effort_limit: wp.array(dtype=float),
    joint_damping: wp.array(dtype=float),
):
    """Env i's samples into Newton's model arrays (launch dim N): every shape's friction (the ground's is 0, and
    MuJoCo takes the larger of two geoms' frictions), and kp, kd, effort limit (nominal x factor) and damping of
    each leg DOF."""
    i = wp.tid()
    mu = friction[i]
    for k in range(shapes_per_env):
        shape_mu[i * shapes_per_env + k] = mu
    for j in range(NUM_JOINTS):
        d = i * dofs_per_env + joint_dof[j]
        joint_target_ke[d] = kp[j] * gains[i, j, 0]
        joint_target_kd[d] = kd[j] * gains[i, j, 1]
        joint_effort_limit[d] = effort[j] * gains[i, j, 2]
        joint_damping[d] = gains[i, j, 3]


@wp.kernel
def push_bases(
    seed: int,
    speed_range: wp.vec2,
    push_wait_range: wp.vec2,
    dofs_per_env: int,
    difficulty: wp.array(dtype=float),
    episode: wp.array(dtype=wp.int32),
    episode_step: wp.array(dtype=wp.int32),
    push_next: wp.array(dtype=wp.int32),
    joint_qd: wp.array(dtype=float),
    kick: wp.array(dtype=wp.vec2),
):
    """Kick the bases that are due (launch dim N): a planar velocity change of speed U(speed_range) [m/s] in a
    uniformly random direction, added to the free joint's linear velocity (world frame) before the step's physics,
    then the next push U(push_wait_range) steps later, the speed scaled by ``difficulty[0]`` (the curriculum's share).
    ``kick[i]`` is the env's last kick (0 if none this step)."""
    i = wp.tid()
    t = episode_step[i]
    if t < push_next[i]:
        kick[i] = wp.vec2(0.0, 0.0)
        return
    rng = env_rng(seed, STREAM_PUSH, i, episode[i], t)
    speed = difficulty[0] * uniform(speed_range, wp.randf(rng))
    angle = TWO_PI * wp.randf(rng)
    dv = wp.vec2(speed * wp.cos(angle), speed * wp.sin(angle))
    d0 = i * dofs_per_env
    joint_qd[d0 + 0] = joint_qd[d0 + 0] + dv[0]
    joint_qd[d0 + 1] = joint_qd[d0 + 1] + dv[1]
    kick[i] = dv
    push_next[i] = t + steps_between(push_wait_range, wp.randf(rng))


@wp.kernel
def hold_targets(
    latency: wp.array(dtype=wp.int32),
    coords_per_env: int,
    joint_coord: wp.array(dtype=int),
    held_targets: wp.array2d(dtype=float),
    target_q: wp.array(dtype=float),
):
    """Action latency, start of a policy step (launch dim (N, 12)): the targets just written are kept in
    ``held_targets`` and, where the env lags (``latency[i] > 0`` substeps), the previous step's targets are put back
    for the first substeps; :func:`release_targets` applies the new ones at substep ``latency[i]``."""
    i, j = wp.tid()
    c = i * coords_per_env + joint_coord[j]
    new = target_q[c]
    old = held_targets[i, j]
    held_targets[i, j] = new
    if latency[i] > 0:
        target_q[c] = old


@wp.kernel
def release_targets(
    substep: int,
    latency: wp.array(dtype=wp.int32),
    coords_per_env: int,
    joint_coord: wp.array(dtype=int),
    held_targets: wp.array2d(dtype=float),
    target_q: wp.array(dtype=float),
):
    """Before physics substep ``substep`` (1 .. decimation - 1): envs whose latency ends here get this step's
    targets (launch dim (N, 12)). A latency of ``decimation`` substeps or more delays the targets by a whole step."""
    i, j = wp.tid()
    if latency[i] == substep:
        target_q[i * coords_per_env + joint_coord[j]] = held_targets[i, j]


@wp.func
def noisy(x: float, scale: float, u: float) -> float:
    """legged_gym's noise: x + scale * U(-1, 1), from u ~ U[0, 1)."""
    return x + scale * (2.0 * u - 1.0)


@wp.kernel
def observation_noise(
    seed: int,
    episode: wp.array(dtype=wp.int32),
    episode_step: wp.array(dtype=wp.int32),
    s_r: wp.array2d(dtype=float),
    orientation: float,
    dof_pos: float,
    lin_vel: float,
    ang_vel: float,
    dof_vel: float,
    s_r_policy: wp.array2d(dtype=float),
):
    """The policy's copy of ``s_r`` (N, 47) with uniform noise (launch dim N; layout in crossloco/sim/layout.py):
    joint angles, base linear and angular velocity and joint velocities get ``scale * U(-1, 1)`` each; the
    heading-free orientation is turned by a rotation vector of components ``orientation * U(-1, 1)`` [rad] (the
    tilt error legged_gym's projected-gravity noise stands for), renormalised with w >= 0. Base height and the
    previous action are copied unchanged."""
    i = wp.tid()
    rng = env_rng(seed, STREAM_NOISE, i, episode[i], episode_step[i])
    s_r_policy[i, 0] = s_r[i, 0]
    rv = wp.vec3(
        noisy(0.0, orientation, wp.randf(rng)), noisy(0.0, orientation, wp.randf(rng)), noisy(0.0, orientation, wp.randf(rng))
    )
    angle = wp.length(rv)
    dq = wp.quat_identity()
    if angle > 0.0:
        dq = wp.quat_from_axis_angle(rv / angle, angle)
    q = wp.normalize(dq * wp.quat(s_r[i, 1], s_r[i, 2], s_r[i, 3], s_r[i, 4]))
    if q[3] < 0.0:
        q = wp.quat(-q[0], -q[1], -q[2], -q[3])
    for k in range(4):
        s_r_policy[i, 1 + k] = q[k]
    for j in range(NUM_JOINTS):
        s_r_policy[i, 5 + j] = noisy(s_r[i, 5 + j], dof_pos, wp.randf(rng))
        s_r_policy[i, 23 + j] = noisy(s_r[i, 23 + j], dof_vel, wp.randf(rng))
        s_r_policy[i, 35 + j] = s_r[i, 35 + j]
    for k in range(3):
        s_r_policy[i, 17 + k] = noisy(s_r[i, 17 + k], lin_vel, wp.randf(rng))
        s_r_policy[i, 20 + k] = noisy(s_r[i, 20 + k], ang_vel, wp.randf(rng))
