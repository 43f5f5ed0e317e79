"""Checkpoint files: the runner's full training checkpoints and small policy files for evaluation and export.

A training checkpoint (``RUN/checkpoints/*.pt``, written by :class:`crossloco.learn.runner.Runner`) holds all
that resuming needs: networks, optimisers, normalisers, RNG states, env and motion-library state.
A policy file (``crossloco-policy-1``) keeps what using a trained policy needs: the config, the actor with
its observation normaliser, the mappers with their pose statistics (for ACR), and the ranges its training motions
cover (``motion_ranges``, for the fall diagnosis; files written before it have none), a few MB. Either records the
robot it was trained on in its config (``env.robot``); :func:`load_policy` refuses it for another robot.

Opening a file never runs code from it: :func:`load` unpickles with ``torch.load(weights_only=True)``, which
builds tensors, containers and plain Python values only, and allows beside them exactly what a training
checkpoint holds besides (NumPy's RNG state: a ``uint32`` array in ``np.random.get_state()``'s tuple), for that
load only. Any other object in a file (a class, a function such as ``os.system``) refuses the file with one line
naming it; nothing of it runs.
"""

from __future__ import annotations

import os
import pickle
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from crossloco.core.io import atomic_output, writing

__all__ = ["save", "load", "load_latest", "prune_checkpoints", "slim", "save_policy", "load_policy",
           "policy_from_state", "slim_checkpoint",
           "SlimResult", "CheckpointError"]

TRAINING_FORMAT = "crossloco-checkpoint-1"
POLICY_FORMAT = "crossloco-policy-1"


class CheckpointError(RuntimeError):
    pass


def _numpy_rng_globals() -> list:
    """What ``np.random.get_state()`` pickles besides plain values: its key array (``ndarray`` rebuilt by
    ``_reconstruct``, under either NumPy 1's or 2's module name) and the array's ``uint32`` dtype."""
    try:
        from numpy._core.multiarray import _reconstruct
    except ImportError:  # NumPy 1
        from numpy.core.multiarray import _reconstruct
    return [(_reconstruct, "numpy.core.multiarray._reconstruct"), (_reconstruct, "numpy._core.multiarray._reconstruct"),
            np.ndarray, np.dtype, type(np.dtype(np.uint32))]


def _why(exc: Exception) -> str:
    """One line for a file the loader could not read: the object a safe load refused, or the error's first line
    that says something (torch's weights-only errors open with a paragraph on its defaults)."""
    text = str(exc)
    found = re.search(r"GLOBAL ([\w.]+)", text) or re.search(r"but got <class '([^']+)'>", text)
    if isinstance(exc, pickle.UnpicklingError) and found:
        return (f"refused: it holds {found.group(1)}; crossloco opens only tensors, plain values and NumPy RNG state "
                "(any other pickled object can run code when loaded)")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    said = [line for line in lines if not line.startswith(("Weights only load failed", "Check the documentation"))]
    return f"cannot read checkpoint ({(said or lines or [type(exc).__name__])[0]})"


def save(state: dict, path: str | Path) -> Path:
    """``torch.save(state)`` to ``path``, atomically: the file is whole or not replaced. A full disk or a read-only
    folder raises :class:`crossloco.core.io.WriteError` naming ``path``, and an earlier file there stays."""
    path = Path(path)
    with writing(path), atomic_output(path) as tmp, open(tmp, "wb") as f:
        try:  # through a Python file, whose failed write is an OSError (torch's own file writer's is not)
            torch.save(state, f)
        except RuntimeError as exc:
            # torch's zip writer, closing after that failed write, reports only "unexpected pos ...": the write's
            # error is the one to tell
            if isinstance(exc.__context__, OSError):
                raise exc.__context__ from None
            raise
        f.flush()
        os.fsync(f.fileno())  # the data is on disk before the rename replaces the previous checkpoint
    return path


