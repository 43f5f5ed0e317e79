"""Deployable policies: the trained actor with its observation normaliser baked in, as TorchScript or ONNX.

The exported model maps ``obs`` float32 (batch, 235) = ``[s_r (47) | x_h (188)]`` (238 with ``e_root`` (3) for
a policy trained with ``env.observe_root_error``, and k x 47 more with the s_r of the last k steps for one trained
with ``env.s_r_history``: the controller keeps that history, crossloco/sim/history.py) to ``actions`` float32
(batch, 12), the policy mean (deterministic, what :meth:`ActorCritic.act_inference
<crossloco.learn.networks.ActorCritic.act_inference>` returns), with a dynamic batch dimension. The raw
observation goes in: the normaliser ``(obs - mean) / (std + eps)`` is part of the graph
(:meth:`EmpiricalNormalization.normalize <crossloco.learn.networks.EmpiricalNormalization.normalize>` itself,
traced). Beside the model, ``<out>.json`` tells a controller what it needs: the observation layout (names
and index ranges), the joint order, how actions become PD targets (``target = default_pose + action_scale
* clip(action, -action_clip, action_clip)``), the PD gains, the 50 Hz policy rate and where the weights
came from, and the robot (its name and description) it was trained on.

ONNX uses torch's TorchScript-based exporter (``dynamo=False``), which needs only the ``onnx`` package
(``pip install 'crossloco[export]'``); torch's default dynamo exporter would also need ``onnxscript``.
Every export is checked before it is kept: the written file is loaded back (``torch.jit.load``, or
``onnx.checker`` plus ``onnxruntime`` when installed) and compared with ``act_inference`` on random
observations. Files are written atomically: a failed export leaves neither the model nor its JSON.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

__all__ = [
    "FORMATS", "ExportError", "ExportResult", "DeployedPolicy", "export_policy", "infer_format",
    "observation_layout", "policy_metadata", "metadata_path",
]  # fmt: skip

FORMATS = ("onnx", "torchscript")
SUFFIX_FORMATS = {".onnx": "onnx", ".pt": "torchscript", ".ts": "torchscript", ".torchscript": "torchscript"}
METADATA_FORMAT = "crossloco-deployed-policy-1"
ONNX_OPSET = 17
VERIFY_BATCH = 64
VERIFY_TOL = 1e-4  # max |exported - act_inference| accepted at export time (observed: ~1e-6)
ONNX_INSTALL = "pip install 'crossloco[export]'  (or: pip install onnx)"


class ExportError(RuntimeError):
    """An export that cannot be done as asked (unknown format, missing package, failed check)."""


@dataclass
class ExportResult:
    model: Path
    metadata: Path
    format: str
    max_abs_diff: float  # exported vs act_inference on VERIFY_BATCH random observations
    checked_with: str


class DeployedPolicy(nn.Module):
    """raw obs (B, num_obs) -> policy mean (B, num_actions): the actor's normaliser, then its MLP."""

    def __init__(self, actor_critic):
        super().__init__()
        self.actor = copy.deepcopy(actor_critic.actor).float().eval()
        norm = actor_critic.obs_normalizer
        self.obs_normalizer = None if norm is None else copy.deepcopy(norm).float().eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.obs_normalizer is not None:
            obs = self.obs_normalizer.normalize(obs)
        return self.actor(obs)


