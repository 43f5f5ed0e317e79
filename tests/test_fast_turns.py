"""Episode starts weighted towards fast turns (MotionConfig.fast_turn_boost, crossloco/sim/motion_library.py): the
weights against a frame-by-frame NumPy count, and the library's draws against those weights."""

from pathlib import Path

import numpy as np
import pytest

from crossloco.config import MotionConfig
from crossloco.motion.human import load_clip
from crossloco.sim.motion_library import MotionLibrary, start_weights

SYNTHETIC = Path(__file__).resolve().parents[1] / "data" / "synthetic"


@pytest.fixture(scope="module")
def clips():
    return [load_clip(SYNTHETIC / f"{name}.bvh") for name in ("turn_left", "walk", "turn_right")]


def _reference(clips, boost, dps, window_s, min_remaining_s=1.0, rate=50.0):
    """The weights by their definition, one frame at a time."""
    out = []
    for c in clips:
        yaw = np.abs(np.degrees(c.root_angvel[:, 2]))
        last = c.num_frames - 1 - int(round(min_remaining_s * rate))
        w = np.zeros(c.num_frames)
        for f in range(last + 1):
            soon = (yaw[f:f + int(round(window_s * rate)) + 1] > dps).any()
            w[f] = (1 + boost * soon) / (last + 1)
        out.append(w)
    w = np.concatenate(out)
    return w / w.sum()


def test_the_weights_favour_the_starts_before_a_fast_turn(clips):
    cfg = MotionConfig(fast_turn_boost=3.0, fast_turn_dps=80.0, fast_turn_window_s=1.0)
    w = start_weights(clips, cfg)
    np.testing.assert_allclose(w, _reference(clips, 3.0, 80.0, 1.0), rtol=1e-12)
    shares = np.add.reduceat(w, np.cumsum([0] + [c.num_frames for c in clips[:-1]]))
    assert shares[1] < 1 / 3 < min(shares[0], shares[2])  # the straight walk loses to the turns
    plain = start_weights(clips, MotionConfig(fast_turn_dps=80.0))  # boost 0
    np.testing.assert_allclose(np.add.reduceat(plain, np.cumsum([0] + [c.num_frames for c in clips[:-1]])), 1 / 3)


def test_the_library_draws_its_starts_by_those_weights(clips):
    cfg = MotionConfig(fast_turn_boost=3.0, fast_turn_dps=80.0, fast_turn_window_s=1.0)
    lib = MotionLibrary(clips, "cpu", cfg)
    n = 40000
    lib.bind(n, seed=1)
    offsets = np.cumsum([0] + [c.num_frames for c in clips[:-1]])
    frames = offsets[lib.clip_t.numpy()] + lib.anchor_t.numpy()
    w = start_weights(clips, cfg)
    assert (w[frames] > 0).all()  # never a start that leaves less than min_remaining_s
    fast = w > w[w > 0].min() * 1.5  # the boosted starts
    p = w[fast].sum()
    assert np.mean(fast[frames]) == pytest.approx(p, abs=4 * np.sqrt(p * (1 - p) / n))
    for k, c in enumerate(clips):
        q = w[offsets[k]:offsets[k] + c.num_frames].sum()
        assert np.mean(lib.clip_t.numpy() == k) == pytest.approx(q, abs=4 * np.sqrt(q * (1 - q) / n))
