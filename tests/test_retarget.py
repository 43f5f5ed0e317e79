"""The DeepMimic baseline: leg kinematics against the URDF, the retargeting's gait patterns (the paper's tripod
walk and the trot), the tracking reward, on every shipped robot's leg model (read from its URDF, as the preset
reads it)."""

from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from crossloco.config import VALUE_BEFORE_FIELD, MotionConfig
from crossloco.core.rotations import yaw_matrix
from crossloco.kernels import imitation as imit_k
from crossloco.learn.runner import Runner, make_config
from crossloco.motion.human import gaussian_smooth, load_clip
from crossloco.robot.description import ROBOTS, load_robot
from crossloco.robot.retarget import leg_ik, leg_time_warps, retarget, swing_intervals, time_warp
from tests.test_motion import CANONICAL, make_clip, rigid_motion

WALK = Path(__file__).resolve().parents[1] / "data" / "synthetic" / "walk.bvh"
FR, FL, RR, RL = range(4)


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    desc = load_robot(request.param)
    return desc, desc.leg_geometry()


@pytest.fixture(scope="module")
def walk():
    return load_clip(WALK)  # 8 s straight walk, 50 Hz after resampling


def _lift(ref, legs):
    """Height (T, 4) of each robot foot above its ground contact: base height + foot height - foot radius."""
    return ref[:, 36, None] + ref[:, 24:36].reshape(-1, 4, 3)[:, :, 2] - legs.foot_radius


def _one_foot_clip(lift, forward=0.5):
    """The stick figure standing still while its left foot steps up by ``lift`` (T,) and forward by ``forward`` x it."""
    T = len(lift)
    c = rigid_motion(T, 50.0, lambda t: 0.0, lambda t: np.zeros(3))
    lf = CANONICAL.index("left_foot")
    c[:, lf, 2] += lift
    c[:, lf, 0] += forward * lift
    return make_clip(c)


def test_leg_geometry_is_the_urdfs(robot):
    desc, legs = robot
    joints = {j.name: j for j in desc.articulation().joints}
    for k, leg in enumerate(("FR", "FL", "RR", "RL")):
        hip, thigh, calf = (joints[f"{leg}_{kind}_joint"] for kind in ("hip", "thigh", "calf"))
        np.testing.assert_allclose(hip.frame.p, legs.hip_pos[k], atol=1e-9)
        np.testing.assert_allclose(thigh.frame.p, [0, legs.thigh_offset[k], 0], atol=1e-9)
        np.testing.assert_allclose(calf.frame.p, [0, 0, -legs.thigh_length], atol=1e-9)
        np.testing.assert_allclose([hip.axis, thigh.axis, calf.axis], [[1, 0, 0], [0, 1, 0], [0, 1, 0]], atol=1e-12)


def test_ik_inverts_fk_and_clamps_unreachable_targets(robot):
    desc, legs = robot
    l1, l2 = legs.thigh_length, legs.calf_length
    rng = np.random.default_rng(0)
    for leg in range(4):
        q = np.stack([rng.uniform(-0.6, 0.6, 500), rng.uniform(-0.5, 1.8, 500), rng.uniform(-2.6, -0.4, 500)], 1)
        p = legs.foot(q, leg)
        np.testing.assert_allclose(legs.foot(leg_ik(legs, p, leg), leg), p, atol=1e-9)  # every reachable foot is reached
        below = l1 * np.cos(q[:, 1]) + l2 * np.cos(q[:, 1] + q[:, 2]) > 0  # foot below the hip: one solution
        assert below.mean() > 0.8
        np.testing.assert_allclose(leg_ik(legs, p[below], leg), q[below], atol=1e-9)
        far = legs.hip_pos[leg] + np.array([0.0, 0.0, -2.0])  # 2 m below the hip: out of reach
        q_far = leg_ik(legs, far, leg)
        assert np.isfinite(q_far).all() and abs(q_far[2]) < 1e-2  # a straight leg pointing at it
    # with the hips at 0 the default pose's feet hang below the hips (0.405 m for the Aliengo's thigh 0.6, calf -1.25)
    q0 = np.array(desc.default_joint_pos).reshape(4, 3)
    q0[:, 0] = 0.0
    feet = legs.feet(q0.ravel())
    np.testing.assert_allclose(feet[:, 2], legs.hip_pos[:, 2] - (l1 * np.cos(q0[:, 1]) + l2 * np.cos(q0[:, 1] + q0[:, 2])),
                               atol=1e-12)


