"""Tests for crossloco.motion.bvh and crossloco.motion.kinematics: hand-written BVH strings with hand-computed FK, error
handling, and (when /work/shared/data is present) real LaFAN1 / Bandai Namco / CMU clips checked against an
independent per-frame reference. The real clips are only READ from the shared folder."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from crossloco.core.rotations import euler_to_matrix
from crossloco.motion.bvh import BVHError, Motion, load_bvh, parse_bvh
from crossloco.motion.kinematics import SCALE_CM, SCALE_CMU, forward_kinematics, to_z_up_metres

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
LAFAN = DATA / "lafan1" / "walk4_subject1.bvh"
BANDAI = DATA / "bandai-namco" / "Bandai-Namco-Research-Motiondataset-1" / "dataset-1_walk_normal_002.bvh"
CMU_MAX = DATA / "cmu" / "3dsmax-friendly" / "131_01.bvh"
CMU_DAZ = DATA / "cmu" / "daz-friendly" / "05_20-daz.bvh"


# ---------------------------------------------------------------------------------------------
# independent references: explicit matrices, no code shared with crossloco.motion.bvh / kinematics / rotations


def Rx(deg):
    a = np.deg2rad(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def Ry(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def Rz(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


AXIS = {"X": Rx, "Y": Ry, "Z": Rz}


# 3 joints + End Site; 6-channel root (ZYX), a ZXY joint, a ZYX joint. Tabs, double spaces,
# trailing spaces, "Frames:" followed by a tab: the quirks of the real files.
TINY = """HIERARCHY
ROOT Hips
{
\tOFFSET 5.0 5.0 5.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation 
\tJOINT Chest
\t{
\t\tOFFSET 0  10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Arm
\t\t{
\t\t\tOFFSET 4 0 0
\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 2 0 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames:\t2
Frame Time: 0.033333
1 2 3 0 0 0 0 0 0 0 0 0 
0 0 0 90 0 0 0 90 0 0 0 0 
"""
# line numbers (1-based) of the two frame lines in TINY
TINY_FRAME_LINES = (24, 25)


def _write(tmp_path, text, name="tiny.bvh", newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def test_tiny_frame_lines_are_where_we_think():
    lines = TINY.split("\n")
    assert lines[TINY_FRAME_LINES[0] - 1].startswith("1 2 3")
    assert lines[TINY_FRAME_LINES[1] - 1].startswith("0 0 0 90")


def test_tiny_structure(tmp_path):
    m = load_bvh(_write(tmp_path, TINY))
    assert isinstance(m, Motion)
    assert m.names == ["Hips", "Chest", "Arm"]
    assert m.parents.tolist() == [-1, 0, 1]
    np.testing.assert_array_equal(m.offsets, [[5, 5, 5], [0, 10, 0], [4, 0, 0]])
    assert m.offsets.dtype == np.float64
    assert m.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert m.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert m.frame_time == pytest.approx(0.033333)
    assert m.positions.shape == (2, 3, 3) and m.rotations.shape == (2, 3, 3, 3)
    assert m.source == tmp_path / "tiny.bvh"
    # root position channels replace the OFFSET; others keep their OFFSET
    np.testing.assert_array_equal(m.positions[0, 0], [1, 2, 3])
    np.testing.assert_array_equal(m.positions[1, 0], [0, 0, 0])
    np.testing.assert_array_equal(m.positions[:, 1], [[0, 10, 0]] * 2)
    np.testing.assert_allclose(m.end_sites[2], [[2, 0, 0]])


def test_tiny_fk_hand_computed(tmp_path):
    m = load_bvh(_write(tmp_path, TINY))
    wp, wr = forward_kinematics(m)
    assert wp.shape == (2, 3, 3) and wr.shape == (2, 3, 3, 3)
    # frame 0: identity rotations, root at (1, 2, 3)
    np.testing.assert_allclose(wp[0], [[1, 2, 3], [1, 12, 3], [5, 12, 3]], atol=1e-12)
    np.testing.assert_allclose(wr[0], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    # frame 1: root Rz(90) maps +x->+y, +y->-x; Chest Rx(90) maps +y->+z.
    # Chest = Rz90 (0,10,0) = (-10,0,0); Arm = Chest + Rz90 Rx90 (4,0,0) = (-10,0,0)+(0,4,0)
    np.testing.assert_allclose(wp[1], [[0, 0, 0], [-10, 0, 0], [-10, 4, 0]], atol=1e-12)
    chest_rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    np.testing.assert_allclose(wr[1, 1], chest_rot, atol=1e-12)
    np.testing.assert_allclose(wr[1, 2], chest_rot, atol=1e-12)


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_crlf_and_cr_parse_identically(tmp_path, newline):
    a = load_bvh(_write(tmp_path, TINY, "lf.bvh"))
    b = load_bvh(_write(tmp_path, TINY, "crlf.bvh", newline=newline))
    assert a.names == b.names and a.channels == b.channels and a.frame_time == b.frame_time
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.rotations, b.rotations)


def test_mixed_line_endings(tmp_path):
    lines = TINY.split("\n")
    mixed = "".join(ln + ("\r\n" if k % 2 else "\n") for k, ln in enumerate(lines[:-1]))
    p = tmp_path / "mixed.bvh"
    p.write_bytes(mixed.encode())
    a, b = load_bvh(_write(tmp_path, TINY, "lf.bvh")), load_bvh(p)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.positions, b.positions)


ORDER_BVH = """HIERARCHY
ROOT A
{{
  OFFSET 0 0 0
  CHANNELS 3 {c0} {c1} {c2}
}}
MOTION
Frames: 1
Frame Time: .0083333
{v0} {v1} {v2}
"""


@pytest.mark.parametrize("order", ["XYZ", "ZYX", "ZXY", "YXZ"])
def test_rotation_order(tmp_path, order):
    ang = {"X": 30.0, "Y": -50.0, "Z": 75.0}
    fmt = {f"c{k}": f"{ax}rotation" for k, ax in enumerate(order)}
    fmt.update({f"v{k}": ang[ax] for k, ax in enumerate(order)})
    m = load_bvh(_write(tmp_path, ORDER_BVH.format(**fmt)))
    expected = AXIS[order[0]](ang[order[0]]) @ AXIS[order[1]](ang[order[1]]) @ AXIS[order[2]](ang[order[2]])
    np.testing.assert_allclose(m.rotations[0, 0], expected, atol=1e-12)
    assert m.frame_time == pytest.approx(1 / 120, rel=1e-4)


def test_xyz_vs_zyx_differ(tmp_path):
    fx = dict(c0="Xrotation", c1="Yrotation", c2="Zrotation", v0=20, v1=30, v2=40)
    fz = dict(c0="Zrotation", c1="Yrotation", c2="Xrotation", v0=40, v1=30, v2=20)
    mx = load_bvh(_write(tmp_path, ORDER_BVH.format(**fx), "x.bvh"))
    mz = load_bvh(_write(tmp_path, ORDER_BVH.format(**fz), "z.bvh"))
    np.testing.assert_allclose(mx.rotations[0, 0], Rx(20) @ Ry(30) @ Rz(40), atol=1e-12)
    np.testing.assert_allclose(mz.rotations[0, 0], Rz(40) @ Ry(30) @ Rx(20), atol=1e-12)
    assert not np.allclose(mx.rotations[0, 0], mz.rotations[0, 0])


def test_euler_to_matrix_batched():
    rng = np.random.default_rng(0)
    a = rng.uniform(-180, 180, size=(4, 5, 3))
    got = euler_to_matrix(a, "ZXY")
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(got[i, j], Rz(a[i, j, 0]) @ Rx(a[i, j, 1]) @ Ry(a[i, j, 2]), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# errors: BVHError (a ValueError), file name and line number in a one-line message


def _raises(tmp_path, text, *needles, name="bad.bvh"):
    p = _write(tmp_path, text, name)
    with pytest.raises(BVHError) as ei:
        load_bvh(p)
    msg = str(ei.value)
    assert name in msg, msg
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg
    assert isinstance(ei.value, ValueError)
    return msg


def test_error_truncated(tmp_path):
    _raises(tmp_path, TINY.replace("Frames:\t2", "Frames:\t3"), "truncated", "3")


def test_error_truncated_mid_line(tmp_path):
    cut = TINY[: TINY.rindex("0 0 0 90") + 12]  # file cut in the middle of the last frame line
    _raises(tmp_path, cut, f"line {TINY_FRAME_LINES[1]}")


def test_error_wrong_value_count(tmp_path):
    bad = TINY.replace("0 0 0 90 0 0 0 90 0 0 0 0 ", "0 0 0 90 0 0 0 90 0 0 0 ")
    msg = _raises(tmp_path, bad, f"line {TINY_FRAME_LINES[1]}", "11", "12")
    assert "frame 1" in msg


def test_error_non_numeric(tmp_path):
    bad = TINY.replace("0 0 0 90 0 0 0 90 0 0 0 0 ", "0 0 0 90 0 0 abc 90 0 0 0 0 ")
    _raises(tmp_path, bad, f"line {TINY_FRAME_LINES[1]}", "abc")


def test_error_nan_value(tmp_path):
    bad = TINY.replace("1 2 3 0 0 0", "1 nan 3 0 0 0")
    _raises(tmp_path, bad, f"line {TINY_FRAME_LINES[0]}")


def test_error_missing_motion(tmp_path):
    _raises(tmp_path, TINY[: TINY.index("MOTION")], "MOTION")


def test_error_missing_hierarchy(tmp_path):
    _raises(tmp_path, TINY.replace("HIERARCHY\n", ""), "HIERARCHY")


def test_error_unbalanced_braces(tmp_path):
    # drop the "}" closing Chest: Hips and Chest are then never closed properly
    lines = TINY.split("\n")
    assert lines[18] == "\t}"
    _raises(tmp_path, "\n".join(lines[:18] + lines[19:]), "unbalanced")
    _raises(tmp_path, TINY.replace("MOTION", "}\nMOTION"), "unbalanced", name="extra.bvh")


def test_error_too_many_frames(tmp_path):
    _raises(tmp_path, TINY.replace("Frames:\t2", "Frames:\t1"), f"line {TINY_FRAME_LINES[1]}")


def test_error_bad_channel(tmp_path):
    _raises(tmp_path, TINY.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"), "Chest")


def test_error_missing_file(tmp_path):
    with pytest.raises(BVHError, match="nope.bvh"):
        load_bvh(tmp_path / "nope.bvh")


def test_parse_string_source_name():
    with pytest.raises(BVHError, match="<string>"):
        parse_bvh("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\n")


# ---------------------------------------------------------------------------------------------
# to_z_up_metres


def test_to_z_up_basis():
    pos = np.array([[1.0, 2.0, 3.0]])
    rot = np.broadcast_to(Ry(90), (1, 3, 3))
    p, r = to_z_up_metres(pos, rot, scale=0.5)
    np.testing.assert_allclose(p, [[0.5, -1.5, 1.0]])  # (x, y, z) -> scale * (x, -z, y)
    # yaw about Y-up becomes yaw about Z-up with the same sense
    np.testing.assert_allclose(r[0], Rz(90), atol=1e-12)
    p2, r2 = to_z_up_metres(pos, None, scale=1.0)
    assert r2 is None and p2[0, 2] == 2.0


# ---------------------------------------------------------------------------------------------
# real clips (read-only from the shared folder)


def _need(path):
    if not DATA.is_dir():
        pytest.skip(f"shared data folder missing: {DATA}")
    if not path.is_file():
        pytest.skip(f"clip missing: {path}")
    return path


def _reference_fk(path, frames):
    """Independent slow parser + FK: per joint, per frame, explicit matrices, str.split tokens."""
    text = path.read_bytes().decode()
    hier, motion = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.M)
    toks = hier.replace("{", " { ").replace("}", " } ").split()
    joints, stack, end = [], [], 0
    i = 0
    while i < len(toks):
        t = toks[i]
        if t in ("ROOT", "JOINT"):
            joints.append({"name": toks[i + 1], "parent": stack[-1] if stack else -1, "ch": []})
            stack.append(len(joints) - 1)
            i += 3  # name, "{"
            continue
        if t == "End":
            end += 1
            stack.append(None)
            i += 3
            continue
        if t == "}":
            stack.pop()
        elif t == "OFFSET":
            if stack[-1] is not None:
                joints[stack[-1]]["off"] = np.array([float(v) for v in toks[i + 1 : i + 4]])
            i += 4
            continue
        elif t == "CHANNELS":
            n = int(toks[i + 1])
            joints[stack[-1]]["ch"] = toks[i + 2 : i + 2 + n]
            i += 2 + n
            continue
        i += 1
    lines = [ln for ln in motion.splitlines() if ln.strip()]
    n_frames = int(lines[0].split()[-1])
    frame_lines = lines[2:]
    out = {}
    for f in frames:
        vals = [float(v) for v in frame_lines[f].split()]
        k = 0
        g_rot, g_pos = [], []
        for j in joints:
            t = j["off"].copy()
            R = np.eye(3)
            for c in j["ch"]:
                if c.endswith("position"):
                    t["XYZ".index(c[0])] = vals[k]
                else:
                    R = R @ AXIS[c[0]](vals[k])
                k += 1
            if j["parent"] < 0:
                g_rot.append(R)
                g_pos.append(t)
            else:
                p = j["parent"]
                g_rot.append(g_rot[p] @ R)
                g_pos.append(g_pos[p] + g_rot[p] @ t)
        out[f] = np.array(g_pos), np.array(g_rot)
    return [j["name"] for j in joints], n_frames, out


def _check_bone_lengths(m, wp):
    for j in range(1, len(m.names)):
        p = m.parents[j]
        d = np.linalg.norm(wp[:, j] - wp[:, p], axis=-1)
        local = np.linalg.norm(m.positions[:, j], axis=-1)  # per frame (position channels allowed)
        np.testing.assert_allclose(d, local, rtol=1e-6, atol=1e-9, err_msg=m.names[j])
        if len(m.channels[j]) == 3:  # rotation-only joint: bone length == |OFFSET|, constant
            np.testing.assert_allclose(d, np.linalg.norm(m.offsets[j]), rtol=1e-6, atol=1e-9, err_msg=m.names[j])


@pytest.mark.parametrize(
    "path,fps,n_joints,root",
    [(LAFAN, 30, 22, "Hips"), (BANDAI, 30, 22, "joint_Root"), (CMU_MAX, 120, 31, "Hips"), (CMU_DAZ, 120, 43, "hip")],
    ids=["lafan1", "bandai", "cmu-3dsmax", "cmu-daz"],
)
def test_real_clip(path, fps, n_joints, root):
    path = _need(path)
    m = load_bvh(path)
    names, n_frames, ref = _reference_fk(path, frames=[0, 1, m.num_frames // 2, m.num_frames - 1])
    assert m.names == names and len(m.names) == n_joints and m.names[0] == root
    assert m.num_frames == n_frames > 0
    assert m.positions.shape == (n_frames, n_joints, 3)
    assert m.frame_time == pytest.approx(1 / fps, abs=1e-5)
    assert m.parents[0] == -1 and all(0 <= m.parents[j] < j for j in range(1, n_joints))
    wp, wr = forward_kinematics(m)
    for f, (rp, rr) in ref.items():
        np.testing.assert_allclose(wp[f], rp, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(wr[f], rr, atol=1e-12)
    # rotations stay orthonormal
    eye = np.einsum("fjab,fjcb->fjac", wr, wr)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-9)
    _check_bone_lengths(m, wp)


def test_real_lafan_hip_height():
    m = load_bvh(_need(LAFAN))
    wp, wr = forward_kinematics(m)
    pz, rz = to_z_up_metres(wp, wr, SCALE_CM)
    hips = pz[:, m.index("Hips"), 2]
    assert np.mean((hips > 0.7) & (hips < 1.1)) > 0.9, np.percentile(hips, [5, 50, 95])
    # feet near the ground (z ~ 0) in Z-up metres, far below the hips
    toe = pz[:, m.index("LeftToe"), 2]
    assert np.median(toe) < 0.15 and np.median(toe) > -0.1
    # the transformed world rotations are still rotations and consistent with positions
    np.testing.assert_allclose(np.linalg.det(rz[::100]), 1.0, atol=1e-9)


def test_real_cmu_hip_height():
    m = load_bvh(_need(CMU_MAX))
    wp, _ = forward_kinematics(m)
    pz, _ = to_z_up_metres(wp, None, SCALE_CMU)
    hips = pz[:, m.index("Hips"), 2]
    assert 0.8 < np.median(hips) < 1.1, np.median(hips)


def test_real_bandai_root_motion_on_joint_root():
    # one-cycle clip: joint_Root carries the travel, Hips stays in place (README)
    m = load_bvh(_need(BANDAI))
    wp, _ = forward_kinematics(m)
    hips = wp[:, m.index("Hips")]
    travel = np.linalg.norm(hips[-1, [0, 2]] - hips[0, [0, 2]])
    assert travel > 20.0  # cm
    assert 70 < np.median(hips[:, 1]) < 110  # cm, Y-up
