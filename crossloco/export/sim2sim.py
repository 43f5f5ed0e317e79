"""Sim-to-sim: an exported policy driving its robot in C MuJoCo, a simulator it was not trained in.

Training steps the robot with Newton's MuJoCo Warp solver at 5 ms x 4 (:mod:`crossloco.sim.env`). Here the same
robot (:mod:`crossloco.robot.mjcf`, from the description and URDF its USD asset comes from) runs in C MuJoCo (the
``mujoco`` package, CPU) at its own physics step (2 ms by default, the 50 Hz policy every 10 steps) and its own
solver settings (MuJoCo's defaults: 100 iterations, 50 line-search iterations, Newton or CG), and the policy runs
through onnxruntime from its ONNX export (:mod:`crossloco.export.policy`), not through torch. The robot is the
policy's (its JSON's ``robot``; "aliengo" for exports that predate the field). What changes is the
physics and the numerics; what must not change is the observation, so everything the policy sees is computed
the way training computes it, in NumPy:

* ``s_r`` (47) and the planar ``root`` (5) from MuJoCo's ``qpos`` / ``qvel`` (:func:`crossloco.sim.mujoco_robot.robot_state`, the NumPy
  twin of ``kernels/observations.robot_observations``). Conventions: MuJoCo's free joint ``qpos[3:7]`` is the
  base quaternion (w, x, y, z), ``qvel[0:3]`` the velocity of the body *origin* in the world frame and
  ``qvel[3:6]`` the angular velocity in the *body* frame; Newton's ``joint_qd`` holds the velocity of the
  body's *centre of mass* and the angular velocity, both in the world frame (quaternions x, y, z, w). The
  observed linear velocity is the trunk origin's in both (the kernel subtracts omega x R c from Newton's),
  so here it is ``qvel[0:3]`` as it is, and omega_world = R ``qvel[3:6]``. The tests convert one Newton state
  to MuJoCo's conventions and check the two agree.
* ``x_h`` and s̄_root from the clip at the policy rate by :func:`crossloco.motion.human.human_feature` and
  :func:`crossloco.motion.human.reference_root` (the NumPy references of the motion library's kernels), ``e_root``
  by :func:`root_error` (``kernels/observations.root_error``), and a policy's s_r history
  (``env.s_r_history``) by the same :class:`crossloco.sim.history.SRHistory` that training keeps.

Each clip plays from its start (``episodes`` > 1 adds later starts, the frames ``crossloco eval`` starts at:
:func:`crossloco.evaluation.evaluate.start_frames`), one episode per start, as ``crossloco eval`` plays it: s̄_root
one frame ahead is the step's target, r_root = exp(-||root - s̄_root||) is scored after the step, the episode ends at the clip's end
(or ``seconds``) or when the robot falls: a trunk, hip or thigh collider at or below the ground (the lowest
point of its primitive, as ``kernels/terminations.ground_contacts``), the base below ``min_base_height``, or a
non-finite state. The result is a :class:`crossloco.evaluation.evaluate.Evaluation`, so
:func:`crossloco.evaluation.report.write_report` writes the same metrics.json / metrics.md / per_clip.csv as eval. ACR
needs the run's mappers (torch): a checkpoint has them, an ``.onnx`` file only through the checkpoint its JSON names;
without them ACR is NaN ("–").
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from crossloco.motion.human import P_H_DIM, human_feature, reference_root
from crossloco.sim.history import SRHistory
from crossloco.sim.layout import P_R_DIM, S_R_JOINT_POS, S_R_LIN_VEL
from crossloco.sim.mujoco_robot import FALL_CONTACT, FALL_LOW_BASE, FALL_NONFINITE, MujocoRobot, root_error, root_reward

__all__ = ["Sim2SimPolicy", "load_sim2sim_policy", "missing_packages", "play_clip", "sim2sim", "write_sim2sim_report"]

SIM2SIM_INSTALL = "pip install 'crossloco[sim2sim]'"
SIM2SIM_PACKAGES = ("onnx", "onnxruntime")  # the ONNX export and its runtime; MuJoCo is a dependency of the package


def missing_packages() -> list[str]:
    """The packages sim-to-sim needs that are not installed (found without importing them)."""
    from importlib.util import find_spec

    return [name for name in SIM2SIM_PACKAGES if find_spec(name) is None]


# ------------------------------------------------------------------------------------------------ the policy


@dataclass
class Sim2SimPolicy:
    """An ONNX policy and what playing it needs: its metadata, the run's config and mappers where known."""

    run: object  # obs float32 (B, num_obs) -> actions (B, num_joints), through onnxruntime
    model: Path
    meta: dict  # <model>.json (crossloco.export.policy.policy_metadata)
    cfg: object | None  # TrainConfig of the checkpoint; None for an .onnx whose checkpoint is not here
    mappers: object | None  # the run's Mappers (torch), likewise

    @property
    def root_error(self) -> bool:
        return "e_root" in self.meta["observation"]["groups"]

    @property
    def history(self) -> int:
        """How many past s_r the policy reads (``env.s_r_history``; 0 for exports that predate the field)."""
        return int(self.meta["observation"].get("s_r_history", 0))

    @property
    def robot(self) -> str:
        """The robot it was trained on (EnvConfig.robot: a shipped name or a description .toml)."""
        if self.cfg is not None:
            return self.cfg.env.robot
        return self.meta.get("robot", {}).get("description", "aliengo")  # exports before the field: the Aliengo's

    def env_config(self):
        """The run's EnvConfig, or for an .onnx whose checkpoint is not here the defaults on its robot."""
        from crossloco.config import EnvConfig

        return self.cfg.env if self.cfg is not None else EnvConfig(robot=self.robot)