def test_fk_kernel_matches_numpy(robot):
    legs = robot[1]
    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, (64, 12)).astype(np.float32)
    s_r = np.zeros((64, 47), np.float32)
    s_r[:, 5:17] = q
    ref = np.zeros((64, 37), np.float32)
    ref[:, :12] = q
    ref[:, 24:36] = legs.feet(q.astype(np.float64)).reshape(64, 12)
    ref[:, 36] = s_r[:, 0] = 0.4
    s_r[:, 4] = 1.0  # upright
    out = _imitation(legs, s_r, np.zeros((64, 5), np.float32), np.zeros((64, 5), np.float32), ref)
    np.testing.assert_allclose(out[1][:, 2], 1.0, atol=1e-5)  # feet from the kernel's FK = NumPy's FK
    np.testing.assert_allclose(out[0], 1.0, atol=1e-5)  # perfect tracking: the weights sum to 1


def _imitation(legs, s_r, root, root_ref, ref, cfg=None):
    from crossloco.config import ImitationConfig

    c = cfg or ImitationConfig()
    n = len(s_r)
    w = wp.array([c.w_pose, c.w_velocity, c.w_end_effector, c.w_root_pose, c.w_root_velocity], dtype=float)
    k = wp.array([c.k_pose, c.k_velocity, c.k_end_effector, c.k_root_position, c.k_root_rotation, c.k_root_velocity], dtype=float)
    geometry = [wp.array(legs.hip_pos, dtype=wp.vec3), wp.array(legs.thigh_offset, dtype=float), legs.thigh_length,
                legs.calf_length]
    r, terms, bad = wp.zeros(n, dtype=float), wp.zeros((n, 5), dtype=float), wp.zeros(n, dtype=wp.int32)
    wp.launch(imit_k.imitation_reward, dim=n,
              inputs=[wp.array(s_r), wp.array(root), wp.array(root_ref), wp.array(ref), w, k, *geometry],
              outputs=[r, terms, bad], device="cpu")
    return r.numpy(), terms.numpy(), bad.numpy()


def test_tracking_reward_matches_the_formula(robot):
    from crossloco.config import ImitationConfig

    legs = robot[1]
    c = ImitationConfig()
    rng = np.random.default_rng(2)
    n = 32
    s_r = rng.normal(0, 0.3, (n, 47)).astype(np.float32)
    root, root_ref = rng.normal(0, 0.3, (n, 5)).astype(np.float32), rng.normal(0, 0.3, (n, 5)).astype(np.float32)
    ref = rng.normal(0, 0.3, (n, 37)).astype(np.float32)
    r, terms, bad = _imitation(legs, s_r, root, root_ref, ref)
    s, rt, rr, f = (a.astype(np.float64) for a in (s_r, root, root_ref, ref))
    feet = legs.feet(s[:, 5:17]).reshape(n, 12)
    dpsi = np.arctan2(np.sin(rt[:, 4] - rr[:, 4]), np.cos(rt[:, 4] - rr[:, 4]))
    expected = np.stack([
        np.exp(-c.k_pose * ((s[:, 5:17] - f[:, :12]) ** 2).sum(1)),
        np.exp(-c.k_velocity * ((s[:, 23:35] - f[:, 12:24]) ** 2).sum(1)),
        np.exp(-c.k_end_effector * ((feet - f[:, 24:36]) ** 2).sum(1)),
        np.exp(-c.k_root_position * ((rt[:, :2] - rr[:, :2]) ** 2).sum(1) + -c.k_root_position * (s[:, 0] - f[:, 36]) ** 2
               - c.k_root_rotation * (dpsi**2 + 4 * (s[:, 1:4] ** 2).sum(1))),
        np.exp(-c.k_root_velocity * ((rt[:, 2:4] - rr[:, 2:4]) ** 2).sum(1)),
    ], 1)  # fmt: skip
    np.testing.assert_allclose(terms, expected, rtol=2e-4, atol=1e-6)
    w = np.array([c.w_pose, c.w_velocity, c.w_end_effector, c.w_root_pose, c.w_root_velocity])
    np.testing.assert_allclose(r, expected @ w, rtol=2e-4, atol=1e-6)
    assert not bad.any()


