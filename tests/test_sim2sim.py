"""MuJoCo sim-to-sim: the exported MJCF is the robot of the shipped USD and of training, it stands in C MuJoCo, the
NumPy observation equals the env's kernels' for the same state, and ``crossloco sim2sim`` runs a clip end to end."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.robot.description import load_robot

ALIENGO = load_robot("aliengo")
JOINT_NAMES, TERMINATION = ALIENGO.joints, ALIENGO.termination_bodies
from crossloco.core.rotations import quat_to_matrix

mujoco = pytest.importorskip("mujoco")

REPO = Path(__file__).resolve().parent.parent
ASSET = REPO / "assets" / "aliengo.usda"
CHECKPOINT = REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"
DEG = 180.0 / math.pi
NEWTON_SETTLED_HEIGHT = 0.305  # [m] README: the base after 4 s at zero action in the env (Newton, CPU)
GEOM_SIZES = {int(mujoco.mjtGeom.mjGEOM_BOX): ("box", 3), int(mujoco.mjtGeom.mjGEOM_SPHERE): ("sphere", 1),
              int(mujoco.mjtGeom.mjGEOM_CYLINDER): ("cylinder", 2)}  # kind, how many of geom_size it uses


@pytest.fixture(scope="module")
def mjcf_file(tmp_path_factory, urdf_path):
    """The MJCF written by ``crossloco export mjcf`` (from the official URDF and the description)."""
    out = tmp_path_factory.mktemp("mjcf") / "aliengo.xml"
    r = CliRunner().invoke(cli, ["export", "mjcf", "--urdf", str(urdf_path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and out.is_file()
    return out


@pytest.fixture(scope="module")
def model(mjcf_file):
    return mujoco.MjModel.from_xml_path(str(mjcf_file))


def _name(m, kind, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i)


def _inertia(diag, quat_wxyz) -> np.ndarray:
    w, x, y, z = quat_wxyz
    R = quat_to_matrix(np.array([x, y, z, w], dtype=np.float64))
    return R @ np.diag(np.asarray(diag, dtype=np.float64)) @ R.T


def _usd_robot():
    """Bodies (mass, COM, inertia, translate, colliders) and joints (limits, gains, effort, axis) of the shipped USD."""
    from pxr import Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.Open(str(ASSET))
    bodies, joints = {}, {}
    for prim in stage.Traverse():
        if prim.HasAPI(UsdPhysics.MassAPI):
            mass = UsdPhysics.MassAPI(prim)
            q = mass.GetPrincipalAxesAttr().Get()
            cols = []
            for child in prim.GetChildren():
                if not child.HasAPI(UsdPhysics.CollisionAPI):
                    continue
                t = np.array(child.GetAttribute("xformOp:translate").Get(), dtype=float)
                o = child.GetAttribute("xformOp:orient").Get()
                R = quat_to_matrix(np.array([*o.GetImaginary(), o.GetReal()], dtype=float))
                if child.IsA(UsdGeom.Cube):
                    size = np.array(child.GetAttribute("xformOp:scale").Get(), dtype=float) / 2.0  # MJCF: half sizes
                    cols.append(("box", t, R, size))
                elif child.IsA(UsdGeom.Sphere):
                    cols.append(("sphere", t, R, np.array([UsdGeom.Sphere(child).GetRadiusAttr().Get()])))
                elif child.IsA(UsdGeom.Cylinder):
                    c = UsdGeom.Cylinder(child)
                    cols.append(("cylinder", t, R, np.array([c.GetRadiusAttr().Get(), c.GetHeightAttr().Get() / 2.0])))
            bodies[prim.GetName()] = {
                "mass": mass.GetMassAttr().Get(),
                "com": np.array(mass.GetCenterOfMassAttr().Get(), dtype=float),
                "inertia": _inertia(mass.GetDiagonalInertiaAttr().Get(), (q.GetReal(), *q.GetImaginary())),
                "translate": np.array(prim.GetAttribute("xformOp:translate").Get(), dtype=float),
                "colliders": cols,
            }
        elif prim.IsA(UsdPhysics.RevoluteJoint):
            j = UsdPhysics.RevoluteJoint(prim)
            drive = UsdPhysics.DriveAPI(prim, "angular")
            r1 = j.GetLocalRot1Attr().Get()
            R1 = quat_to_matrix(np.array([*r1.GetImaginary(), r1.GetReal()], dtype=float))
            joints[prim.GetName()] = {
                "range": np.array([j.GetLowerLimitAttr().Get(), j.GetUpperLimitAttr().Get()]) / DEG,
                "kp": drive.GetStiffnessAttr().Get() * DEG, "kd": drive.GetDampingAttr().Get() * DEG,
                "effort": drive.GetMaxForceAttr().Get(),
                "axis": R1 @ np.eye(3)["XYZ".index(j.GetAxisAttr().Get())],
                "child": str(j.GetBody1Rel().GetTargets()[0]).rsplit("/", 1)[-1],
            }
    return bodies, joints


def test_mjcf_matches_usd(model):
    """Masses, COMs, full inertia tensors, body placement, colliders, joint ranges and axes, effort limits and PD
    gains of the exported MJCF equal those of assets/aliengo.usda (read with pxr; float32 there)."""
    bodies, joints = _usd_robot()
    m = model
    names = [_name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
    assert sorted(names) == sorted(bodies)
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)  # qpos0: joints at 0, the trunk at its spawn height
    spawn = data.xpos[1].copy()
    for b, name in enumerate(names, start=1):
        u = bodies[name]
        assert m.body_mass[b] == pytest.approx(u["mass"], rel=1e-6), name
        np.testing.assert_allclose(m.body_ipos[b], u["com"], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(_inertia(m.body_inertia[b], m.body_iquat[b]), u["inertia"], rtol=1e-5, atol=1e-8,
                                   err_msg=name)
        np.testing.assert_allclose(data.xpos[b] - spawn, u["translate"], atol=1e-6, err_msg=name)
        geoms = np.flatnonzero(m.geom_bodyid == b)
        assert len(geoms) == len(u["colliders"]), name
        for g in geoms:
            kind, used = GEOM_SIZES[int(m.geom_type[g])]
            w, x, y, z = m.geom_quat[g]
            (R, size), = [(R, s) for k, t, R, s in u["colliders"] if k == kind and np.allclose(t, m.geom_pos[g], atol=1e-6)]
            np.testing.assert_allclose(quat_to_matrix(np.array([x, y, z, w])), R, atol=1e-6, err_msg=name)
            np.testing.assert_allclose(m.geom_size[g][:used], size, rtol=1e-6, err_msg=name)
    assert sorted(_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt)) == sorted(joints)
    assert [_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt)] == list(JOINT_NAMES)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and _name(m, mujoco.mjtObj.mjOBJ_BODY, m.jnt_bodyid[0]) == "trunk"
    assert m.nu == 12
    for a in range(m.nu):
        j = m.actuator_trnid[a, 0]
        u = joints[_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
        np.testing.assert_allclose(m.jnt_range[j], u["range"], atol=1e-6)
        np.testing.assert_allclose(m.jnt_axis[j], u["axis"], atol=1e-7)
        assert _name(m, mujoco.mjtObj.mjOBJ_BODY, m.jnt_bodyid[j]) == u["child"]
        assert m.actuator_gainprm[a, 0] == pytest.approx(u["kp"], rel=1e-6)  # position actuator: kp ctrl - kp q - kv qd
        np.testing.assert_allclose(m.actuator_biasprm[a, :3], [0.0, -u["kp"], -u["kd"]], rtol=1e-6)
        assert m.actuator_forcelimited[a] and np.allclose(m.actuator_forcerange[a], [-u["effort"], u["effort"]], rtol=1e-6)
    assert (m.dof_armature == 0).all() and (m.dof_damping == 0).all() and (m.dof_frictionloss == 0).all()


def test_stands_at_zero_action(mjcf_file):
    """Zero action (the default pose as PD targets) for 4 s at 2 ms: the base settles where Newton's does, with no
    termination on the way."""
    from crossloco.sim.mujoco_robot import MujocoRobot

    robot = MujocoRobot(mjcf_file.read_text(), JOINT_NAMES, physics_dt=0.002, termination_bodies=TERMINATION,
                        min_base_height=0.18)  # the Aliengo's (crossloco/robot/descriptions/aliengo.toml)
    target = robot.data.ctrl.copy()
    heights = []
    for _ in range(200):
        robot.step(target, 10)
        assert robot.falls() == 0
        heights.append(robot.data.qpos[2])
    settled = float(np.mean(heights[-25:]))
    assert np.ptp(heights[-25:]) < 2e-3  # at rest over the last 0.5 s
    assert 0.25 < settled < 0.40
    # measured 0.3056 m (MuJoCo 3.17, 2 ms) against 0.305 m in Newton at 5 ms: within 5 mm
    assert abs(settled - NEWTON_SETTLED_HEIGHT) < 5e-3, settled


def test_cli_plays_a_clip(tmp_path):
    """``crossloco sim2sim`` with the shipped checkpoint on 1 s of `walk`: exported to ONNX, run in MuJoCo, eval's
    report files written, and the robot stays up."""
    out = tmp_path / "s2s"
    r = CliRunner().invoke(cli, ["sim2sim", str(CHECKPOINT), "--clip", "walk", "--seconds", "1", "--out", str(out), "-q"])
    assert r.exit_code == 0, r.output
    for f in ("metrics.json", "metrics.md", "per_clip.csv", "poses.npz", "sim2sim.json", "model.xml"):
        assert (out / f).is_file(), f
    with open(out / "per_clip.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["clip"] for row in rows] == ["walk"]
    assert int(rows[0]["steps"]) == int(rows[0]["planned_steps"]) == 50 and rows[0]["upright"] == "1"
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["episodes"] == 1 and summary["RTR"] > 0.8 and summary["ACR"] > 0.5
    info = json.loads((out / "sim2sim.json").read_text())
    assert info["physics_dt"] == 0.002 and info["substeps"] == 10 and info["solver"] == "newton"
    assert info["policy_runtime"].startswith("onnxruntime")
    assert "| walk | train |" in (out / "metrics.md").read_text()
    mujoco.MjModel.from_xml_path(str(out / "model.xml"))


def _per_clip(folder: Path) -> list[dict]:
    with open(folder / "per_clip.csv") as f:
        return list(csv.DictReader(f))


def test_episodes_start_where_evals_do(tmp_path):
    """``--episodes 3``: sim2sim plays every clip from the three frames Newton's ``crossloco eval --episodes 3``
    starts at, with the same planned steps (eval's own per_clip.csv is the reference)."""
    args = [str(CHECKPOINT), "--episodes", "3", "--seconds", "0.2", "-q"]
    r = CliRunner().invoke(cli, ["eval", *args, "--device", "cpu", "--out", str(tmp_path / "eval")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["sim2sim", *args, "--out", str(tmp_path / "s2s")])
    assert r.exit_code == 0, r.output
    key = lambda row: (row["clip"], float(row["start_s"]))  # noqa: E731
    newton = sorted(_per_clip(tmp_path / "eval"), key=key)
    mujoco_rows = sorted(_per_clip(tmp_path / "s2s"), key=key)
    assert len(newton) == len(mujoco_rows) == 3 * 8
    assert len({row["start_s"] for row in newton}) > 3  # later starts, not every episode at 0
    for a, b in zip(newton, mujoco_rows):
        assert key(a) == key(b) and a["planned_steps"] == b["planned_steps"] and a["split"] == b["split"]
    assert json.loads((tmp_path / "s2s" / "sim2sim.json").read_text())["episodes_per_clip"] == 3


def test_a_later_start_anchors_the_root_reference_there(monkeypatch):
    """An episode that starts inside a walk sees s̄_root from its start frame: the first e_root the policy reads is
    the spawn's own offset, the same as at the clip's first frame (anchored at frame 0 instead, it would be the
    metres the human has walked by then)."""
    pytest.importorskip("onnxruntime")
    from crossloco.export import sim2sim as s2s
    from crossloco.sim.layout import S_R_DIM
    from crossloco.sim.motion_library import X_H_DIM

    first_inputs, load = [], s2s.load_sim2sim_policy

    def recording_load(*a, **kw):
        policy = load(*a, **kw)
        run, t = policy.run, [0]

        def recording_run(obs):
            if t[0] % 5 == 0:  # the first input of each 5-step episode
                first_inputs.append(np.asarray(obs, dtype=np.float64)[0].copy())
            t[0] += 1
            return run(obs)

        policy.run = recording_run
        return policy

    monkeypatch.setattr(s2s, "load_sim2sim_policy", recording_load)
    ev, _ = s2s.sim2sim(CHECKPOINT, clips=("walk",), seconds=0.1, episodes=3)
    assert [e.steps for e in ev.episodes] == [5, 5, 5] and ev.episodes[2].start_s > 2.0
    e_root = np.array([o[S_R_DIM + X_H_DIM:S_R_DIM + X_H_DIM + 3] for o in first_inputs])
    np.testing.assert_allclose(e_root[1:], e_root[[0, 0]], atol=1e-5)


@pytest.fixture(scope="module")
def newton_env():
    """A one-env training environment (CPU) moved away from rest: 6 steps of random actions."""
    from crossloco.sim.env import QuadrupedEnv

    env = QuadrupedEnv(1, "cpu")
    g = torch.Generator().manual_seed(3)
    for _ in range(6):
        step = env.step(0.8 * torch.randn(1, 12, generator=g))
        assert not bool(step.dones[0])
    return env


def mujoco_state_from_newton(joint_q: np.ndarray, joint_qd: np.ndarray, root_com: np.ndarray,
                             joint_coord=None, joint_dof=None) -> tuple[np.ndarray, np.ndarray]:
    """One Newton env's ``joint_q`` / ``joint_qd`` (free root first: [p, q xyzw, joints], [v_com, omega, rates],
    world frame) as MuJoCo's ``qpos`` (19) / ``qvel`` (18) of the MJCF (joints in the robot's order).

    ``root_com``: the trunk's centre of mass in its body frame; ``joint_coord`` / ``joint_dof``: where each
    joint (the robot's order) sits in ``joint_q`` / ``joint_qd`` (``QuadrupedEnv._joint_coord`` / ``_joint_dof``;
    None: right after the root, in order)."""
    q, qd = np.asarray(joint_q, dtype=np.float64), np.asarray(joint_qd, dtype=np.float64)
    coord = np.arange(7, 19) if joint_coord is None else np.asarray(joint_coord)
    dof = np.arange(6, 18) if joint_dof is None else np.asarray(joint_dof)
    quat = q[3:7] / np.linalg.norm(q[3:7])
    R = quat_to_matrix(quat)
    omega = qd[3:6]
    v_origin = qd[0:3] - np.cross(omega, R @ np.asarray(root_com, dtype=np.float64))
    qpos = np.concatenate([q[0:3], [quat[3], quat[0], quat[1], quat[2]], q[coord]])
    qvel = np.concatenate([v_origin, R.T @ omega, qd[dof]])
    return qpos, qvel


def test_s_r_matches_newton(newton_env, mjcf_file):
    """The same state in MuJoCo (converted from Newton's joint_q / joint_qd) gives the env's s_r, root and e_root:
    the observation the policy sees in sim2sim is the one it trained on. Newton's own MuJoCo data confirms the
    free-joint conventions (origin velocity in the world, angular velocity in the body frame)."""
    import warp as wp

    from crossloco.sim.mujoco_robot import MujocoRobot, root_error

    env = newton_env
    q, qd = env.state_0.joint_q.numpy(), env.state_0.joint_qd.numpy()
    qpos, qvel = mujoco_state_from_newton(q, qd, np.array(env._root_com), env._joint_coord, env._joint_dof)
    assert np.abs(qvel[:6]).max() > 0.05  # it moves: the velocity conventions matter
    mjw = env.solver.mjw_data
    np.testing.assert_allclose(qpos[:7], mjw.qpos.numpy()[0, :7], atol=1e-5)
    np.testing.assert_allclose(qvel[:6], mjw.qvel.numpy()[0, :6], atol=1e-4)

    robot = MujocoRobot(mjcf_file.read_text(), JOINT_NAMES, termination_bodies=TERMINATION)
    robot.set_state(qpos, qvel)
    prev = env.prev_action.numpy()[0]
    s_r, root = robot.observe(prev)
    np.testing.assert_allclose(s_r, env.obs["s_r"][0].numpy(), atol=1e-5)
    np.testing.assert_allclose(root, env.obs["root"][0].numpy(), atol=1e-5)

    ref = np.array([0.4, -0.3, 0.5, 0.1, 2.9], dtype=np.float32)
    e_kernel = env.root_error(wp.array(ref[None], dtype=float))[0].numpy()
    np.testing.assert_allclose(root_error(root, ref.astype(np.float64)), e_kernel, atol=1e-5)


def _geoms(m, body: int) -> list[tuple]:
    """The colliders of ``body``, rounded and sorted: type, the sizes the type uses, pose, contact parameters."""
    out = []
    for g in np.flatnonzero(m.geom_bodyid == body):
        t = int(m.geom_type[g])
        q = m.geom_quat[g] * np.sign(m.geom_quat[g][np.argmax(np.abs(m.geom_quat[g]))])  # q and -q: one rotation
        out.append((t, *m.geom_size[g][: GEOM_SIZES[t][1]], *m.geom_pos[g], *q, *m.geom_friction[g], *m.geom_solref[g],
                    *m.geom_solimp[g]))
    return sorted(tuple(round(float(v), 6) for v in row) for row in out)


def _strip(label: str) -> str:
    """Newton's MuJoCo names ("_aliengo_FR_hip", "_aliengo_joints_FR_hip_joint") as the MJCF's."""
    return label.replace("_aliengo_joints_", "").replace("_aliengo_", "")


def test_mjcf_is_the_model_training_simulates(newton_env, model):
    """The MJCF compiles to the MuJoCo model Newton builds from the USD for training (its SolverMuJoCo's mj_model),
    element by element, matched by name: masses, inertias, joint ranges and limit softness, PD gains, effort
    clipping, colliders and their contact parameters."""
    n, m = newton_env.solver.mj_model, model
    bid = {_strip(_name(n, mujoco.mjtObj.mjOBJ_BODY, b)): b for b in range(1, n.nbody)}
    for b in range(1, m.nbody):
        k = bid[_name(m, mujoco.mjtObj.mjOBJ_BODY, b)]
        assert m.body_mass[b] == pytest.approx(n.body_mass[k], rel=1e-6)
        np.testing.assert_allclose(m.body_ipos[b], n.body_ipos[k], atol=1e-6)
        np.testing.assert_allclose(_inertia(m.body_inertia[b], m.body_iquat[b]),
                                   _inertia(n.body_inertia[k], n.body_iquat[k]), rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(m.body_pos[b], n.body_pos[k], atol=1e-6)
        assert _geoms(m, b) == _geoms(n, k)
    jid = {_strip(_name(n, mujoco.mjtObj.mjOBJ_JOINT, j)): j for j in range(1, n.njnt)}
    act = {n.actuator_trnid[a, 0]: a for a in range(n.nu)}
    for a in range(m.nu):
        j = m.actuator_trnid[a, 0]
        k = jid[_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
        np.testing.assert_allclose(m.jnt_range[j], n.jnt_range[k], atol=1e-6)
        np.testing.assert_allclose(m.jnt_solref[j], n.jnt_solref[k], rtol=1e-4)
        np.testing.assert_allclose(m.jnt_solimp[j], n.jnt_solimp[k], rtol=1e-6)
        np.testing.assert_allclose(m.jnt_axis[j], n.jnt_axis[k], atol=1e-7)
        np.testing.assert_allclose(m.actuator_gainprm[a, :3], n.actuator_gainprm[act[k], :3], rtol=1e-6)
        np.testing.assert_allclose(m.actuator_biasprm[a, :3], n.actuator_biasprm[act[k], :3], rtol=1e-6)
        # Newton clips at the joint (actuatorfrcrange), the MJCF at its one actuator (forcerange): the same force
        np.testing.assert_allclose(m.actuator_forcerange[a], n.jnt_actfrcrange[k], rtol=1e-6)
        assert m.dof_armature[m.jnt_dofadr[j]] == n.dof_armature[n.jnt_dofadr[k]]
    (gm,), (gn,) = np.flatnonzero(m.geom_bodyid == 0), np.flatnonzero(n.geom_bodyid == 0)  # the ground planes
    np.testing.assert_allclose(m.geom_friction[gm], n.geom_friction[gn], rtol=1e-6)
    np.testing.assert_allclose(m.geom_solref[gm], n.geom_solref[gn], rtol=1e-6)
    assert (m.opt.integrator, m.opt.cone, m.opt.solver) == (n.opt.integrator, n.opt.cone, n.opt.solver)