def infer_format(out: str | Path, fmt: str | None = None) -> str:
    """``fmt`` if given (checked), else the format of ``out``'s suffix (.onnx, .pt/.ts)."""
    if fmt is not None:
        fmt = fmt.lower()
        if fmt not in FORMATS:
            raise ExportError(f"unknown format {fmt!r}; one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(out).suffix.lower()
    if suffix not in SUFFIX_FORMATS:
        raise ExportError(f"{out}: cannot tell the format from the suffix {suffix or '(none)'!r}; "
                          f"use .onnx / .pt / .ts or pass --format onnx|torchscript")
    return SUFFIX_FORMATS[suffix]


def metadata_path(out: str | Path) -> Path:
    """``<out>.json`` (``policy.onnx`` -> ``policy.onnx.json``)."""
    out = Path(out)
    return out.with_name(out.name + ".json")


def require_onnx():
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise ExportError(f"ONNX export needs the `onnx` package, which is not installed: {ONNX_INSTALL}") from None


def _part(parts: list, name: str, size: int, group: str, description: str, units: str, **extra) -> None:
    start = parts[-1]["stop"] if parts else 0
    parts.append({"name": name, "start": start, "stop": start + size, "size": size, "group": group,
                  "description": description, "units": units, **extra})


def observation_layout(future_offsets_s=(1 / 30, 2 / 30, 10 / 30, 30 / 30), root_error: bool = False,
                       joint_names=None, history: int = 0) -> dict:
    """The policy input of a robot with ``joint_names`` (None: the default robot's, ``EnvConfig.robot``): names
    and ``[start, stop)`` index ranges of the parts of ``s_r`` and ``x_h``, of ``e_root`` for a policy trained
    with ``env.observe_root_error`` (``root_error``) and of the s_r of the last ``history`` steps for one trained
    with ``env.s_r_history`` (crossloco/sim/history.py).

    Layouts from ``crossloco/sim/layout.py`` (``s_r``) and ``crossloco/motion/human.py`` /
    ``crossloco/kernels/motion.py`` (``x_h``); quaternions are xyzw, joints in ``joint_names`` order.
    """
    from crossloco.motion.human import FRAME_DIM, KEYPOINTS, P_H_DIM
    from crossloco.sim.layout import policy_input_dim, policy_input_groups, s_r_dim

    if joint_names is None:
        from crossloco.config import EnvConfig
        from crossloco.robot.embodiment import env_robot

        joint_names = env_robot(EnvConfig()).joint_names
    joints, nj = list(joint_names), len(joint_names)
    parts: list[dict] = []
    s = "s_r"
    _part(parts, "s_r.root_height", 1, s, "base (trunk origin) height above the ground", "m")
    _part(parts, "s_r.root_quat", 4, s, "base orientation with the heading (yaw) removed, xyzw, w >= 0", "1")
    _part(parts, "s_r.joint_pos", nj, s, "joint angles (absolute, not relative to default_pose)", "rad", joints=joints)
    _part(parts, "s_r.root_lin_vel", 3, s, "base (trunk origin) linear velocity in the heading frame", "m/s")
    _part(parts, "s_r.root_ang_vel", 3, s, "base angular velocity in the heading frame", "rad/s")
    _part(parts, "s_r.joint_vel", nj, s, "joint velocities", "rad/s", joints=joints)
    _part(parts, "s_r.prev_action", nj, s, "the previous policy action, after clipping (before action_scale)", "1",
          joints=joints)
    s_r_size = parts[-1]["stop"]
    kp = [f"{k}.{c}" for k in KEYPOINTS for c in "xyz"]
    for k, o in enumerate(future_offsets_s):
        g, t = f"x_h[{k}]", {"offset_s": float(o), "offset_frames_50hz": float(o) * 50.0}
        _part(parts, f"{g}.root_height", 1, "x_h", "human root (pelvis) height", "m", **t)
        _part(parts, f"{g}.root_quat", 4, "x_h", "human root orientation with the heading removed, xyzw, w >= 0",
              "1", **t)
        _part(parts, f"{g}.keypoint_pos", 3 * len(KEYPOINTS), "x_h",
              "keypoints relative to the human root, in the root's heading frame at that future frame", "m",
              components=kp, **t)
        _part(parts, f"{g}.root_lin_vel", 3, "x_h", "human root linear velocity in the current heading frame", "m/s",
              **t)
        _part(parts, f"{g}.root_ang_vel", 3, "x_h", "human root angular velocity in the current heading frame",
              "rad/s", **t)
        _part(parts, f"{g}.keypoint_vel", 3 * len(KEYPOINTS), "x_h",
              "keypoint velocities in the current heading frame", "m/s", components=kp, **t)
        assert parts[-1]["stop"] - s_r_size == (k + 1) * FRAME_DIM and P_H_DIM == 23
    x_h_stop = parts[-1]["stop"]
    if root_error:
        _part(parts, "e_root.position", 2, "e_root", "s̄_root's position relative to the base, in the base's heading frame",
              "m (robot scale)")
        _part(parts, "e_root.heading", 1, "e_root", "s̄_root's heading minus the base's, wrapped to [-pi, pi)", "rad")
    for k in range(history):
        _part(parts, f"s_r_history[{k}]", s_r_size, "s_r_history",
              f"s_r as the policy read it {k + 1} policy step(s) ago, the layout of s_r; at an episode's start, "
              "before that many steps, the first state's s_r", "as s_r", steps_ago=k + 1)
    size = parts[-1]["stop"]
    # the groups are the training input's own (crossloco.sim.layout); the parts above subdivide them
    x_h_dim = x_h_stop - s_r_size
    groups = {k: [g.start, g.stop] for k, g in policy_input_groups(x_h_dim, root_error, nj, history).items()}
    assert s_r_size == s_r_dim(nj) and size == policy_input_dim(x_h_dim, root_error, nj, history)
    return {
        "size": size,
        "groups": groups,
        "s_r_history": history,
        "x_h": {
            "future_offsets_s": [float(o) for o in future_offsets_s], "frame_size": FRAME_DIM,
            "keypoints": list(KEYPOINTS),
            "note": ("one frame per offset: the human clip (resampled to the 50 Hz policy rate) interpolated at "
                     "now + offset, held at the clip's last frame; p_h = root height, heading-free root quaternion, "
                     "6 keypoints (human metres, not retargeted); velocities world-frame rotated by minus the "
                     "current heading of the human's low-passed root trajectory"),
        },
        "parts": parts,
    }  # fmt: skip


def policy_metadata(cfg, num_obs: int, num_actions: int, source: dict, fmt: str) -> dict:
    """The JSON a controller reads beside the model (see the module docstring)."""
    from crossloco.robot.embodiment import env_robot

    env, robot = cfg.env, env_robot(cfg.env)
    layout = observation_layout(cfg.motion.future_offsets_s, env.observe_root_error, robot.joint_names, env.s_r_history)
    if layout["size"] != num_obs:
        raise ExportError(f"the actor takes {num_obs} observations but the layout of its config has {layout['size']}")
    return {
        "format": METADATA_FORMAT,
        "model": {"format": fmt, "input": {"name": "obs", "dtype": "float32", "shape": ["batch", num_obs]},
                  "output": {"name": "actions", "dtype": "float32", "shape": ["batch", num_actions]},
                  "note": "raw observations in (the normaliser is part of the model); the policy mean out"},
        "observation": layout,
        "robot": {"name": robot.name, "description": env.robot, "title": robot.description.title,
                  "spawn_height": float(robot.spawn_height)},
        "joint_names": list(robot.joint_names),
        "action": {
            "size": num_actions,
            "scale": float(robot.action_scale),
            "clip": float(env.action_clip),
            "default_pose": [float(v) for v in robot.default_pose],
            "target": "target_q = default_pose + scale * clip(action, -clip, clip)  (PD position target, rad)",
            "prev_action": "s_r.prev_action of the next step is clip(action, -clip, clip)",
        },
        "pd": {
            "kp": float(robot.kp),
            "kd": float(robot.kd),
            "units": ["N*m/rad", "N*m*s/rad"],
            "law": "tau = kp (target_q - q) - kd qd, clipped at the joints' effort limits",
            "from_asset": env.stiffness is None and env.damping is None,
        },
        "policy_dt": float(env.policy_dt),
        "policy_hz": float(1.0 / env.policy_dt),
        "sim": {"sim_dt": float(env.sim_dt), "decimation": int(env.decimation)},
        "source": source,
    }  # fmt: skip


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _source_info(path: Path) -> dict:
    from crossloco.learn import checkpoint

    given = Path(path)
    resolved = given / "checkpoints" / "last.pt" if given.is_dir() else given
    state = checkpoint.load(given)
    return {
        "path": str(given), "file": str(resolved.resolve()), "sha256": _sha256(resolved),
        "checkpoint_format": state.get("format"), "iteration": int(state.get("iteration", -1)),
        "env_steps": int(state.get("env_steps", -1)), "note": state.get("note", ""),
    }  # fmt: skip


def _file_mode(path: Path) -> None:
    """The mode a plain ``open(path, "w")`` would give (mkstemp's temp files are 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _write_torchscript(module: nn.Module, example: torch.Tensor, path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit's deprecation notice
        traced = torch.jit.trace(module, example, check_trace=False)
        torch.jit.save(traced, str(path))


def _write_onnx(module: nn.Module, example: torch.Tensor, path: Path, opset: int) -> None:
    require_onnx()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(
            module, (example,), str(path), dynamo=False, export_params=True, opset_version=opset,
            input_names=["obs"], output_names=["actions"], do_constant_folding=True,
            dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
        )  # fmt: skip


def load_exported(path: str | Path, fmt: str | None = None):
    """A callable ``f(obs: np.ndarray float32 (B, 238)) -> np.ndarray (B, 12)`` of an exported model, and what
    runs it (``torch.jit``, ``onnxruntime``); ``None`` for an ONNX file when onnxruntime is not installed."""
    import numpy as np

    fmt = infer_format(path, fmt)
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = torch.jit.load(str(path), map_location="cpu").eval()

        def run(obs):
            with torch.no_grad():
                return m(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()

        return run, "torch.jit"
    try:
        import onnxruntime as ort
    except ImportError:
        return None, None
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return (lambda obs: sess.run(["actions"], {"obs": np.asarray(obs, dtype=np.float32)})[0]), "onnxruntime"


def _verify(path: Path, fmt: str, actor_critic, num_obs: int) -> tuple[float, str]:
    """Max |exported - act_inference| on random observations (around the normaliser's statistics)."""
    g = torch.Generator().manual_seed(0)
    norm = actor_critic.obs_normalizer
    obs = torch.randn(VERIFY_BATCH, num_obs, generator=g)
    if norm is not None:
        obs = norm.mean + obs * norm.std
    with torch.no_grad():
        ref = actor_critic.act_inference(obs.float()).numpy()
    checked = []
    if fmt == "onnx":
        import onnx

        onnx.checker.check_model(onnx.load(str(path)))
        checked.append("onnx.checker")
    run, runner = load_exported(path, fmt)
    if run is None:
        return float("nan"), " + ".join(checked + ["not run (onnxruntime not installed)"])
    got = run(obs.numpy())
    if got.shape != ref.shape:
        raise ExportError(f"exported model returns shape {got.shape}, expected {ref.shape}")
    diff = float(abs(got - ref).max())
    if not diff <= VERIFY_TOL:
        raise ExportError(f"exported model differs from the policy by {diff:.3g} (> {VERIFY_TOL:g})")
    return diff, " + ".join(checked + [runner])


def export_policy(source: str | Path, out: str | Path, fmt: str | None = None, *, opset: int = ONNX_OPSET,
                  robot: str | None = None) -> ExportResult:
    """Export the actor of ``source`` (run folder, training checkpoint or policy file) to ``out`` and
    ``<out>.json``; ``fmt`` (onnx | torchscript) defaults to ``out``'s suffix. ``robot``: refuse a policy trained on
    another robot (:class:`crossloco.learn.checkpoint.CheckpointError`).

    Raises :class:`ExportError` (format, missing ``onnx``, failed check), ``FileNotFoundError`` /
    :class:`crossloco.learn.checkpoint.CheckpointError` (source) and ``OSError`` (writing); on any error neither
    file is written (an existing file at ``out`` is left as it was).
    """
    from crossloco.core.io import atomic_output
    from crossloco.learn.checkpoint import load_policy

    out = Path(out)
    fmt = infer_format(out, fmt)
    if fmt == "onnx":
        require_onnx()  # before the (slow) checkpoint load
    if out.is_dir():
        raise ExportError(f"{out}: is a folder; give a file name such as {out / ('policy.' + fmt.replace('torchscript', 'pt'))}")
    cfg, actor_critic, _ = load_policy(source, robot=robot)
    info = _source_info(Path(source))
    actor_critic = actor_critic.float().eval()
    num_obs = actor_critic.actor[0].in_features
    num_actions = actor_critic.actor[-1].out_features
    meta = policy_metadata(cfg, num_obs, num_actions, info, fmt)
    module = DeployedPolicy(actor_critic).eval()
    example = torch.zeros(2, num_obs)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with torch.no_grad(), atomic_output(out) as tmp:
            diff, checked = _write_checked(module, example, tmp, fmt, opset, actor_critic, meta, out)
    except OSError as e:
        raise ExportError(f"cannot write {out}: {e.strerror or e}") from None
    return ExportResult(out, metadata_path(out), fmt, diff, checked)


def _write_checked(module, example, tmp: Path, fmt: str, opset: int, actor_critic, meta: dict, out: Path):
    """Inside ``atomic_output(out)``: the model to ``tmp``, checked, then ``<out>.json`` (so the JSON lands
    before the model is renamed into place: a model file never lacks its JSON)."""
    from crossloco.core.io import write_text_atomic

    if fmt == "torchscript":
        _write_torchscript(module, example, tmp)
    else:
        _write_onnx(module, example, tmp, opset)
    diff, checked = _verify(tmp, fmt, actor_critic, example.shape[1])
    meta["model"]["file"] = out.name
    if fmt == "onnx":
        meta["model"]["onnx_opset"] = opset
    meta["model"]["check"] = {"batch": VERIFY_BATCH, "max_abs_diff": None if math.isnan(diff) else diff,
                              "checked_with": checked}
    _file_mode(tmp)
    _file_mode(write_text_atomic(metadata_path(out), json.dumps(meta, indent=2) + "\n"))
    return diff, checked