def test_retargeting_follows_the_diagonal_gait(robot):
    desc, legs = robot
    rate = 50.0
    T = 100
    lift = 0.1 * np.clip(np.sin(2 * np.pi * np.arange(T) / rate), 0, None)  # the left foot steps up and down
    clip = _one_foot_clip(lift)  # and forward while it is up
    scale = desc.standing_height() / clip.standing_hip_height
    ref = retarget(clip, scale, legs, desc.default_joint_pos, gait="trot")
    assert ref.shape == (T, 37) and np.isfinite(ref).all()
    feet = ref[:, 24:36].reshape(T, 4, 3)
    # FL and RR (driven by the left foot) rise by the scaled lift; FR and RL stay down
    for leg in (1, 2):
        np.testing.assert_allclose(feet[:, leg, 2] - feet[0, leg, 2], scale * lift, atol=2e-3)
        np.testing.assert_allclose(feet[:, leg, 0] - feet[0, leg, 0], scale * 0.5 * lift, atol=2e-3)
    for leg in (0, 3):
        np.testing.assert_allclose(feet[:, leg, 2], feet[0, leg, 2], atol=1e-6)
    # standing feet touch the ground: base height minus foot height = foot radius
    np.testing.assert_allclose(ref[0, 36] + feet[0, 0, 2], legs.foot_radius, atol=1e-5)
    # the joint angles put the feet there (FK of the reference angles)
    q = ref[:, :12].astype(np.float64)
    for leg in range(4):
        np.testing.assert_allclose(legs.foot(q[:, 3 * leg : 3 * leg + 3], leg), feet[:, leg], atol=1e-5)


def test_tripod_splits_each_swing_between_the_rear_and_the_front_leg(robot):
    """One human swing: RL takes its first half at double speed, then FL the second; FR and RR stay down."""
    desc, legs = robot
    T = 100
    lift = 0.1 * np.clip(np.sin(2 * np.pi * np.arange(T) / 50.0), 0, None)  # up during frames 1-24 and 51-74
    clip = _one_foot_clip(lift)
    scale = desc.standing_height() / clip.standing_hip_height
    ref = retarget(clip, scale, legs, desc.default_joint_pos)  # the default gait
    feet = ref[:, 24:36].reshape(T, 4, 3)
    tau = leg_time_warps(clip)
    for leg in (FL, RL):  # the left foot's signals at the leg's warped time
        np.testing.assert_allclose(feet[:, leg, 2] - feet[0, leg, 2], scale * np.interp(tau[leg], np.arange(T), lift),
                                   atol=2e-3)
    for leg in (FR, RR):
        np.testing.assert_allclose(feet[:, leg, 2], feet[0, leg, 2], atol=1e-6)
    up = _lift(ref, legs) > 0.01
    for a, b in swing_intervals(lift):
        rear, front = np.flatnonzero(up[a : b + 1, RL]) + a, np.flatnonzero(up[a : b + 1, FL]) + a
        assert len(rear) and len(front) and rear.max() < front.min() and rear.max() <= (a + b) / 2 <= front.min()
        assert scale * lift.max() - 2e-3 < _lift(ref, legs)[a : b + 1, [RL, FL]].max(0).min()  # both reach the top
    assert not (up.sum(1) > 1).any()