def load_sim2sim_policy(source: str | Path, workdir: str | Path, robot: str | None = None) -> Sim2SimPolicy:
    """``source``: an ``.onnx`` file with its ``.onnx.json`` beside it, or a run folder / checkpoint / policy file,
    which is exported to ONNX in ``workdir`` first (:func:`crossloco.export.policy.export_policy`). The config
    and mappers come from the checkpoint (for an ``.onnx``: the one its JSON names, if it is here unchanged).
    ``robot``: refuse a policy trained on another robot (``ValueError``, one line)."""
    from .policy import ExportError, export_policy, load_exported, metadata_path

    source = Path(source)
    cfg = mappers = None
    if source.suffix.lower() == ".onnx":
        model = source
        if not metadata_path(model).is_file():
            raise FileNotFoundError(f"{model}: its metadata {metadata_path(model).name} is missing (written by "
                                    "`crossloco export policy`)")
    else:
        from crossloco.learn.checkpoint import load_policy

        model = export_policy(source, Path(workdir) / "policy.onnx", "onnx", robot=robot).model
        cfg, _, mappers = load_policy(source)
    meta = _read_metadata(metadata_path(model))
    if cfg is None:
        cfg, mappers = _source_run(meta.get("source", {}))
    try:
        run, runner = load_exported(model, "onnx")
    except Exception as exc:  # onnxruntime's own error types (InvalidProtobuf, ...): a file that is no ONNX model
        raise ValueError(f"{model}: not an ONNX model onnxruntime can load ({_first_line(exc)})") from None
    if runner != "onnxruntime":
        raise ExportError(f"sim2sim runs the policy with onnxruntime, which is not installed ({SIM2SIM_INSTALL})")
    try:  # one observation through it: a model of another layout is refused here, not at the first step
        out = run(np.zeros((1, meta["observation"]["size"]), np.float32))
        if np.shape(out) != (1, len(meta["joint_names"])):
            raise ValueError(f"gives actions of shape {np.shape(out)}, not (1, {len(meta['joint_names'])})")
    except Exception as exc:
        raise ValueError(f"{model}: does not run as its metadata describes ({_first_line(exc)})") from None
    from crossloco.robot.embodiment import check_robot, env_robot

    policy = Sim2SimPolicy(run, model, meta, cfg, mappers)
    check_robot(source, policy.robot, robot)
    joints = env_robot(policy.env_config()).joint_names
    if list(meta["joint_names"]) != list(joints):
        raise ValueError(f"{model}: joint order {meta['joint_names']} is not {policy.robot}'s {list(joints)}")
    return policy


