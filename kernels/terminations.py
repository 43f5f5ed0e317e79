"""Warp kernels that decide which envs end this step and put them back at their start state.

Termination reasons are bits of one int32 per env, so one array tells why every env ended:
"""

import warp as wp

TERM_CONTACT = wp.constant(1)  # a trunk, hip or thigh collider touches the ground
TERM_LOW_BASE = wp.constant(2)  # base height below the threshold
TERM_NONFINITE = wp.constant(4)  # NaN/inf in the state or reward (counted, reset, never propagated)
TERM_OVERFLOW = wp.constant(8)  # the solver ran out of contact/constraint rows (contacts were lost)
TERM_TIMEOUT = wp.constant(16)  # episode length reached (a truncation, not a failure)
TERM_ROOT_DISTANCE = wp.constant(32)  # the root is farther than allowed from s̄_root (a tracking failure, not a fall)
FALL_BITS = wp.constant(TERM_CONTACT | TERM_LOW_BASE | TERM_NONFINITE | TERM_OVERFLOW)  # the robot did not stay up
# the step's outcome is not physics (rows were dropped, or the state is lost): the learner must not see it
LOST_BITS = wp.constant(TERM_NONFINITE | TERM_OVERFLOW)
# |coordinate| or |velocity| beyond this (m, rad, m/s, rad/s) counts as non-finite: no robot gets there, and a value
# this large squared overflows float32 in the learners' running statistics as surely as a NaN poisons them
STATE_LIMIT = wp.constant(1.0e6)

# Newton's GeoType values for the primitives the asset uses.
GEO_SPHERE = wp.constant(3)
GEO_CAPSULE = wp.constant(4)
GEO_CYLINDER = wp.constant(6)
GEO_BOX = wp.constant(7)


@wp.func
def lowest_point_z(X: wp.transform, geo_type: int, scale: wp.vec3) -> float:
    """World z of the lowest point of a primitive with pose ``X``. ``scale`` is Newton's shape scale:
    box half extents; sphere radius; cylinder/capsule (radius, half height) along the local z axis."""
    c = wp.transform_get_translation(X)
    R = wp.quat_to_matrix(wp.transform_get_rotation(X))
    if geo_type == GEO_BOX:
        return c[2] - (wp.abs(R[2, 0]) * scale[0] + wp.abs(R[2, 1]) * scale[1] + wp.abs(R[2, 2]) * scale[2])
    if geo_type == GEO_SPHERE:
        return c[2] - scale[0]
    az = wp.abs(R[2, 2])  # cosine between the shape axis and world z
    if geo_type == GEO_CAPSULE:
        return c[2] - (az * scale[1] + scale[0])
    if geo_type == GEO_CYLINDER:
        return c[2] - (az * scale[1] + scale[0] * wp.sqrt(wp.max(1.0 - az * az, 0.0)))
    return c[2]


@wp.func
def watched_lowest_z(
    i: int,
    k: int,
    body_q: wp.array(dtype=wp.transform),
    shape_body: wp.array(dtype=int),
    shape_transform: wp.array(dtype=wp.transform),
    shape_type: wp.array(dtype=int),
    shape_scale: wp.array(dtype=wp.vec3),
    shapes_per_env: int,
    watched_shapes: wp.array(dtype=int),
) -> float:
    """World z of the lowest point of env ``i``'s ``k``-th watched shape."""
    s = i * shapes_per_env + watched_shapes[k]
    return lowest_point_z(body_q[shape_body[s]] * shape_transform[s], shape_type[s], shape_scale[s])


