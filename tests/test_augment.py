"""Mirror images and speed-scaled copies of human clips (crossloco/motion/augment.py), against the reflection and
the time scaling applied by hand to the original clip's vectors, and their place in the training split."""

from pathlib import Path

import numpy as np
import pytest

from crossloco.config import ConfigError, MotionConfig, make_config
from crossloco.core.rotations import wrap_angle
from crossloco.motion.augment import augment, mirrored, time_scaled
from crossloco.motion.human import load_clip
from crossloco.sim.motion_library import MotionLibrary

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic"


@pytest.fixture(scope="module")
def turn():
    return load_clip(SYNTHETIC / "turn_left.bvh")


def test_the_mirror_image_reflects_every_vector_and_swaps_left_and_right(turn):
    m = mirrored(turn)
    assert m.name == "turn_left~mirror" and m.num_frames == turn.num_frames
    p, q = turn.p_h, m.p_h
    np.testing.assert_allclose(q[:, 0], p[:, 0], atol=1e-6)  # root height
    # the root's tilt (heading removed, xyzw): the reflection of a rotation is (-x, y, -z, w)
    np.testing.assert_allclose(q[:, 1:5], p[:, 1:5] * [-1, 1, -1, 1], atol=1e-5)
    # keypoints (hands, elbows, feet; left then right): the mirror's left one is the original's right one, y negated
    kp, kq = p[:, 5:].reshape(-1, 3, 2, 3), q[:, 5:].reshape(-1, 3, 2, 3)
    np.testing.assert_allclose(kq, kp[:, :, ::-1] * [1, -1, 1], atol=1e-5)
    np.testing.assert_allclose(wrap_angle(m.heading + turn.heading), 0, atol=1e-5)
    a, b = turn.trajectory(0.4), m.trajectory(0.4)
    np.testing.assert_allclose(b, a * [1, -1, 1, -1, -1], atol=1e-4)  # x, y, vx, vy, heading
    assert np.ptp(a[:, 4]) > 1.0  # the clip does turn: the check above is not of a straight line
    twice = mirrored(m)
    np.testing.assert_allclose(twice.canonical, turn.canonical, atol=1e-12)
    np.testing.assert_allclose(twice.rotations, turn.rotations, atol=1e-12)


def test_a_speed_scaled_copy_is_the_clip_on_a_faster_clock(turn):
    fast = time_scaled(turn, 2.0)
    assert fast.name == "turn_left~x2" and fast.rate_hz == turn.rate_hz
    assert fast.duration == pytest.approx(turn.duration / 2, abs=1 / turn.rate_hz)
    # at speed 2, frame k of the copy is frame 2k of the clip: no interpolation
    np.testing.assert_allclose(fast.canonical, turn.canonical[::2][: fast.num_frames], atol=1e-9)
    a, b = np.linalg.norm(turn.root_vel[:, :2], axis=1), np.linalg.norm(fast.root_vel[:, :2], axis=1)
    assert np.median(b) == pytest.approx(2 * np.median(a[::2][: len(b)]), rel=0.02)
    assert np.abs(fast.root_angvel[:, 2]).max() == pytest.approx(2 * np.abs(turn.root_angvel[:, 2]).max(), rel=0.05)
    slow = time_scaled(turn, 0.5)
    assert slow.duration == pytest.approx(turn.duration * 2, abs=1 / turn.rate_hz)
    np.testing.assert_allclose(slow.canonical[::2], turn.canonical[: len(slow.canonical[::2])], atol=1e-9)
    with pytest.raises(ValueError, match="positive"):
        time_scaled(turn, 0.0)


def test_augment_lists_the_clips_then_their_mirrors_then_each_speed(turn):
    names = [c.name for c in augment([turn], mirror=True, speeds=(1.0, 1.5))]
    assert names == ["turn_left", "turn_left~mirror", "turn_left~x1.5", "turn_left~mirror~x1.5"]
    assert [c.name for c in augment([turn])] == ["turn_left"]


def test_copies_are_made_of_training_clips_only():
    cfg = MotionConfig(mirror=True, speed_scales=(1.25,))
    train = MotionLibrary.from_path(SYNTHETIC, cfg=cfg, part="train")
    every = MotionLibrary.from_path(SYNTHETIC, cfg=cfg, part="all")
    held = every.held_out_names
    assert held and set(every.names) == {p.stem for p in SYNTHETIC.glob("*.bvh")}  # evaluation: the clips as recorded
    originals = [n for n in every.names if n not in held]
    assert sorted(train.names) == sorted(originals + [n + "~mirror" for n in originals]
                                         + [n + s for n in originals for s in ("~x1.25", "~mirror~x1.25")])
    assert not any(n.split("~")[0] in held for n in train.names)


def test_a_speed_scale_must_be_positive():
    with pytest.raises(ConfigError, match="speed_scales"):
        make_config("crossloco", motion__speed_scales=(1.25, -1.0))