def test_tripod_walk_lifts_one_foot_at_a_time(robot, walk):
    """On the walk clip at most one robot foot is up (> 1 cm) in every frame (measured: all 399 frames on every
    robot; the trot: 33-38 %), and each side's rear leg lifts before its front leg within each human swing."""
    desc, legs = robot
    scale = desc.standing_height() / walk.standing_hip_height
    ref = retarget(walk, scale, legs, desc.default_joint_pos, gait="tripod")
    assert ref.shape == (walk.num_frames, 37) and np.isfinite(ref).all()
    up = _lift(ref, legs) > 0.01
    assert (up.sum(1) <= 1).mean() >= 0.98
    trot_up = _lift(retarget(walk, scale, legs, desc.default_joint_pos, gait="trot"), legs) > 0.01
    assert (trot_up.sum(1) <= 1).mean() < 0.5
    c = walk.canonical
    for foot, rear_leg, front_leg in (("left_foot", RL, FL), ("right_foot", RR, FR)):
        z = c[:, CANONICAL.index(foot), 2]
        swings = swing_intervals(z - np.percentile(z, 5))
        assert len(swings) >= 6  # 8 s of walking at about one stride a second
        inside = np.zeros(len(z), bool)
        for a, b in swings:
            inside[a : b + 1] = True
            rear, front = np.flatnonzero(up[a : b + 1, rear_leg]) + a, np.flatnonzero(up[a : b + 1, front_leg]) + a
            assert len(rear) and len(front) and rear.max() < front.min(), (foot, a, b)
        assert not up[~inside][:, [rear_leg, front_leg]].any()  # a leg swings only while its human foot does


def _retarget_before_the_gait_choice(clip, scale, legs, default_pose, smoothing_s=0.4):
    """crossloco.retarget.retarget as it was before the gait became a choice (the trot, verbatim)."""
    c = clip.canonical
    T = clip.num_frames
    traj = clip.trajectory(smoothing_s)
    yaw_inv = yaw_matrix(-traj[:, 4])
    root = c[:, CANONICAL.index("root")]
    base_z = scale * gaussian_smooth(root[:, 2], 0.05 * clip.rate_hz)
    nominal = legs.feet(default_pose)
    stand_z = nominal[:, 2].mean()
    feet = np.empty((T, 4, 3))
    for leg, driver in enumerate(("right_foot", "left_foot", "left_foot", "right_foot")):
        f = c[:, CANONICAL.index(driver)]
        rel = np.einsum("tab,tb->ta", yaw_inv, f - root)
        fore = scale * (rel[:, 0] - np.median(rel[:, 0]))
        lift = scale * np.maximum(f[:, 2] - np.percentile(f[:, 2], 5), 0.0)
        feet[:, leg, 0] = nominal[leg, 0] + fore
        feet[:, leg, 1] = nominal[leg, 1]
        feet[:, leg, 2] = -base_z + legs.foot_radius + lift
    feet[:, :, 2] = np.maximum(feet[:, :, 2], stand_z - 0.2)
    q = np.stack([leg_ik(legs, feet[:, leg], leg) for leg in range(4)], 1).reshape(T, 12)
    qd = np.gradient(np.unwrap(q, axis=0), 1.0 / clip.rate_hz, axis=0) if T > 1 else np.zeros_like(q)
    return np.concatenate([q, qd, legs.feet(q).reshape(T, 12), base_z[:, None]], 1).astype(np.float32)