def _not_a_zip(path: Path) -> str | None:
    """What the file is if it does not start as a zip archive does (None if it does): a raw pickle, text, bytes."""
    with open(path, "rb") as f:
        head = f.read(512)
    if head.startswith(b"PK\x03\x04"):
        return None
    if head[:1] == b"\x80" or head[:1] in (b"(", b"]", b"}"):  # a pickle's protocol marker or a protocol-0 opening
        return "a raw pickle"
    if not head:
        return "an empty file"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 3:  # not merely a character cut at the end of the 512 bytes
            return "bytes of no known format"
    return "a text file"


def load(path: str | Path) -> dict:
    """A checkpoint or policy file (a run folder means its ``checkpoints/last.pt``), on the CPU. The load is safe
    (``weights_only=True``; module docstring): a file holding anything else raises :class:`CheckpointError` with
    one line naming the file and what it holds, and none of its code runs."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoints" / "last.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint")
    not_zip = _not_a_zip(path)
    if not_zip:  # torch.save writes a zip archive; anything else gets torch's "Please file an issue" text
        raise CheckpointError(f"{path}: not a policy file or checkpoint ({not_zip}, where torch.save writes a zip archive)")
    try:
        with torch.serialization.safe_globals(_numpy_rng_globals()):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a damaged, foreign or unsafe file: name it, in one line
        raise CheckpointError(f"{path}: {_why(e)}") from None
    if not isinstance(state, dict) or state.get("format") not in (TRAINING_FORMAT, POLICY_FORMAT):
        raise CheckpointError(f"{path}: not a crossloco checkpoint")
    _check_parts(path, state)
    return state


# what each kind of file must hold for anything to use it
REQUIRED = {TRAINING_FORMAT: ("config", "iteration", "ppo", "mappers"), POLICY_FORMAT: ("config", "actor", "mappers")}
REQUIRED_WEIGHTS = ("actor.0.weight", "log_std")  # the policy's input and output sizes are read from these


def _check_parts(path: Path, state: dict) -> None:
    """:class:`CheckpointError` naming ``path`` and what is wrong, for a file whose parts are missing, whose config
    does not pass the config's checks or names a robot this machine cannot load, or whose weights are not finite."""
    from crossloco.config import ConfigError, config_from_checkpoint
    from crossloco.robot.description import RobotError, load_robot

    kind = "training checkpoint" if state["format"] == TRAINING_FORMAT else "policy file"
    missing = [k for k in REQUIRED[state["format"]] if k not in state]
    if missing:
        raise CheckpointError(f"{path}: damaged {kind}: it has no {', '.join(missing)}")
    try:
        cfg = config_from_checkpoint(state)
    except ConfigError as exc:
        raise CheckpointError(f"{path}: damaged {kind}: its config is unusable ({exc})") from None
    try:
        load_robot(cfg.env.robot)
    except RobotError as exc:
        raise CheckpointError(f"{path}: its robot cannot be loaded here ({exc})") from None
    try:
        actor = state["actor"] if kind == "policy file" else state["ppo"]["actor_critic"]
        mappers = state["mappers"] if kind == "policy file" else state["mappers"]["mappers"]
        tables = {"actor": dict(actor), "mappers": dict(mappers)}
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{path}: damaged {kind}: its networks are not tables of weights") from None
    absent = [k for k in REQUIRED_WEIGHTS if k not in tables["actor"]]
    if absent:
        raise CheckpointError(f"{path}: damaged {kind}: its actor has no {', '.join(absent)}")
    for part, table in tables.items():
        for key, value in table.items():
            if not isinstance(value, torch.Tensor):
                raise CheckpointError(f"{path}: damaged {kind}: {part} {key} is {type(value).__name__}, not a tensor")
            if value.is_floating_point() and not bool(torch.isfinite(value).all()):
                bad = int((~torch.isfinite(value)).sum())
                raise CheckpointError(f"{path}: {part} weight {key} holds {bad} non-finite value{'s' if bad > 1 else ''} "
                                      f"(NaN or inf) of {value.numel()}: a diverged or damaged policy")