def _first_line(exc: Exception) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]


_NUMBER = (int, float)
# what sim2sim reads of a policy's metadata (crossloco.export.policy.policy_metadata writes more), with the types it
# must have: a hand-edited or foreign file is refused naming itself, not deep inside the playback
_METADATA = {("observation",): dict, ("observation", "x_h"): dict, ("action",): dict, ("pd",): dict,
             ("observation", "size"): int, ("observation", "groups"): dict, ("observation", "x_h", "future_offsets_s"): list,
             ("joint_names",): list, ("action", "default_pose"): list, ("action", "scale"): _NUMBER,
             ("action", "clip"): _NUMBER, ("policy_dt",): _NUMBER, ("pd", "kp"): (*_NUMBER, list), ("pd", "kd"): (*_NUMBER, list)}
_METADATA_OPTIONAL = {("observation", "s_r_history"): int, ("robot",): dict, ("robot", "description"): str, ("source",): dict}


def _read_metadata(path: Path) -> dict:
    """A policy's ``.onnx.json``, its fields checked (:data:`_METADATA`); ValueError naming it, one line."""
    from crossloco.config import MAX_CONFIG_BYTES
    from crossloco.core.io import read_bounded

    try:
        meta = json.loads(read_bounded(path, MAX_CONFIG_BYTES, "a policy's metadata"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, RecursionError) as exc:  # not JSON (UnicodeDecodeError is a ValueError)
        raise ValueError(f"{path}: not a policy's metadata (not JSON: {_first_line(exc)})") from None

    def field(keys):
        value = meta
        for k in keys:
            if not isinstance(value, dict) or k not in value:
                return KeyError
            value = value[k]
        return value

    for keys, kind in [*_METADATA.items(), *_METADATA_OPTIONAL.items()]:
        value = field(keys)
        if value is KeyError and keys in _METADATA_OPTIONAL:
            continue
        name = ".".join(keys)
        if value is KeyError:
            raise ValueError(f"{path}: not a policy's metadata (no {name}; `crossloco export policy` writes it)")
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(f"{path}: not a policy's metadata ({name} is {type(value).__name__})")
    numbers = [*meta["observation"]["x_h"]["future_offsets_s"], *meta["action"]["default_pose"], meta["policy_dt"]]
    if not all(isinstance(v, _NUMBER) and not isinstance(v, bool) and math.isfinite(v) for v in numbers) \
            or not meta["policy_dt"] > 0 or not all(isinstance(j, str) for j in meta["joint_names"]) \
            or len(meta["action"]["default_pose"]) != len(meta["joint_names"]):
        raise ValueError(f"{path}: not a policy's metadata (joint_names, action.default_pose, policy_dt or "
                         "observation.x_h.future_offsets_s of the wrong types or lengths)")
    return meta


def _source_run(source: dict):
    """The config and mappers of the checkpoint an ONNX file was exported from (its JSON's ``source``), if that file
    is on this machine and unchanged (same SHA-256); else ``(None, None)``."""
    from .policy import _sha256

    file = Path(source.get("file", ""))
    if not source.get("sha256") or not file.is_file() or _sha256(file) != source["sha256"]:
        return None, None
    from crossloco.learn.checkpoint import load_policy

    cfg, _, mappers = load_policy(file)
    return cfg, mappers


# -------------------------------------------------------------------------------------------------- playback


@dataclass
class ClipRun:
    """One clip played: eval's episode record, the DIV features (T, 15) and the (p_r, p_h) pairs of its steps."""

    episode: object  # crossloco.evaluation.evaluate.EpisodeResult (acr_played NaN until scored)
    features: np.ndarray
    p_r: np.ndarray
    p_h: np.ndarray
    fall_bits: int


def play_clip(robot: MujocoRobot, policy: Sim2SimPolicy, clip, scale: float, offsets_frames: np.ndarray,
              smoothing_s: float, max_steps: int, substeps: int, split: str = "train", start: int = 0) -> ClipRun:
    """Play ``clip`` (a :class:`crossloco.motion.human.HumanClip` at the policy rate) from frame ``start`` with the
    policy's mean action, one episode (see the module docstring): the robot spawns as at any start, and s̄_root is
    anchored at the start frame, as in training and eval; ``scale``: s̄_root's (robot base height / human hip
    height)."""
    from crossloco.evaluation.evaluate import EpisodeResult

    act = policy.meta["action"]
    default, a_scale, a_clip = np.asarray(act["default_pose"]), float(act["scale"]), float(act["clip"])
    dt = float(policy.meta["policy_dt"])
    table, traj = clip.frame_table(), clip.trajectory(smoothing_s)
    heading, last = traj[:, 4], clip.num_frames - 1
    planned = int(min(max(last - start, 1), max_steps))
    robot.reset()
    prev = np.zeros(len(policy.meta["joint_names"]))
    s_r, root = robot.observe(prev)
    history = SRHistory.starting_at(torch.from_numpy(s_r).float()[None], policy.history)
    steps = n_moving = 0
    rtr = torque = limits = speed = ref_speed = 0.0
    upright, bits = False, 0
    feats, p_r, p_h = [], [], []
    for n in range(planned):
        t = start + n  # the clip's frame
        feats.append(np.concatenate([s_r[S_R_LIN_VEL], s_r[S_R_JOINT_POS]]))
        parts = [s_r, human_feature(table, heading, min(t, last), offsets_frames)]
        if policy.root_error:
            parts.append(root_error(root, reference_root(traj, min(t, last), start, scale)))
        if history is not None:
            parts.append(history.flat()[0].numpy())
        a = np.asarray(policy.run(np.concatenate(parts).astype(np.float32)[None])[0], dtype=np.float64)
        a = np.clip(np.where(np.isfinite(a), a, 0.0), -a_clip, a_clip)
        ahead = min(t + 1, last)
        ref = reference_root(traj, ahead, start, scale)  # where the human is when the step ends: its target
        robot.step(default + a_scale * a, substeps)
        if history is not None:  # the s_r this action answered joins the history
            history.push(torch.from_numpy(s_r).float()[None])
        prev = a
        s_r, root = robot.observe(prev)
        bits = robot.falls()
        if not np.isfinite(s_r).all():
            bits |= FALL_NONFINITE
        r = root_reward(root, ref)
        timeout = n + 1 >= planned
        steps += 1
        rtr += r if math.isfinite(r) else 0.0
        tau = robot.torques()
        torque += float(np.linalg.norm(tau))
        q = s_r[S_R_JOINT_POS]
        limits += float(np.sum((q < robot.lower) | (q > robot.upper)))
        p_r.append(s_r[:P_R_DIM].copy())
        p_h.append(table[ahead, :P_H_DIM].astype(np.float64))
        if not (bits or timeout):  # eval's speeds: the steps that did not end the episode
            speed += float(np.hypot(root[2], root[3]))
            ref_speed += float(np.hypot(ref[2], ref[3]))
            n_moving += 1
        if timeout:
            upright = True  # the episode reached its planned end (eval: ended with the time-out bit set)
            break
        if bits:
            break
    s = max(steps, 1)
    ep = EpisodeResult(clip=clip.name, start_s=start / clip.rate_hz, steps=steps, planned_steps=planned,
                       acr_played=float("nan"), rtr_played=rtr / s, upright=upright, torque_nm=torque / s,
                       limit_violations_per_s=limits / (s * dt), speed_mps=speed / max(n_moving, 1),
                       ref_speed_mps=ref_speed / max(n_moving, 1), split=split)
    return ClipRun(ep, np.array(feats).reshape(-1, 15), np.array(p_r).reshape(-1, P_R_DIM),
                   np.array(p_h).reshape(-1, P_H_DIM), bits)


def _robot_xml(policy: Sim2SimPolicy, physics_dt: float, mjcf: str | Path | None) -> str:
    """The MJCF to simulate: ``mjcf`` as given, or the policy's robot built with its gains, pose and contacts."""
    if mjcf is not None:
        return Path(mjcf).read_text()
    from crossloco.robot.embodiment import env_robot
    from crossloco.robot.mjcf import robot_mjcf_xml

    env = policy.env_config()
    robot, pd = env_robot(env), policy.meta["pd"]
    xml, _ = robot_mjcf_xml(robot.description, stiffness=pd["kp"], damping=pd["kd"],
                            contact_timeconst=env.solver.contact_timeconst, timestep=physics_dt,
                            default_joint_pos=policy.meta["action"]["default_pose"], spawn_height=robot.spawn_height)
    return xml


def sim2sim(source: str | Path, motions: str | Path | None = None, clips=(), seconds: float | None = None,
            physics_dt: float = 0.002, solver: str = "newton", mjcf: str | Path | None = None,
            iterations: int | None = None, progress=None, robot: str | None = None, episodes: int = 1):
    """Play every clip of the motion set (``motions``; default the shipped synthetic clips; ``clips``: only those
    names) with the policy of ``source`` in C MuJoCo, ``episodes`` starts per clip (those of ``crossloco eval``).
    Returns ``(evaluation, info)``: a :class:`crossloco.evaluation.evaluate.Evaluation` for
    :func:`crossloco.evaluation.report.write_report`, and the settings and the MJCF text it ran with. ``seconds``
    caps each episode (default: the run's episode length, 20 s); ``progress(k, n, clip_name)`` is called after each
    episode; ``robot``: refuse a policy trained on another robot."""
    import mujoco
    import onnxruntime

    from crossloco.config import MotionConfig, override
    from crossloco.evaluation.evaluate import Evaluation, diversity, ordered_splits, start_frames
    from crossloco.robot.embodiment import env_robot, motion_base_height
    from crossloco.sim.motion_library import MotionLibrary

    with tempfile.TemporaryDirectory(prefix="crossloco-sim2sim-") as tmp:
        policy = load_sim2sim_policy(source, tmp, robot)
    cfg = policy.cfg
    env = policy.env_config()
    policy_dt = float(policy.meta["policy_dt"])
    substeps = round(policy_dt / physics_dt)
    if substeps < 1 or abs(substeps * physics_dt - policy_dt) > 1e-9:
        raise ValueError(f"physics dt {physics_dt} s does not divide the policy step {policy_dt} s")
    offsets_s = tuple(policy.meta["observation"]["x_h"]["future_offsets_s"])
    mcfg = cfg.motion if cfg is not None else MotionConfig(future_offsets_s=offsets_s)
    # the motion set as eval reads it: the run's own split, its recorded path replaced by this machine's, scaled to the
    # robot (no deepmimic reference: only the task's reward reads it)
    mcfg = override(mcfg, motions=str(motions) if motions else None, retarget=False,
                    robot_base_height=motion_base_height(mcfg, env.robot))
    library = MotionLibrary.from_path(mcfg.motions, "cpu", mcfg)
    chosen = list(range(library.num_clips))
    if clips:
        unknown = sorted(set(clips) - set(library.names))
        if unknown:
            raise ValueError(f"clip(s) {', '.join(unknown)} not in the motion set ({', '.join(library.names)})")
        chosen = [k for k, n in enumerate(library.names) if n in clips]
    max_steps = max(1, round((seconds if seconds else env.episode_length_s) / policy_dt))
    xml = _robot_xml(policy, physics_dt, mjcf)
    er = env_robot(env)
    robot = MujocoRobot(xml, er.joint_names, physics_dt, solver, er.termination_bodies, er.min_base_height, iterations)
    plays = [(k, int(s)) for k in chosen
             for s in start_frames(torch.full((episodes,), int(library.clip_len_np[k])), torch.arange(episodes),
                                   episodes, mcfg)]
    runs = []
    for n, (k, start) in enumerate(plays):
        runs.append(play_clip(robot, policy, library.clips[k], float(library.clip_scale_np[k]), library.offsets_frames,
                              mcfg.root_smoothing_s, max_steps, substeps, library.splits[k], start))
        if progress:
            progress(n + 1, len(plays), library.names[k])
    totals = {}
    if policy.mappers is not None:  # ACR of every played step with the run's own mappers, as eval scores it
        from crossloco.learn.mappers import ACR_MODE, cpd_factors, score_pairs

        with torch.no_grad():  # every run's pairs in one pass
            p_h = torch.from_numpy(np.concatenate([r.p_h for r in runs])).float()
            p_r = torch.from_numpy(np.concatenate([r.p_r for r in runs])).float()
            r_cpd, _, terms = score_pairs(policy.mappers, p_h, p_r, ACR_MODE, return_terms=True)
            for r, run_r_cpd in zip(runs, torch.split(r_cpd, [len(r.p_h) for r in runs])):
                if r.episode.steps:
                    r.episode.acr_played = float(run_r_cpd.mean())
            totals = cpd_factors(terms)
    played = [r.episode for r in runs]
    features = [r.features for r in runs]
    div = diversity(np.concatenate(features))
    div_by_split = {}
    for name in ordered_splits(e.split for e in played):
        d = diversity(np.concatenate([f for f, e in zip(features, played) if e.split == name]))
        div_by_split[name] = {"DIV": d[0], "DIV_std": d[1], "div_subset": d[2]}
    method = f"{cfg.preset if cfg is not None else Path(source).stem} in MuJoCo"
    ev = Evaluation(str(motions or "synthetic"), method, played, div[0], div[1], div[2], 10, totals=totals,
                    poses=[(r.p_r, r.p_h) for r in runs], actions="mean", features=features, div_by_split=div_by_split)
    opt = robot.model.opt
    info = {
        "source": str(source), "policy": policy.meta.get("source", {}), "simulator": f"mujoco {mujoco.__version__} (C, CPU)",
        "policy_runtime": f"onnxruntime {onnxruntime.__version__}", "physics_dt": physics_dt, "substeps": substeps,
        "policy_dt": policy_dt, "solver": solver, "iterations": int(opt.iterations), "ls_iterations": int(opt.ls_iterations),
        "tolerance": float(opt.tolerance), "integrator": mujoco.mjtIntegrator(opt.integrator).name[6:].lower(),
        "cone": mujoco.mjtCone(opt.cone).name[7:].lower(),
        "mjcf": str(mjcf) if mjcf else "built from the robot description (crossloco.robot.mjcf)",
        "max_episode_s": max_steps * policy_dt, "clips": [library.names[k] for k in chosen], "episodes_per_clip": episodes,
        "falls": {_episode_name(e): _fall_names(r.fall_bits) for e, r in zip(played, runs) if not e.upright},
    }  # fmt: skip
    return ev, {**info, "xml": xml}


def _episode_name(e) -> str:
    """A played episode's name in the report: its clip, and its start where it is not the clip's first frame."""
    return e.clip if e.start_s == 0 else f"{e.clip} from {e.start_s:.1f} s"


def _fall_names(bits: int) -> str:
    names = [n for b, n in ((FALL_CONTACT, "ground contact"), (FALL_LOW_BASE, "low base"), (FALL_NONFINITE, "non-finite"))
             if bits & b]
    return ", ".join(names) or "none"


def write_sim2sim_report(ev, info: dict, out_dir: str | Path) -> dict:
    """eval's reports (:func:`crossloco.evaluation.report.write_report`) plus ``sim2sim.json`` (the settings) and
    ``model.xml`` (the MJCF it ran) in ``out_dir``."""
    from crossloco.core.io import write_text_atomic
    from crossloco.evaluation.report import write_report

    out = Path(out_dir)
    summary = write_report(ev, out)
    info = dict(info)
    write_text_atomic(out / "model.xml", info.pop("xml"))
    write_text_atomic(out / "sim2sim.json", json.dumps(info, indent=2) + "\n")
    return summary

