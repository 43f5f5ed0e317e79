"""crossloco.motion.synth (with synth_gait, synth_rig): the shipped synthetic clips parse, match the code byte for
byte, and are physically plausible, all checked from the FK positions of the BVH files (not the model's
internals)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crossloco.core.rotations import euler_to_matrix, euler_zyx_from_matrix
from crossloco.motion import synth
from crossloco.motion.bvh import load_bvh
from crossloco.motion.kinematics import forward_kinematics, to_z_up_metres
from crossloco.motion.synth_rig import JOINTS, rotation_from_directions

SHIPPED = Path(__file__).resolve().parent.parent / "data" / "synthetic"
NAMES = list(synth.CLIPS)
FEET = ["LeftFoot", "LeftToe", "RightFoot", "RightToe"]


@pytest.fixture(scope="module")
def clips():
    """name -> (motion, world positions Z-up metres (F, J, 3)) for the shipped files."""
    out = {}
    for n in NAMES:
        m = load_bvh(SHIPPED / f"{n}.bvh")
        pos, _ = forward_kinematics(m)
        out[n] = (m, to_z_up_metres(pos)[0])
    return out


def _heading(m, P):
    """Heading [deg] from the hip line, Z-up: left = (cos h, sin h), forward = (sin h, -cos h)."""
    lat = P[:, m.index("LeftUpLeg")] - P[:, m.index("RightUpLeg")]
    return np.degrees(np.unwrap(np.arctan2(lat[:, 1], lat[:, 0])))


def test_expected_clips_and_size():
    assert NAMES == ["walk", "run", "turn_left", "turn_right", "side_step", "sway", "crouch", "walk_back"]
    files = sorted(SHIPPED.glob("*.bvh"))
    assert {f.stem for f in files} == set(NAMES)
    assert sum(f.stat().st_size for f in files) < 2_000_000
    assert "synthetic" in (SHIPPED / "README.md").read_text() and "not motion capture" in (SHIPPED / "README.md").read_text()


def test_regenerated_files_are_byte_identical(tmp_path):
    paths = synth.write_all(tmp_path)
    assert [p.name for p in paths] == [f"{n}.bvh" for n in NAMES]
    for p in paths:
        assert p.read_bytes() == (SHIPPED / p.name).read_bytes(), f"{p.name} drifted: run `crossloco data synth`"
    assert (tmp_path / "README.md").read_bytes() == (SHIPPED / "README.md").read_bytes()
    assert synth.generate("walk") == synth.generate("walk")


@pytest.mark.parametrize("name", NAMES)
def test_format(name, clips):
    m, _ = clips[name]
    raw = (SHIPPED / f"{name}.bvh").read_bytes()
    assert b"\r" not in raw
    assert "Frame Time: 0.0333333\n" in raw.decode()
    assert m.names == JOINTS and len(m.names) == 21
    assert m.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert all(c == ("Zrotation", "Yrotation", "Xrotation") for c in m.channels[1:])
    assert abs(m.fps - 30) < 1e-3
    assert 6.0 - 1e-3 <= m.num_frames / m.fps <= 10.0 + 1e-3


def test_proportions(clips):
    m, _ = clips["walk"]
    off = dict(zip(m.names, np.linalg.norm(m.offsets, axis=1) / 100))
    assert off["LeftLeg"] == pytest.approx(0.45, abs=0.02) and off["LeftFoot"] == pytest.approx(0.43, abs=0.02)
    # the standing pose at the start of crouch: hip joints 0.90-0.95 m up, ankles ~0.07 m, head ~1.6 m
    m, P = clips["crouch"]
    assert 0.88 <= P[0, m.index("LeftUpLeg"), 2] <= 0.95
    assert P[0, m.index("LeftFoot"), 2] == pytest.approx(0.07, abs=0.01)
    assert 1.5 <= P[0, m.index("Head"), 2] <= 1.7


@pytest.mark.parametrize("name", NAMES)
def test_bone_lengths_constant_and_ground(name, clips):
    m, P = clips[name]
    for j, p in enumerate(m.parents):
        if p >= 0:
            length = np.linalg.norm(P[:, j] - P[:, p], axis=-1)
            assert np.ptp(length) < 1e-4, m.names[j]
            assert length.mean() == pytest.approx(np.linalg.norm(m.offsets[j]) / 100, abs=1e-4)
    assert P[..., 2].min() > -0.01, "a joint below the ground"


@pytest.mark.parametrize("name", NAMES)
def test_stance_feet_do_not_slide(name, clips):
    m, P = clips[name]
    for foot in FEET:
        p = P[:, m.index(foot)]
        low = p[:, 2] < p[:, 2].min() + 0.01
        assert p[:, 2].min() < 0.08, f"{foot} never near the ground"
        both = low[1:] & low[:-1]
        assert both.sum() > 0.25 * len(p), f"{foot} hardly ever on the ground"
        speed = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) * m.fps
        assert speed[both].max() < 0.1, f"{foot} slides at {speed[both].max():.3f} m/s"


def test_walk_speed(clips):
    m, P = clips["walk"]
    start = int(2 * m.fps)  # past the smooth start
    root = P[:, 0, :2]
    v = np.linalg.norm(root[-1] - root[start]) / ((len(root) - 1 - start) / m.fps)
    assert v == pytest.approx(synth.CLIPS["walk"].speed, rel=0.10)
    # straight ahead: starts facing +Z (Y-up file) = -Y after to_z_up_metres, hips moving forward
    assert abs(root[-1, 0] - root[0, 0]) < 0.1 and root[-1, 1] < -8.0


def test_run_is_fast_and_has_flight(clips):
    m, P = clips["run"]
    start = int(2 * m.fps)
    root = P[:, 0, :2]
    v = np.linalg.norm(root[-1] - root[start]) / ((len(root) - 1 - start) / m.fps)
    assert 2.5 <= v <= 3.0
    lows = [P[:, m.index(f), 2] < P[:, m.index(f), 2].min() + 0.01 for f in ("LeftToe", "RightToe")]
    flight = ~lows[0] & ~lows[1]
    assert flight[start:].mean() > 0.15, "no flight phase"


def test_walk_back_moves_backwards(clips):
    m, P = clips["walk_back"]
    h = _heading(m, P)
    root = P[:, 0, :2]
    assert abs(h[-30:].mean()) < 10
    assert root[-1, 1] - root[0, 1] > 4.0  # towards -Z (Y-up file), i.e. +Y here, while facing -Y


@pytest.mark.parametrize("name, turn", [("turn_left", 90.0), ("turn_right", -90.0)])
def test_turns(name, turn, clips):
    m, P = clips[name]
    h = _heading(m, P)
    n = int(m.fps)
    assert h[-n:].mean() - h[:n].mean() == pytest.approx(turn, abs=15)
    # the path itself turns too: the last second's displacement points along the new heading
    d = P[-1, 0, :2] - P[-n, 0, :2]
    direction = np.degrees(np.arctan2(d[0], -d[1]))  # 0 = -Y (the start's forward), + = to the left
    assert direction == pytest.approx(turn, abs=15)


def test_side_step_moves_laterally(clips):
    m, P = clips["side_step"]
    root = P[:, 0, :2]
    rel = root - root[0]
    lateral, forward = rel[:, 0], rel[:, 1]  # left = +X at the start (heading 0)
    assert lateral.max() > 0.6, "no leftward side steps"
    assert lateral[-1] < lateral.max() - 0.6, "never steps back to the right"
    assert np.abs(forward).max() < 0.1 * lateral.max()
    assert np.abs(_heading(m, P)).max() < 5
    # both feet actually step (they are not dragged)
    for f in ("LeftFoot", "RightFoot"):
        assert P[:, m.index(f), 2].max() > 0.1


def test_crouch_lowers_hips(clips):
    m, P = clips["crouch"]
    hip = P[:, m.index("LeftUpLeg"), 2]
    assert hip.min() < 0.7 * hip[0]
    assert (hip[np.argmin(hip):] > 0.95 * hip[0]).any(), "never stands back up"
    # feet stay put
    for f in ("LeftFoot", "RightFoot"):
        assert np.ptp(P[:, m.index(f)], axis=0).max() < 1e-3


def test_sway_moves_in_place(clips):
    m, P = clips["sway"]
    root = P[:, 0]
    assert np.ptp(root[:, 0]) > 0.1 and np.abs(root[:, :2]).max() < 0.2  # weight shifts, no travel
    h = _heading(m, P)
    assert np.ptp(h) > 15  # hip rotation
    hand = P[:, m.index("LeftHand"), 2]
    assert hand.max() > P[:, m.index("Head"), 2].max() - 0.05  # arms raised and waving
    assert np.ptp(hand[60:]) > 0.2


def test_euler_round_trip():
    rng = np.random.default_rng(0)
    ang = rng.uniform([-180, -89, -180], [180, 89, 180], size=(2000, 3))
    R = euler_to_matrix(ang, "ZYX")
    back = euler_zyx_from_matrix(R)
    np.testing.assert_allclose(back, ang, atol=1e-8)
    np.testing.assert_allclose(euler_to_matrix(back, "ZYX"), R, atol=1e-12)
    # gimbal lock: angles differ but the rotation is the same
    lock = np.array([[30.0, 90.0, 20.0], [-50.0, -90.0, 70.0]])
    R = euler_to_matrix(lock, "ZYX")
    np.testing.assert_allclose(euler_to_matrix(euler_zyx_from_matrix(R), "ZYX"), R, atol=1e-9)
    # random rotations (not from Euler angles) round-trip as matrices
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                  np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                  np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
    np.testing.assert_allclose(euler_to_matrix(euler_zyx_from_matrix(R), "ZYX"), R, atol=1e-12)


def test_rotation_from_directions_maps_rest_to_target():
    rng = np.random.default_rng(1)
    d, h = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    R = rotation_from_directions(d, h, np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R @ np.array([0.0, -1.0, 0.0]), d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-12)


def test_cli_synth(tmp_path):
    from click.testing import CliRunner

    from crossloco.cli.main import cli

    r = CliRunner().invoke(cli, ["data", "synth", "--out", str(tmp_path), "--clip", "walk", "--clip", "crouch"])
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 2 and "walk.bvh" in lines[0] and "240 frames" in lines[0] and "8.00 s" in lines[0]
    assert (tmp_path / "crouch.bvh").read_bytes() == (SHIPPED / "crouch.bvh").read_bytes()
    r = CliRunner().invoke(cli, ["data", "synth", "--out", str(tmp_path), "--clip", "moonwalk"])
    assert r.exit_code != 0 and "moonwalk" in r.output


SPIN_NAMES = list(synth.SPINS)


@pytest.fixture(scope="module")
def spins(tmp_path_factory):
    """name -> (motion, world positions Z-up metres) for the spin set as `crossloco data synth --set spins` writes it."""
    out = tmp_path_factory.mktemp("spins")
    paths = synth.write_all(out, clip_set="spins")
    assert [p.stem for p in paths] == SPIN_NAMES == ["spin_left", "spin_right", "zigzag", "pirouette"]
    clips = {}
    for p in paths:
        m = load_bvh(p)
        clips[p.stem] = (m, to_z_up_metres(forward_kinematics(m)[0])[0])
    return clips


@pytest.mark.parametrize("name", SPIN_NAMES)
def test_spins_turn_at_their_commanded_rates(name, spins):
    """The hip line's heading, from the FK of the written file, turns as commanded: the peak rate (smoothed over
    0.23 s, which averages out the stride's own pelvis yaw) within 5% of the commanded yaw rate's peak, above the
    200 deg/s where the falls came, and the net turn within 10 degrees of the segments' sum."""
    m, P = spins[name]
    spec = synth.SPINS[name]
    h = _heading(m, P)
    rate = np.convolve(np.gradient(h) * m.fps, np.ones(7) / 7, mode="same")
    commanded = np.degrees(np.abs(spec.velocity(np.arange(int(spec.duration * m.fps)) / m.fps)[2])).max()
    assert np.abs(rate).max() == pytest.approx(commanded, rel=0.05)
    assert commanded > 200.0
    assert h[-15:].mean() - h[:15].mean() == pytest.approx(spec.turn_deg, abs=10.0)