def _load_weights(path, module: torch.nn.Module, weights: dict, what: str, allow_missing: tuple[str, ...] = ()) -> None:
    """``module.load_state_dict(weights)`` with :class:`CheckpointError` naming ``path`` and the first weight whose
    shape is not the network's (the network is built from the file's config), or the weights missing or extra."""
    own = module.state_dict()
    for key, value in weights.items():
        if key in own and tuple(own[key].shape) != tuple(value.shape):
            raise CheckpointError(f"{path}: {what} weight {key} is {tuple(value.shape)} in the file, but the network of "
                                  f"its config needs {tuple(own[key].shape)}: the weights and the config do not match")
    missing = [k for k in own if k not in weights and not k.startswith(allow_missing)]
    unexpected = [k for k in weights if k not in own]
    if missing or unexpected:
        raise CheckpointError(f"{path}: {what} weights do not fit the network of its config "
                              f"({'missing ' + ', '.join(missing[:3]) if missing else ''}"
                              f"{'; ' if missing and unexpected else ''}{'unexpected ' + ', '.join(unexpected[:3]) if unexpected else ''})")
    module.load_state_dict(weights, strict=False)


def load_latest(run_dir: str | Path) -> tuple[Path, dict, list[str]]:
    """The newest intact training checkpoint of a run folder: ``checkpoints/last.pt``, else the ``ckpt_*.pt`` files,
    newest first (a run killed while its disk filled, or a file damaged later, must not lose the run). Returns
    ``(path, state, problems)``, one line in ``problems`` for each damaged file passed over; raises
    ``FileNotFoundError`` if the run has no checkpoint and :class:`CheckpointError` if none is intact."""
    folder = Path(run_dir) / "checkpoints"
    candidates = [folder / "last.pt", *sorted(folder.glob("ckpt_*.pt"), reverse=True)]
    candidates = [c for c in candidates if c.is_file()]
    if not candidates:
        raise FileNotFoundError(f"{folder}: no checkpoint to resume from")
    problems = []
    for path in candidates:
        try:
            state = load(path)
        except CheckpointError as exc:
            problems.append(str(exc))
            continue
        if state["format"] != TRAINING_FORMAT:
            problems.append(f"{path}: a policy file, not a training checkpoint")
            continue
        return path, state, problems
    raise CheckpointError(f"{folder}: no intact checkpoint ({'; '.join(problems)})")


def prune_checkpoints(folder: str | Path, keep_last: int) -> list[Path]:
    """Delete all but the ``keep_last`` (>= 1) newest ``ckpt_<iteration>.pt`` of a run's checkpoint folder; ``last.pt``
    (what ``--resume`` reads) and the other ranks' env files stay. Call it after the newest checkpoint is written
    (atomically), so a kill at any moment leaves an intact one. Returns the deleted paths."""
    if keep_last < 1:
        raise ValueError(f"keep_last {keep_last}: keep at least the newest checkpoint")
    numbered = [(int(p.stem[len("ckpt_"):]), p) for p in Path(folder).glob("ckpt_*.pt") if p.stem[len("ckpt_"):].isdigit()]
    doomed = [p for _, p in sorted(numbered)[:-keep_last]]
    for p in doomed:
        p.unlink(missing_ok=True)
    return doomed


def slim(state: dict, note: str = "") -> dict:
    """The policy file of a training checkpoint: config, actor (+ normaliser), mappers (+ statistics)."""
    if state["format"] == POLICY_FORMAT:
        return state
    ac = state["ppo"]["actor_critic"]
    actor = {k: v for k, v in ac.items() if not k.startswith(("critic.", "critic_obs_normalizer."))}
    return {
        "format": POLICY_FORMAT, "config": state["config"], "iteration": state["iteration"],
        "env_steps": state["env_steps"], "actor": actor, "mappers": state["mappers"]["mappers"], "note": note,
        **({"motion_ranges": state["motion_ranges"]} if "motion_ranges" in state else {}),
    }  # fmt: skip