@wp.kernel
def ground_contacts(
    body_q: wp.array(dtype=wp.transform),
    shape_body: wp.array(dtype=int),
    shape_transform: wp.array(dtype=wp.transform),
    shape_type: wp.array(dtype=int),
    shape_scale: wp.array(dtype=wp.vec3),
    shapes_per_env: int,
    watched_shapes: wp.array(dtype=int),
    ground_z: float,
    margin: float,
    term: wp.array(dtype=wp.int32),
):
    """Flag TERM_CONTACT for envs where a watched shape reaches the ground plane (launch dim (N, S)).

    On a flat ground plane contact is a geometric fact: the shape's lowest point is at or below the
    plane (+ ``margin`` for the solver's soft contact). This needs no contact-force readback.
    """
    i, k = wp.tid()
    z = watched_lowest_z(i, k, body_q, shape_body, shape_transform, shape_type, shape_scale, shapes_per_env, watched_shapes)
    if z < ground_z + margin:
        wp.atomic_or(term, i, TERM_CONTACT)


@wp.kernel
def watched_clearance(
    body_q: wp.array(dtype=wp.transform),
    shape_body: wp.array(dtype=int),
    shape_transform: wp.array(dtype=wp.transform),
    shape_type: wp.array(dtype=int),
    shape_scale: wp.array(dtype=wp.vec3),
    shapes_per_env: int,
    watched_shapes: wp.array(dtype=int),
    ground_z: float,
    clearance: wp.array2d(dtype=float),
):
    """Height [m] of each watched shape's lowest point above the ground plane (launch dim (N, S)): which collider
    ``ground_contacts`` found on the ground (below its margin), for the diagnosis of falls."""
    i, k = wp.tid()
    z = watched_lowest_z(i, k, body_q, shape_body, shape_transform, shape_type, shape_scale, shapes_per_env, watched_shapes)
    clearance[i, k] = z - ground_z


@wp.kernel
def check_state(
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    coords_per_env: int,
    dofs_per_env: int,
    overflow: wp.array(dtype=wp.int32),
    capacity_bits: int,
    iteration_bits: int,
    reward_nonfinite: wp.array(dtype=wp.int32),
    episode_step: wp.array(dtype=wp.int32),
    episode_limit: wp.array(dtype=wp.int32),
    min_base_height: float,
    term: wp.array(dtype=wp.int32),
    counts: wp.array(dtype=wp.int64),
):
    """Per env: non-finite state (NaN, inf or beyond STATE_LIMIT), solver overflow, low base, time-out -> ``term``
    bits (launch dim N).

    ``overflow`` is the step's OR of the solver's per-world bitmask: ``capacity_bits`` mean contacts or
    constraint rows were dropped (the world's physics is wrong: terminate), ``iteration_bits`` only that
    the solver stopped at its iteration limit (counted, not terminated). ``counts`` accumulates totals
    since construction: [resets, contact, low base, non-finite, overflow, time-out, solver iteration
    limit]. ``episode_step`` is incremented here; it reaching ``episode_limit[i]`` (the episode length,
    or the steps left in the env's motion clip) is a time-out.
    """
    i = wp.tid()
    bits = term[i]
    finite = int(1)
    for k in range(coords_per_env):
        x = joint_q[i * coords_per_env + k]
        if not (wp.isfinite(x) and wp.abs(x) < STATE_LIMIT):
            finite = 0
    for k in range(dofs_per_env):
        x = joint_qd[i * dofs_per_env + k]
        if not (wp.isfinite(x) and wp.abs(x) < STATE_LIMIT):
            finite = 0
    if finite == 0 or reward_nonfinite[i] != 0:
        bits = bits | TERM_NONFINITE
    elif joint_q[i * coords_per_env + 2] < min_base_height:
        bits = bits | TERM_LOW_BASE
    if overflow[i] & capacity_bits:
        bits = bits | TERM_OVERFLOW
    if overflow[i] & iteration_bits:
        wp.atomic_add(counts, 6, wp.int64(1))
    step = episode_step[i] + 1
    episode_step[i] = step
    if step >= episode_limit[i]:
        bits = bits | TERM_TIMEOUT
    term[i] = bits
    if bits != 0:
        wp.atomic_add(counts, 0, wp.int64(1))
        if bits & TERM_CONTACT:
            wp.atomic_add(counts, 1, wp.int64(1))
        if bits & TERM_LOW_BASE:
            wp.atomic_add(counts, 2, wp.int64(1))
        if bits & TERM_NONFINITE:
            wp.atomic_add(counts, 3, wp.int64(1))
        if bits & TERM_OVERFLOW:
            wp.atomic_add(counts, 4, wp.int64(1))
        if bits & TERM_TIMEOUT:
            wp.atomic_add(counts, 5, wp.int64(1))