@pytest.mark.parametrize("name", SPIN_NAMES)
def test_spin_ankles_stay_on_their_footholds(name, spins):
    """A spin pivots on the stance foot: the ankle does not slide while it is down (the toes turn around it), both
    feet step, bones keep their lengths and nothing goes below the ground."""
    m, P = spins[name]
    for foot in ("LeftFoot", "RightFoot"):
        p = P[:, m.index(foot)]
        low = p[:, 2] < p[:, 2].min() + 0.01
        both = low[1:] & low[:-1]
        assert 0.3 < both.mean() < 0.8, f"{foot} down {both.mean():.0%} of the time"
        speed = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) * m.fps
        assert speed[both].max() < 0.1, f"{foot} slides at {speed[both].max():.3f} m/s"
        assert p[:, 2].max() > p[:, 2].min() + 0.04, f"{foot} never lifts"
    for j, parent in enumerate(m.parents):
        if parent >= 0:
            assert np.ptp(np.linalg.norm(P[:, j] - P[:, parent], axis=-1)) < 1e-4, m.names[j]
    assert P[..., 2].min() > -0.01


def test_clip_sets_are_kept_apart(tmp_path):
    with pytest.raises(KeyError, match="no clip set"):
        synth.write_all(tmp_path, clip_set="dances")
    with pytest.raises(KeyError, match="not in|in the shipped set"):
        synth.write_all(tmp_path, ["spin_left"])
    synth.write_all(tmp_path, ["pirouette"], clip_set="spins")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md", "pirouette.bvh"]
    readme = (tmp_path / "README.md").read_text()
    assert "crossloco data synth --set spins" in readme and "`spin_left.bvh`" in readme and "walk.bvh" not in readme


def test_cli_writes_the_spin_set_to_its_own_folder(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from crossloco.cli.main import cli

    r = CliRunner().invoke(cli, ["data", "synth", "--set", "spins", "--out", str(tmp_path / "spins"), "--clip", "zigzag"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "spins" / "zigzag.bvh").read_text() == synth.generate("zigzag") and "180 frames" in r.output
    r = CliRunner().invoke(cli, ["data", "synth", "--set", "spins", "--clip", "walk", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "unknown clip(s) walk in the spins set" in r.output
    monkeypatch.chdir(tmp_path)  # the default --out, data/synthetic, is the shipped set's folder
    r = CliRunner().invoke(cli, ["data", "synth", "--set", "spins"])
    assert r.exit_code == 2 and "its own folder" in r.output and not (tmp_path / "data").exists()