def test_trot_is_unchanged_and_moves_the_diagonal_pairs_together(robot, walk):
    desc, legs = robot
    scale = desc.standing_height() / walk.standing_hip_height
    ref = retarget(walk, scale, legs, desc.default_joint_pos, gait="trot")
    before = _retarget_before_the_gait_choice(walk, scale, legs, desc.default_joint_pos)
    assert np.array_equal(ref.view(np.uint32), before.view(np.uint32))  # bitwise
    lift = _lift(ref, legs)
    assert lift.max() > 0.03
    np.testing.assert_allclose(lift[:, FL], lift[:, RR], atol=1e-6)
    np.testing.assert_allclose(lift[:, FR], lift[:, RL], atol=1e-6)
    np.testing.assert_array_equal(leg_time_warps(walk, "trot"), np.tile(np.arange(walk.num_frames), (4, 1)))


def test_tripod_time_warps_are_monotone_and_keep_the_clip_ends(walk):
    T = 100
    clips = {
        "walk": walk,
        "one step": _one_foot_clip(0.1 * np.clip(np.sin(2 * np.pi * np.arange(T) / 50.0), 0, None)),
        "up at both ends": _one_foot_clip(0.1 * np.clip(np.cos(2 * np.pi * np.arange(T) / 49.5), 0, None)),
    }
    for name, clip in clips.items():
        tau = leg_time_warps(clip, "tripod")
        assert tau.shape == (4, clip.num_frames), name
        assert (np.diff(tau, axis=1) >= 0).all(), name
        np.testing.assert_array_equal(tau[:, 0], 0.0, err_msg=name)
        np.testing.assert_array_equal(tau[:, -1], clip.num_frames - 1, err_msg=name)
        assert not np.array_equal(tau, np.tile(np.arange(clip.num_frames), (4, 1))), name
    # a clip without swings (standing) is not warped
    still = _one_foot_clip(np.zeros(T))
    np.testing.assert_array_equal(leg_time_warps(still, "tripod"), np.tile(np.arange(T), (4, 1)))
    # the knots: one swing [2, 8] (midpoint 5) in 12 frames
    rear, front = time_warp([(2, 8)], 12, rear=True), time_warp([(2, 8)], 12, rear=False)
    np.testing.assert_allclose(rear, [0, 1, 2, 4, 6, 8, 8.5, 9, 9.5, 10, 10.5, 11])
    np.testing.assert_allclose(front, [0, 0.4, 0.8, 1.2, 1.6, 2, 4, 6, 8, 9, 10, 11])
    # swing detection: short gaps merged, short blips dropped, each swing bracketed by the frames down around it
    h = np.zeros(30)
    h[3:8] = h[9:12] = 0.05  # one swing with a 1-frame gap
    h[20:22] = 0.05  # a 2-frame blip
    h[26:] = 0.05  # a swing running off the end
    assert swing_intervals(h) == [(2, 12), (25, 29)]


def test_gait_is_a_config_choice_and_unknown_gaits_raise(robot, walk):
    desc, legs = robot
    assert MotionConfig().retarget_gait == "tripod" and VALUE_BEFORE_FIELD["MotionConfig", "retarget_gait"] == "trot"
    scale = desc.standing_height() / walk.standing_hip_height
    with pytest.raises(ValueError, match="gait"):
        retarget(walk, scale, legs, desc.default_joint_pos, gait="pace")
    with pytest.raises(ValueError, match="gait"):
        leg_time_warps(walk, "Tripod")


def test_deepmimic_preset_runs(tmp_path):
    cfg = make_config("deepmimic", env__num_envs=4, network__actor_hidden=(32, 32), network__critic_hidden=(32, 32),
                      network__mapper_hidden=(32, 32))
    assert cfg.env.reward.w_cpd == 0 and cfg.env.reward.w_root == 0 and cfg.motion.retarget
    runner = Runner(cfg, tmp_path, log=lambda s: None)
    row = runner.learn(1)
    obs, rewards, dones, extras = runner.task.step(torch.zeros(4, 12))
    terms = extras["terms"]
    assert "r_imit" in terms and bool(((terms["r_imit"] >= 0) & (terms["r_imit"] <= 1)).all())
    assert 0 <= row["acr"] <= 1  # the mappers are co-trained, so ACR is measured
