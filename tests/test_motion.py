"""Human motion: skeleton maps, resampling, the paper's p_h / x_h / s̄_root, and the device motion library.

References are analytic (rigid motions of a stick figure with known heading, velocity and turn rate)
or the NumPy implementations in crossloco.motion.human, which the Warp kernels must reproduce.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from crossloco.config import MotionConfig
from crossloco.core.rotations import matrix_to_quat, quat_slerp, quat_to_matrix, rotation_log, yaw_matrix
from crossloco.motion.bvh import parse_bvh
from crossloco.motion.clips import find_clips, load_clips
from crossloco.motion.human import HumanClip, human_feature, load_clip, reference_root, resample
from crossloco.motion.skeleton import BUILTIN_MAPS, CANONICAL, SkeletonError, detect, load_map
from crossloco.sim.motion_library import MotionLibrary

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# A standing stick figure in its root frame (x forward, y left, z up), metres; hips 0.9 m above ground.
STAND = {
    "root": (0, 0, 0.95), "spine": (0, 0, 1.25), "head": (0, 0, 1.65),
    "left_shoulder": (0, 0.2, 1.45), "left_elbow": (0.05, 0.25, 1.18), "left_hand": (0.12, 0.25, 0.95),
    "right_shoulder": (0, -0.2, 1.45), "right_elbow": (0.05, -0.25, 1.18), "right_hand": (0.12, -0.25, 0.95),
    "left_hip": (0, 0.1, 0.9), "left_knee": (0.02, 0.1, 0.48), "left_foot": (0, 0.1, 0.07),
    "right_hip": (0, -0.1, 0.9), "right_knee": (0.02, -0.1, 0.48), "right_foot": (0, -0.1, 0.07),
}  # fmt: skip
POSE = np.array([STAND[c] for c in CANONICAL], dtype=np.float64)


def make_clip(canonical: np.ndarray, rate: float = 50.0, name: str = "analytic") -> HumanClip:
    """A HumanClip whose source skeleton is just the canonical joints."""
    T, J = canonical.shape[:2]
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (T, J, 1))
    return HumanClip(name, name, "test", rate, rate, list(CANONICAL), np.r_[-1, np.zeros(J - 1, int)], canonical, quats, canonical)


def rigid_motion(T, rate, psi_fn, pos_fn):
    """The stick figure at heading psi_fn(t) with its root over pos_fn(t) (3,) (root height kept)."""
    t = np.arange(T) / rate
    out = np.empty((T, 15, 3))
    for k, tk in enumerate(t):
        R = yaw_matrix(np.array(psi_fn(tk)))
        out[k] = (POSE - POSE[0]) @ R.T + POSE[0] + pos_fn(tk)
    return out


# ------------------------------------------------------------------ rotations and resampling


def test_quat_round_trip_and_slerp():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    R = quat_to_matrix(q)
    np.testing.assert_allclose(matrix_to_quat(R), q, atol=1e-10)
    # slerp about a fixed axis at fraction t rotates by t * angle
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q0, q1 = np.array([0, 0, 0, 1.0]), np.r_[axis * np.sin(1.2), np.cos(1.2)]  # 2.4 rad
    for t in (0.0, 0.25, 0.5, 1.0):
        np.testing.assert_allclose(rotation_log(quat_to_matrix(quat_slerp(q0, q1, t))), axis * 2.4 * t, atol=1e-10)


def test_resample_30_to_50_hz_linear_and_slerp():
    t_src = np.arange(31) / 30.0  # 1 s
    pos = np.zeros((31, 2, 3))
    pos[:, 0, 0] = 2.0 * t_src  # 2 m/s along x
    angle = 1.5 * t_src  # 1.5 rad/s about z
    quat = np.zeros((31, 2, 4))
    quat[:, :, 2], quat[:, :, 3] = np.sin(angle / 2)[:, None], np.cos(angle / 2)[:, None]
    new_pos, new_quat = resample(t_src, pos, quat, 50.0)
    t = np.arange(51) / 50.0
    assert new_pos.shape == (51, 2, 3) and new_quat.shape == (51, 2, 4)
    np.testing.assert_allclose(new_pos[:, 0, 0], 2.0 * t, atol=1e-12)
    np.testing.assert_allclose(2 * np.arctan2(new_quat[:, 1, 2], new_quat[:, 1, 3]), 1.5 * t, atol=1e-12)


# ------------------------------------------------------------------ the paper's vectors, analytic


def test_heading_rotation_leaves_p_h_unchanged():
    still = rigid_motion(20, 50.0, lambda t: 0.0, lambda t: np.zeros(3))
    turned = rigid_motion(20, 50.0, lambda t: 2.1, lambda t: np.array([3.0, -1.0, 0.0]))
    a, b = make_clip(still), make_clip(turned)
    np.testing.assert_allclose(a.p_h, b.p_h, atol=1e-12)
    np.testing.assert_allclose(b.heading, 2.1, atol=1e-12)
    assert a.p_h.shape == (20, 23)
    np.testing.assert_allclose(a.p_h[:, 0], 0.95)  # root height
    np.testing.assert_allclose(a.p_h[:, 1:5], np.tile([0, 0, 0, 1.0], (20, 1)), atol=1e-12)
    # left hand relative to the root in the heading frame: straight from the stick figure
    np.testing.assert_allclose(a.p_h[0, 5:8], POSE[CANONICAL.index("left_hand")] - POSE[0], atol=1e-12)


def test_constant_velocity_root():
    v = np.array([0.8, -0.6, 0.0])
    clip = make_clip(rigid_motion(60, 50.0, lambda t: 0.7, lambda t: v * t))
    np.testing.assert_allclose(clip.root_vel, np.tile(v, (60, 1)), atol=1e-9)
    np.testing.assert_allclose(clip.keypoint_vel, np.tile(v, (60, 6, 1)), atol=1e-9)
    np.testing.assert_allclose(clip.root_angvel, 0.0, atol=1e-9)
    # in x_h the velocity is expressed in the current heading frame
    x = human_feature(clip.frame_table(), clip.heading, 10, np.array([1, 2, 10, 30]) * 50 / 30)
    assert x.shape == (188,)
    np.testing.assert_allclose(x[23:26], yaw_matrix(np.array(-0.7)) @ v, atol=1e-6)


def test_ninety_degree_turn_angular_velocity():
    rate = 50.0
    clip = make_clip(rigid_motion(51, rate, lambda t: np.pi / 2 * t, lambda t: np.zeros(3)))  # 90 deg in 1 s
    np.testing.assert_allclose(clip.root_angvel[:, 2], np.pi / 2, atol=1e-6)
    np.testing.assert_allclose(clip.root_angvel[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(clip.heading[-1], np.pi / 2, atol=1e-9)


def test_future_offsets_interpolate_and_hold_last_frame():
    rate = 50.0
    # root height ramps linearly, so p_h[0] at a fractional frame is exact under linear interpolation
    clip = make_clip(rigid_motion(80, rate, lambda t: 0.0, lambda t: np.array([0.0, 0.0, 0.1 * t])))
    offsets = np.array([1, 2, 10, 30]) * rate / 30
    x = human_feature(clip.frame_table(), clip.heading, 5, offsets).reshape(4, 47)
    np.testing.assert_allclose(x[:, 0], 0.95 + 0.1 * (5 + offsets) / rate, atol=1e-6)
    x_end = human_feature(clip.frame_table(), clip.heading, 78, offsets).reshape(4, 47)
    np.testing.assert_allclose(x_end[1:, 0], 0.95 + 0.1 * 79 / rate, atol=1e-6)  # held at the last frame


def test_root_smoothing_removes_sway_but_keeps_the_path():
    rate, T = 50.0, 400
    # walking along +x at 1 m/s while the pelvis sways 5 cm sideways and yaws 0.15 rad at 1 Hz (one stride)
    clip = make_clip(rigid_motion(T, rate, lambda t: 0.15 * np.sin(2 * np.pi * t),
                                  lambda t: np.array([1.0 * t, 0.05 * np.sin(2 * np.pi * t), 0.0])))
    raw, smooth = clip.trajectory(0.0), clip.trajectory(0.4)
    mid = slice(70, T - 70)  # away from the held edges (the kernel reaches 3 sigma = 60 frames)
    assert np.abs(raw[mid, 4]).max() > 0.14 and np.abs(smooth[mid, 4]).max() < 0.01  # gain exp(-2 pi^2 f^2 sigma^2) = 0.042 at 1 Hz
    assert np.abs(smooth[mid, 1]).max() < 0.005
    np.testing.assert_allclose(smooth[mid, 2], 1.0, atol=2e-3)  # the walking speed survives
    np.testing.assert_allclose(smooth[mid, 0], raw[mid, 0], atol=1e-6)  # a linear path is unchanged


def test_root_reference_is_scaled_and_relative_to_the_episode_start():
    v, psi0 = np.array([1.2, 0.0, 0.0]), 0.9
    R = yaw_matrix(np.array(psi0))
    clip = make_clip(rigid_motion(100, 50.0, lambda t: psi0, lambda t: R @ v * t + np.array([5.0, 2.0, 0])))
    # legs (thigh 0.42 and shin 0.41 tall, knee 2 cm forward) + ankle 0.07 + pelvis 0.05 above the hip joints
    assert clip.standing_hip_height == pytest.approx(np.hypot(0.42, 0.02) + np.hypot(0.41, 0.02) + 0.07 + 0.05, abs=1e-9)
    scale = 0.42 / clip.standing_hip_height
    ref = reference_root(clip.trajectory(), 60, 20, scale)
    # the human walks straight ahead: 40 frames = 0.8 s at 1.2 m/s, scaled, along +x; heading unchanged
    np.testing.assert_allclose(ref, [scale * 1.2 * 0.8, 0.0, scale * 1.2, 0.0, 0.0], atol=1e-5)


# ------------------------------------------------------------------ skeletons


REAL = {
    "lafan1": "lafan1/walk4_subject1.bvh",
    "bandai-namco": "bandai-namco/Bandai-Namco-Research-Motiondataset-1/dataset-1_walk_normal_002.bvh",
    "cmu-motionbuilder": "cmu/motionbuilder-friendly/05_20-mb.bvh",
    "cmu-3dsmax": "cmu/3dsmax-friendly/131_01.bvh",
    "cmu-daz": "cmu/daz-friendly/05_20-daz.bvh",
}


def _need_data():
    if not DATA.is_dir():
        pytest.skip(f"shared data folder missing: {DATA}")


@pytest.mark.parametrize("skeleton", sorted(REAL))
def test_skeleton_detected_and_human_sized(skeleton, tmp_path):
    _need_data()
    clip = load_clip(DATA / REAL[skeleton])
    assert clip.skeleton == skeleton
    assert 0.85 < clip.standing_hip_height < 1.1  # metres, whatever the file's unit
    feet = clip.canonical[:, [CANONICAL.index("left_foot"), CANONICAL.index("right_foot")], 2]
    assert -0.05 < np.percentile(feet, 5) < 0.15  # Z-up, ground near z = 0
    assert np.all(clip.p_h[:, 4] > 0.7)  # upright: heading-free orientation close to identity


def test_every_shared_clip_loads_finite(tmp_path):
    _need_data()
    files = find_clips(DATA)
    assert len(files) == 56
    clips = load_clips(files, cache_dir=tmp_path)
    for c in clips:
        assert c.p_h.shape == (c.num_frames, 23) and c.frame_table().shape == (c.num_frames, 47), c.source
        assert np.isfinite(c.frame_table()).all() and np.isfinite(c.trajectory()).all(), c.source
        np.testing.assert_allclose(np.linalg.norm(c.p_h[:, 1:5], axis=1), 1.0, atol=1e-9)
    # the cache gives the same arrays back
    again = load_clips(files[:3], cache_dir=tmp_path)
    for a, b in zip(again, clips[:3]):
        np.testing.assert_array_equal(a.frame_table(), b.frame_table())


def test_cmu_reference_frame_dropped():
    _need_data()
    clip = load_clip(DATA / REAL["cmu-motionbuilder"])
    assert clip.num_frames == int(np.floor((1096 - 2) / 120 * 50 + 1e-9)) + 1  # 1095 frames of motion at 120 fps


TINY = """HIERARCHY
ROOT pelvis
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT thigh_l
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 90 0 0 0 0 0 0 0
0 90 0 0 0 0 0 0 0
"""


def test_unknown_skeleton_lists_missing_joints():
    m = parse_bvh(TINY, source="tiny.bvh")
    with pytest.raises(SkeletonError) as e:
        detect(m)
    msg = str(e.value)
    assert "tiny.bvh" in msg and "unknown skeleton" in msg and "--skeleton-map" in msg
    assert "left_elbow" in msg and "right_foot" in msg


def test_json_skeleton_map(tmp_path):
    joints = dict(BUILTIN_MAPS["lafan1"].joints)
    good = tmp_path / "rig.json"
    good.write_text(json.dumps({"name": "rig", "scale": 0.02, "up": "y", "joints": joints}))
    smap = load_map(good)
    assert smap.name == "rig" and smap.scale == 0.02 and smap.joints == joints
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"joints": {k: v for k, v in joints.items() if k != "head"}}))
    with pytest.raises(SkeletonError, match=r"bad.json.*missing \['head'\]"):
        load_map(bad)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(SkeletonError, match="broken.json: cannot read"):
        load_map(tmp_path / "broken.json")


def test_find_clips_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such motion"):
        find_clips(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="no .bvh files"):
        find_clips(tmp_path)
    (tmp_path / "list.txt").write_text("# my set\nmissing.bvh\n")
    with pytest.raises(FileNotFoundError, match=r"list.txt:2: listed clip missing.bvh"):
        find_clips(tmp_path / "list.txt")


# ------------------------------------------------------------------ the device library


def _library(n_envs=48, seed=0):
    rng = np.random.default_rng(1)
    clips = []
    for k, (T, w, v) in enumerate([(120, 0.5, 1.0), (75, -1.0, 0.3), (200, 0.0, 2.0)]):
        psi0 = rng.uniform(-3, 3)
        base = rigid_motion(T, 50.0, lambda t, w=w, p=psi0: p + w * t,
                            lambda t, v=v, w=w, p=psi0: np.array([v * np.cos(p + w * t) * t, v * np.sin(p + w * t) * t, 0.02 * np.sin(7 * t)]))
        base += 0.01 * np.sin(np.arange(T)[:, None, None] * 0.3 + np.arange(15)[None, :, None])  # joints move too
        clips.append(make_clip(base, name=f"c{k}"))
    lib = MotionLibrary(clips, "cpu", MotionConfig())
    lib.bind(n_envs, seed=seed)
    return lib


def test_library_kernels_match_numpy_reference():
    lib = _library()
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        x_h = lib.features().clone()
        root_ref, p_h = (t.clone() for t in lib.reference(1))
        clip, frame, anchor = lib.clip_t.numpy(), lib.frame_t.numpy(), lib.anchor_t.numpy()
        for i in range(lib.num_envs):
            c = lib.clips[clip[i]]
            table, traj = c.frame_table(), c.trajectory(lib.cfg.root_smoothing_s)
            np.testing.assert_allclose(x_h[i].numpy(), human_feature(table, traj[:, 4], frame[i], lib.offsets_frames), atol=3e-5)
            nxt = min(frame[i] + 1, c.num_frames - 1)
            np.testing.assert_allclose(root_ref[i].numpy(), reference_root(traj, nxt, anchor[i], lib.clip_scale_np[clip[i]]), atol=3e-5)
            np.testing.assert_allclose(p_h[i].numpy(), table[nxt, :23], atol=1e-6)
        lib.advance(torch.rand(lib.num_envs, generator=gen) < 0.1)


def test_library_sampling_and_episode_end():
    lib = _library(n_envs=3000, seed=4)
    clip, start = lib.clip_t.numpy(), lib.anchor_t.numpy()
    counts = np.bincount(clip, minlength=3)
    assert counts.min() > 850  # uniform over clips (1000 expected each)
    lengths = lib.clip_len_np[clip]
    assert np.all(start <= np.maximum(lengths - 1 - 50, 0))  # never in the last second
    assert np.all(start >= 0) and start[clip == 2].max() > 120  # spread over the allowed range
    # the rule, drawn from the same seed: a clip uniformly, then a start uniformly over its allowed starts
    g = torch.Generator().manual_seed(4)
    clip_ref = torch.randint(0, 3, (3000,), generator=g).numpy()
    high = np.maximum(lib.clip_len_np[clip_ref] - 1 - 50, 0)
    u = torch.rand(3000, generator=g).numpy()
    np.testing.assert_array_equal(clip, clip_ref)
    np.testing.assert_array_equal(start, np.minimum(np.floor(u * (high + 1).astype(np.float32)).astype(int), high))
    steps = lib.episode_steps().numpy()
    np.testing.assert_array_equal(steps, lengths - 1 - start)
    assert steps.min() >= 24  # the 75-frame clip leaves at least its last 50 frames (or all of a short clip)
    # advancing moves every env one frame; done envs are resampled and start fresh
    before = lib.frame_t.clone()
    dones = torch.zeros(3000, dtype=torch.bool)
    dones[:10] = True
    lib.advance(dones)
    np.testing.assert_array_equal(lib.frame_t[10:].numpy(), before[10:].numpy() + 1)
    np.testing.assert_array_equal(lib.frame_t[:10].numpy(), lib.anchor_t[:10].numpy())


def test_library_state_round_trip():
    a = _library(seed=7)
    a.advance(torch.arange(48) % 5 == 0)
    state = a.state_dict()
    b = _library(seed=99)
    b.load_state_dict(state)
    for _ in range(3):
        d = torch.arange(48) % 3 == 0
        a.advance(d)
        b.advance(d)
    assert torch.equal(a.clip_t, b.clip_t) and torch.equal(a.frame_t, b.frame_t)
    torch.testing.assert_close(a.features(), b.features())


# ------------------------------------------------------------------ the data CLI


def test_cli_inspect_and_preview(tmp_path):
    from click.testing import CliRunner
    from PIL import Image

    from crossloco.cli.main import cli

    synth = Path(__file__).resolve().parents[1] / "data" / "synthetic"
    r = CliRunner().invoke(cli, ["data", "inspect", str(synth)])
    assert r.exit_code == 0, r.output
    assert "walk.bvh" in r.output and "crossloco-synthetic" in r.output and "8 usable clips" in r.output
    broken = tmp_path / "broken.bvh"
    broken.write_text(TINY.replace("0 90 0 0 0 0 0 0 0\n0 90", "0 90 0 0 0 0 0 0 0\n0 x"))
    r = CliRunner().invoke(cli, ["data", "inspect", str(broken), str(synth / "walk.bvh")])
    assert r.exit_code == 1 and "broken.bvh" in r.output and "1 unusable" in r.output
    out = tmp_path / "walk.gif"
    r = CliRunner().invoke(cli, ["data", "preview", str(synth / "walk.bvh"), "--out", str(out), "--seconds", "1", "--fps", "10"])
    assert r.exit_code == 0, r.output
    with Image.open(out) as im:
        assert im.n_frames in (10, 11)  # 1 s at 10 fps (end frame included or not)
    r = CliRunner().invoke(cli, ["data", "preview", str(synth / "walk.bvh"), "--start", "99"])
    assert r.exit_code != 0 and "outside the clip" in r.output