def save_policy(state: dict, path: str | Path, note: str = "", half_weights: bool = False) -> Path:
    """Write the policy file of ``state``. ``half_weights`` stores the network weights as float16 (half the size;
    :func:`load_policy` casts them back to float32) and keeps the normaliser statistics in float32."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    policy = slim(state, note)
    if half_weights:
        def halve(sd):
            return {k: v.half() if v.is_floating_point() and "norm" not in k else v for k, v in sd.items()}

        policy = {**policy, "actor": halve(policy["actor"]), "mappers": halve(policy["mappers"])}
    return save(policy, path)


def load_policy(path: str | Path, device: str | torch.device = "cpu", robot: str | None = None):
    """``(cfg, actor_critic, mappers)`` from a run folder, training checkpoint or policy file; the
    actor-critic's critic is left untrained when the file has none (it is not needed to act). ``robot`` (a name or
    a description .toml): :class:`CheckpointError` "PATH was trained on aliengo, not go2" if the policy's robot
    is another one."""
    return policy_from_state(slim(load(path)), path, device, robot)


def policy_from_state(state: dict, path: str | Path, device: str | torch.device = "cpu", robot: str | None = None):
    """:func:`load_policy` of a policy file's ``state`` (:func:`slim`) already read from ``path``."""
    from crossloco.config import config_from_checkpoint
    from crossloco.robot.embodiment import RobotMismatch, check_robot

    from .mappers import Mappers
    from .networks import ActorCritic

    cfg = config_from_checkpoint(state)
    try:
        check_robot(path, cfg.env.robot, robot)
    except RobotMismatch as exc:
        raise CheckpointError(str(exc)) from None
    num_obs = state["actor"]["actor.0.weight"].shape[1]
    num_actions = state["actor"]["log_std"].shape[0]
    ac = ActorCritic(num_obs, num_obs, num_actions, cfg.network)
    _load_weights(path, ac, state["actor"], "actor", allow_missing=("critic.", "critic_obs_normalizer."))
    if "norm_r.mean" not in state["mappers"]:
        raise CheckpointError(f"{path}: damaged file: its mappers have no norm_r.mean")
    mappers = Mappers(cfg.network, robot_dim=state["mappers"]["norm_r.mean"].shape[-1],  # p_r's size: the robot's
                      pose_distance=cfg.mapper.pose_distance)
    _load_weights(path, mappers, state["mappers"], "mapper")
    return cfg, ac.to(device).eval(), mappers.to(device).eval()


@dataclass
class SlimResult:
    path: Path
    source_bytes: int
    bytes: int
    max_abs_diff: float  # mean action of the written file vs the source's, on SLIM_CHECK_BATCH observations


SLIM_CHECK_BATCH = 256


def slim_checkpoint(source: str | Path, out: str | Path, half_weights: bool = False, note: str = "") -> SlimResult:
    """Write the policy file of a training checkpoint (or a run folder's ``last.pt``) to ``out``
    (:func:`save_policy`), then load it back and compare its mean action with the source's on observations drawn
    from the policy's own normaliser statistics (mean + std x N(0, 1), seed 0). :class:`CheckpointError` for a file
    that is already a policy file."""
    source = Path(source)
    state = load(source)
    if state["format"] == POLICY_FORMAT:
        raise CheckpointError(f"{source}: already a policy file, nothing to slim")
    path = save_policy(state, out, note=note, half_weights=half_weights)
    _, before, _ = load_policy(source)
    _, after, _ = load_policy(path)
    norm = before.obs_normalizer
    g = torch.Generator().manual_seed(0)
    noise = torch.randn(SLIM_CHECK_BATCH, before.actor[0].in_features, generator=g)
    obs = noise if norm is None else norm.mean + norm.std * noise
    with torch.no_grad():
        diff = float((before.act_inference(obs) - after.act_inference(obs)).abs().max())
    file = source / "checkpoints" / "last.pt" if source.is_dir() else source
    return SlimResult(path, file.stat().st_size, path.stat().st_size, diff)