@wp.kernel
def root_distance(
    root: wp.array2d(dtype=float),
    root_ref: wp.array2d(dtype=float),
    max_distance: float,
    term: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int64),
):
    """Flag TERM_ROOT_DISTANCE where the planar root position is more than ``max_distance`` [m] from
    s̄_root (launch dim N); ``count[0]`` accumulates the flagged envs. ``root``/``root_ref``: (N, 5),
    columns [x, y, vx, vy, heading].

    DeepMimic-style early termination: a policy that stands still while the reference walks away would
    otherwise collect r_root ~ exp(-distance) for the rest of the episode, and the growing distance is not
    in its observation.
    """
    i = wp.tid()
    dx = root[i, 0] - root_ref[i, 0]
    dy = root[i, 1] - root_ref[i, 1]
    if dx * dx + dy * dy > max_distance * max_distance:
        wp.atomic_or(term, i, TERM_ROOT_DISTANCE)
        wp.atomic_add(count, 0, wp.int64(1))


@wp.kernel
def accumulate_overflow(step_overflow: wp.array(dtype=wp.int32), overflow: wp.array(dtype=wp.int32)):
    """OR one substep's per-world overflow bitmask into the policy step's (launch dim N)."""
    i = wp.tid()
    overflow[i] = overflow[i] | step_overflow[i]


@wp.kernel
def reset_envs(
    reset: wp.array(dtype=wp.int32),
    init_q: wp.array(dtype=float),
    coords_per_env: int,
    dofs_per_env: int,
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    target_q: wp.array(dtype=float),
    init_target_q: wp.array(dtype=float),
    warmstart: wp.array2d(dtype=float),
    prev_action: wp.array2d(dtype=float),
    episode_step: wp.array(dtype=wp.int32),
):
    """Put envs with ``reset[i] != 0`` back at their start state (launch dim N); others are untouched.

    The solver's warm-start acceleration is cleared too: after a NaN it would poison the next solve.
    """
    i = wp.tid()
    if reset[i] == 0:
        return
    for k in range(coords_per_env):
        joint_q[i * coords_per_env + k] = init_q[i * coords_per_env + k]
        target_q[i * coords_per_env + k] = init_target_q[k]
    for k in range(dofs_per_env):
        joint_qd[i * dofs_per_env + k] = 0.0
        warmstart[i, k] = 0.0
    for j in range(prev_action.shape[1]):
        prev_action[i, j] = 0.0
    episode_step[i] = 0


@wp.kernel
def flags_from_term(
    term: wp.array(dtype=wp.int32),
    reset: wp.array(dtype=wp.int32),
    done: wp.array(dtype=wp.bool),
    time_out: wp.array(dtype=wp.bool),
    fall: wp.array(dtype=wp.bool),
    lost: wp.array(dtype=wp.bool),
):
    """From each env's termination bits (launch dim N): the reset mask (1 if any bit is set) and the step's flags
    done (any bit), time_out (TERM_TIMEOUT), fall (FALL_BITS) and lost (LOST_BITS: the step's outcome is not
    physics), so the step hands them out without torch ops."""
    i = wp.tid()
    bits = term[i]
    reset[i] = wp.where(bits != 0, 1, 0)
    done[i] = bits != 0
    time_out[i] = (bits & TERM_TIMEOUT) != 0
    fall[i] = (bits & FALL_BITS) != 0
    lost[i] = (bits & LOST_BITS) != 0


@wp.kernel
def count_flags(flags: wp.array(dtype=wp.int32), total: wp.array(dtype=wp.int64)):
    """total[0] += number of nonzero flags (launch dim N)."""
    i = wp.tid()
    if flags[i] != 0:
        wp.atomic_add(total, 0, wp.int64(1))
