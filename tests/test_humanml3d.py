"""HumanML3D joint-position files (crossloco.motion.humanml3d) and their place in the motion library.

The HumanML3D file is made from the shipped synthetic ``walk.bvh`` (:func:`humanml3d_from_bvh`), so the
loaded clip is the same motion as the BVH clip loaded by :func:`crossloco.motion.human.load_clip`; the only
differences are the 30 -> 20 -> 50 fps linear resampling (the BVH goes 30 -> 50 directly) and a clip
shorter by at most one 50 Hz frame. The joints the canonical skeleton uses are the same points on
both (pelvis = Hips, spine3 = Chest, hips = UpLeg, ankles = Foot, wrists = Hand, ...), so the
tolerances below only have to cover the resampling: a linear interpolation at 20 fps (50 ms steps) of
a hand moving on a ~2 m/s arc is off by about 1 cm mid-step (measured: 1.4 cm at most for walk) and
its finite-difference velocity is piecewise constant over 50 ms (per-frame differences up to ~0.35 m/s,
RMS 0.06 m/s measured).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from crossloco.config import MotionConfig
from crossloco.motion.clips import find_clips
from crossloco.motion.human import load_clip
from crossloco.motion.humanml3d import (CANONICAL_FROM_SMPL22, CANONICAL_INDEX, SMPL22, SMPL22_PARENTS,
                                        humanml3d_from_bvh, load_humanml3d, write_humanml3d)
from crossloco.motion.skeleton import CANONICAL
from crossloco.sim.motion_library import MotionLibrary

from .conftest import REPO

WALK = REPO / "data" / "synthetic" / "walk.bvh"


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    d = tmp_path_factory.mktemp("hml")
    joints = humanml3d_from_bvh(WALK)
    path = write_humanml3d(joints, d / "walk_hml.npy")
    return joints, path, load_humanml3d(path), load_clip(WALK)


def test_skeleton_tables():
    # HumanML3D's t2m_kinematic_chain: [0,2,5,8,11], [0,1,4,7,10], [0,3,6,9,12,15], [9,14,17,19,21], [9,13,16,18,20]
    chains = [[0, 2, 5, 8, 11], [0, 1, 4, 7, 10], [0, 3, 6, 9, 12, 15], [9, 14, 17, 19, 21], [9, 13, 16, 18, 20]]
    expect = {b: a for c in chains for a, b in zip(c[:-1], c[1:])}
    assert len(SMPL22) == 22 and SMPL22_PARENTS[0] == -1
    assert {j: int(SMPL22_PARENTS[j]) for j in range(1, 22)} == expect
    assert set(CANONICAL_FROM_SMPL22) == set(CANONICAL)
    assert [SMPL22[i] for i in CANONICAL_INDEX] == [CANONICAL_FROM_SMPL22[c] for c in CANONICAL]
    assert SMPL22[CANONICAL_INDEX[CANONICAL.index("left_hand")]] == "left_wrist"
    assert SMPL22[CANONICAL_INDEX[CANONICAL.index("right_foot")]] == "right_ankle"


def test_generated_file_is_humanml3d_shaped(walk):
    joints, path, _, bvh = walk
    saved = np.load(path)
    assert saved.dtype == np.float32 and saved.shape == joints.shape and saved.shape[1:] == (22, 3)
    assert abs(len(saved) / 20.0 - bvh.duration) < 0.1  # 20 fps
    # Y-up metres: the pelvis about 1 m up, the ankles near the floor, left (+X) hip at larger x at frame 0
    assert 0.8 < np.median(saved[:, 0, 1]) < 1.1
    assert np.percentile(saved[:, [7, 8], 1].min(1), 5) < 0.15
    assert saved[0, 1, 0] > saved[0, 2, 0]


def test_walk_matches_the_bvh_clip(walk):
    _, _, h, b = walk
    assert h.skeleton == "humanml3d" and h.rate_hz == 50.0 and h.source_fps == 20.0
    assert h.names == list(SMPL22) and h.positions.shape == (h.num_frames, 22, 3)
    assert np.allclose(h.rotations[..., 3], 1.0)
    assert abs(h.num_frames - b.num_frames) <= 1
    T = min(h.num_frames, b.num_frames)

    # p_h: root height and keypoints (metres) within 3 cm (resampling error ~1.4 cm), the heading-free
    # root orientation within 0.01 (the same pelvis / hip / chest points define it)
    d = np.abs(h.p_h[:T] - b.p_h[:T])
    assert d[:, 0].max() < 0.02
    assert d[:, 1:5].max() < 0.01
    assert d[:, 5:].max() < 0.03

    # frame table: p_h identical as above; velocity columns RMS within 0.15 m/s (rad/s), see module doc
    ft_h, ft_b = h.frame_table()[:T], b.frame_table()[:T]
    assert np.allclose(ft_h[:, :23], h.p_h[:T], atol=1e-5)
    rms = np.sqrt(np.mean((ft_h[:, 23:] - ft_b[:, 23:]) ** 2, axis=0))
    assert rms.max() < 0.15, rms

    # root trajectory (smoothed like the library's): path within 3 cm, mean speed within 5%,
    # heading within 2 degrees
    th, tb = h.trajectory(0.4)[:T], b.trajectory(0.4)[:T]
    assert np.abs(th[:, :2] - tb[:, :2]).max() < 0.03
    sh, sb = np.linalg.norm(th[:, 2:4], axis=1).mean(), np.linalg.norm(tb[:, 2:4], axis=1).mean()
    assert sb > 0.5 and abs(sh - sb) / sb < 0.05
    assert np.degrees(np.abs(th[:, 4] - tb[:, 4]).max()) < 2.0

    assert abs(h.standing_hip_height - b.standing_hip_height) < 0.05


def test_other_shapes_load_the_same(walk, tmp_path):
    joints, _, h, _ = walk
    for name, arr in [("batch.npy", joints[None]), ("flat.npy", joints.reshape(len(joints), 66)),
                      ("f64.npy", joints.astype(np.float64))]:
        np.save(tmp_path / name, arr.astype(np.float32))
        other = load_humanml3d(tmp_path / name)
        assert other.num_frames == h.num_frames
        assert np.allclose(other.positions, h.positions, atol=1e-6)
        assert np.allclose(other.p_h, h.p_h, atol=1e-5)
    # an array already Z-up loads with up="z"
    np.save(tmp_path / "zup.npy", (joints @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]).T).astype(np.float32))
    assert np.allclose(load_humanml3d(tmp_path / "zup.npy", up="z").positions, h.positions, atol=1e-5)


def test_write_a_loaded_clip_round_trips(walk, tmp_path):
    joints, _, h, _ = walk
    back = np.load(write_humanml3d(h, tmp_path / "back.npy"))
    n = min(len(back), len(joints))
    assert abs(len(back) - len(joints)) <= 1
    assert np.abs(back[:n] - joints[:n]).max() < 0.03  # 20 -> 50 -> 20 fps linear resampling
    with pytest.raises(ValueError, match="SMPL22 skeleton"):
        write_humanml3d(load_clip(WALK), tmp_path / "no.npy")


@pytest.mark.parametrize("shape", [(40, 21, 3), (40, 263), (22, 3), (2, 40, 22, 3), (40, 22, 4)])
def test_wrong_shape_names_file_and_shape(tmp_path, shape):
    f = tmp_path / "bad_shape.npy"
    np.save(f, np.zeros(shape, np.float32))
    with pytest.raises(ValueError, match=r"bad_shape\.npy: expected .*got shape " + re_shape(shape)):
        load_humanml3d(f)


def re_shape(shape) -> str:
    return r"\(" + r", ".join(str(s) for s in shape) + (r",\)" if len(shape) == 1 else r"\)")


def test_feature_vectors_and_pickles_explain_themselves(tmp_path):
    np.save(tmp_path / "vecs.npy", np.zeros((40, 263), np.float32))
    with pytest.raises(ValueError, match="recover_from_ric"):
        load_humanml3d(tmp_path / "vecs.npy")
    with open(tmp_path / "results.npy", "wb") as f:
        np.save(f, np.array({"motion": np.zeros((1, 22, 3, 40))}, dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=r"results\.npy: holds a pickled object"):
        load_humanml3d(tmp_path / "results.npy")
    (tmp_path / "junk.npy").write_bytes(pickle.dumps([1, 2]))
    with pytest.raises(ValueError, match=r"junk\.npy"):
        load_humanml3d(tmp_path / "junk.npy")
    np.save(tmp_path / "one.npy", np.zeros((1, 22, 3), np.float32))
    with pytest.raises(ValueError, match=r"one\.npy: a clip needs at least 2 frames"):
        load_humanml3d(tmp_path / "one.npy")


def test_nan_names_file_and_first_bad_frame(walk, tmp_path):
    joints = walk[0].copy()
    joints[37, 20, 1] = np.nan
    joints[90, 3, 0] = np.inf
    np.save(tmp_path / "nan_clip.npy", joints)
    with pytest.raises(ValueError, match=r"nan_clip\.npy: non-finite .* from frame 37 .*2 of"):
        load_humanml3d(tmp_path / "nan_clip.npy")
    with pytest.raises(ValueError, match=r"out\.npy: non-finite"):
        write_humanml3d(joints, tmp_path / "out.npy")
    assert not (tmp_path / "out.npy").exists()


def test_library_loads_npy_and_bvh_together(walk, tmp_path):
    joints, _, h, b = walk
    folder = tmp_path / "set"
    (folder / "gen").mkdir(parents=True)
    write_humanml3d(joints, folder / "gen" / "walk_hml.npy")
    (folder / "run.bvh").write_bytes((REPO / "data" / "synthetic" / "run.bvh").read_bytes())
    assert [f.relative_to(folder).as_posix() for f in find_clips(folder)] == ["gen/walk_hml.npy", "run.bvh"]
    (folder / "list.txt").write_text("# mixed\ngen/walk_hml.npy\nrun.bvh\n")
    assert [f.name for f in find_clips(folder / "list.txt")] == ["walk_hml.npy", "run.bvh"]

    lib = MotionLibrary.from_path(folder, "cpu", MotionConfig(cache_dir=str(tmp_path / "cache")))
    assert lib.names == ["gen/walk_hml", "run"]  # named by the path under the motion root
    kinds = {c.name: c.skeleton for c in lib.clips}
    assert kinds == {"run": "crossloco-synthetic", "gen/walk_hml": "humanml3d"}
    assert lib.clip_len_np[0] == h.num_frames
    assert np.allclose(lib.table.numpy()[:h.num_frames], h.frame_table(), atol=1e-6)
    # the root scale uses the standing hip height, which matches the BVH clip's
    assert abs(lib.clip_scale_np[0] - 0.42 / b.standing_hip_height) < 0.03
    lib.bind(8, seed=0)
    x_h = lib.features()
    assert x_h.shape == (8, lib.x_h_dim) and bool(x_h.isfinite().all())
