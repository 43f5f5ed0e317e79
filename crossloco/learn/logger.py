"""A training run's logs: ``metrics.csv`` (one row per iteration), TensorBoard events, optionally Weights & Biases,
and the console line.

TensorBoard and W&B get every metrics.csv column under rsl_rl's groups (:data:`TAG_GROUPS`: ``Loss/``,
``Policy/``, ``Perf/``, ``Episode/``, ``Reward/``), so a run's panels sit where an rsl_rl / Isaac Lab user looks
for them. A resumed run replays the iterations after its checkpoint; :meth:`RunLogger.truncate` first cuts
metrics.csv and the event files back to that iteration, so every iteration appears once in each (W&B keeps what
it was sent: there a replayed iteration appears twice).
"""

from __future__ import annotations

import csv
import math
import os
import secrets
import socket
import time
from pathlib import Path

from crossloco.core.io import atomic_output, writing
from crossloco.sim.reward_terms import NAMES as TERM_NAMES

from .run_folder import files_under, record_written

__all__ = ["METRICS", "EPISODE_STATS", "TAG_GROUPS", "TAGS", "LOGGERS", "LoggerUnavailable", "RunLogger",
           "episode_metrics", "progress_line"]

METRICS = (
    "iteration", "env_steps", "wall_s", "steps_per_s", "reward", *TERM_NAMES,  # the terms, unweighted, table order
    "acr", "rtr", "locomotion_distance", "episode_length_s", "episodes", "upright_rate", "loss_r2h", "loss_cycle",
    "value_loss", "surrogate_loss", "entropy", "approx_kl", "learning_rate", "action_std",
    "grad_norm_actor", "grad_norm_critic",
    "resets_nonfinite", "resets_contact", "resets_low_base", "resets_overflow", "resets_root_distance", "lost_steps",
    "solver_iteration_limits", "nonfinite_r_cpd", "t_rollout_s", "t_ppo_s", "t_mapper_s",
)  # fmt: skip


# TensorBoard / W&B groups of the metrics.csv columns (rsl_rl's names: Loss/ also holds the learning rate, Policy/
# the action noise, Perf/ throughput and timings; the reward terms and ACR/RTR, which are per-step reward means, under
# Reward/; episode ends and their causes under Episode/)
TAG_GROUPS = {
    "Loss": ("value_loss", "surrogate_loss", "entropy", "approx_kl", "learning_rate", "loss_r2h", "loss_cycle",
             "grad_norm_actor", "grad_norm_critic"),
    "Policy": ("action_std",),
    "Perf": ("env_steps", "wall_s", "steps_per_s", "t_rollout_s", "t_ppo_s", "t_mapper_s", "solver_iteration_limits",
             "nonfinite_r_cpd"),
    "Episode": ("episode_length_s", "episodes", "upright_rate", "locomotion_distance", "resets_nonfinite",
                "resets_contact", "resets_low_base", "resets_overflow", "resets_root_distance", "lost_steps"),
    "Reward": ("reward", *TERM_NAMES, "acr", "rtr"),
}  # fmt: skip
TAGS = {k: f"{group}/{k}" for group, keys in TAG_GROUPS.items() for k in keys}  # column -> tag
if sorted(TAGS) != sorted(METRICS[1:]):  # a new column must be given a group (the iteration is the step)
    raise ImportError(f"TAG_GROUPS does not cover metrics.csv exactly: {sorted(set(METRICS[1:]) ^ set(TAGS))}")

LOGGERS = ("tensorboard", "wandb")  # --logger: metrics.csv and TensorBoard always; wandb adds Weights & Biases


class LoggerUnavailable(RuntimeError):
    """The chosen logger's package is not installed."""


def wandb_module():
    """The ``wandb`` package, or :class:`LoggerUnavailable` with the line that says how to install it."""
    try:
        import wandb
    except ImportError:
        raise LoggerUnavailable("--logger wandb needs the wandb package: pip install -e '.[wandb]'") from None
    return wandb


# a rollout's episode sums (crossloco.learn.tally.Tally): episodes ended, their steps, falls among them, the lost steps
# (solver overflow or non-finite state: kept out of PPO and the mappers), and the planar distance of the base and of
# s̄_root over the locomotion steps (s̄_root moving >= LOCOMOTION_SPEED)
EPISODE_STATS = ("episodes", "episode_steps", "falls", "lost", "base_distance", "reference_distance")


def episode_metrics(e: dict[str, float], policy_dt: float) -> dict:
    """metrics.csv's episode columns from a rollout's episode sums ``e`` (:data:`EPISODE_STATS`, over every rank);
    NaN where no episode ended (no locomotion step: locomotion_distance)."""
    ended = e["episodes"]
    return {
        "locomotion_distance": e["base_distance"] / e["reference_distance"] if e["reference_distance"] > 0 else float("nan"),
        "episode_length_s": (e["episode_steps"] / ended * policy_dt) if ended else float("nan"),
        "episodes": int(ended), "upright_rate": (1.0 - e["falls"] / ended) if ended else float("nan"),
        "lost_steps": int(e["lost"]),
    }


class RunLogger:
    """``RunLogger(out_dir, log=print, logger="tensorboard", config=None)``: appends rows to ``out_dir/metrics.csv``
    and to TensorBoard (``out_dir/tensorboard``, if tensorboardX imports); with ``logger="wandb"`` to a Weights &
    Biases run too (files in ``out_dir/wandb``; project ``$WANDB_PROJECT``, default crossloco; ``config``: the run's
    config dict; a resumed run continues the same W&B run, its id kept in ``out_dir/wandb/run_id``). Use as a context
    manager, or call :meth:`close`."""

    def __init__(self, out_dir: str | Path, log=print, logger: str = "tensorboard", config: dict | None = None):
        if logger not in LOGGERS:
            raise ValueError(f"logger {logger!r}: choose one of {', '.join(LOGGERS)}")
        self.out, self.log, self.logger, self.config = Path(out_dir), log, logger, config
        self._events = None  # (path, tensorboardX RecordWriter) of this run's TensorBoard event file
        self._wandb = None
        self._wandb_before: set[str] = set()  # the files in wandb/ before this run's W&B run started

    def __enter__(self) -> "RunLogger":
        try:
            from tensorboardX.record_writer import RecordWriter
        except ImportError:  # pragma: no cover - a declared dependency
            self.log("tensorboardX not installed: no TensorBoard events")
        else:
            self._events = self._open_events(RecordWriter)
        if self.logger == "wandb":
            self._wandb = self._start_wandb()
        return self

    def _open_events(self, RecordWriter):
        """A new event file in ``tensorboard/``, written in this thread (tensorboardX's SummaryWriter writes from a
        thread of its own, where a full disk becomes tracebacks at exit instead of one error here)."""
        from tensorboardX.proto.event_pb2 import Event

        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"  # tensorboardX's, + pid
        path = self.out / "tensorboard" / name
        record_written(self.out, path)
        with writing(path):
            path.parent.mkdir(parents=True, exist_ok=True)
            events = RecordWriter(str(path))
            events.write(Event(wall_time=time.time(), file_version="brain.Event:2").SerializeToString())
            events.flush()
        return path, events

    def _start_wandb(self):
        wandb = wandb_module()
        folder = self.out / "wandb"
        self._wandb_before = set(files_under(self.out, "wandb"))
        folder.mkdir(parents=True, exist_ok=True)
        id_file = folder / "run_id"
        run_id = id_file.read_text().strip() if id_file.is_file() else secrets.token_hex(4)
        run = wandb.init(project=os.environ.get("WANDB_PROJECT", "crossloco"), name=self.out.name, id=run_id,
                         resume="allow", dir=str(self.out), config=self.config)
        record_written(self.out, id_file)
        id_file.write_text(run_id + "\n")
        # the iteration is the x axis of every panel: a resumed run's replayed iterations then need no step rewind
        run.define_metric("iteration")
        run.define_metric("*", step_metric="iteration")
        return run

    def __exit__(self, error, *_) -> None:
        try:
            self.close()
        except OSError:
            if error is None:
                raise
            # the error that stopped the run (a full disk, say) is the one to report, not its echo on closing

    def close(self) -> None:
        if self._events is not None:
            path, events = self._events
            self._events = None
            with writing(path):
                events.close()
        if self._wandb is not None:
            self._wandb.finish()
            self._wandb = None
            # W&B names its own files (a folder per run, logs, links): the ones that appeared are this run's
            new = set(files_under(self.out, "wandb")) - self._wandb_before
            record_written(self.out, *(self.out / f for f in new))

    def write(self, row: dict) -> None:
        """One iteration's row (keys of :data:`METRICS`; missing ones are left empty)."""
        path = self.out / "metrics.csv"
        new = not path.exists()
        if new:
            record_written(self.out, path)
        with writing(path), open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRICS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in METRICS})
        scalars = {TAGS[k]: v for k in METRICS[1:] if isinstance(v := row.get(k), (int, float)) and math.isfinite(v)}
        if self._events is not None:
            self._write_events(row["iteration"], scalars)
        if self._wandb is not None:
            self._wandb.log({"iteration": row["iteration"], **scalars})

    def _write_events(self, step: int, scalars: dict[str, float]) -> None:
        """One TensorBoard event holding the row's scalars, on disk before the next row."""
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.proto.summary_pb2 import Summary

        path, events = self._events
        values = [Summary.Value(tag=tag, simple_value=float(v)) for tag, v in scalars.items()]
        with writing(path):
            events.write(Event(wall_time=time.time(), step=step, summary=Summary(value=values)).SerializeToString())
            events.flush()

    def truncate(self, iteration: int) -> None:
        """Drop what was logged after ``iteration`` (the rows and events a killed run wrote after its last checkpoint)."""
        self._truncate_metrics(iteration)
        self._truncate_tensorboard(iteration)

    def _truncate_metrics(self, iteration: int) -> None:
        path = self.out / "metrics.csv"
        if not path.exists():
            return
        from .plots import metrics_rows

        keep = [r for r in metrics_rows(path) if int(r["iteration"]) <= iteration]
        with atomic_output(path) as tmp:
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=METRICS, extrasaction="ignore")
                w.writeheader()
                w.writerows(keep)

    def _truncate_tensorboard(self, iteration: int) -> None:
        """Each event file rewritten atomically with the records of steps <= ``iteration``, copied byte for byte."""
        folder = self.out / "tensorboard"
        if not folder.is_dir():
            return
        try:
            from tensorboardX.proto.event_pb2 import Event
        except ImportError:  # pragma: no cover - a declared dependency
            return
        for path in sorted(folder.glob("events.out.tfevents.*")):
            data, kept, pos, dropped = path.read_bytes(), [], 0, 0
            while pos + 12 <= len(data):  # TFRecord: u64 length, u32 crc, payload, u32 crc
                length = int.from_bytes(data[pos : pos + 8], "little")
                end = pos + 12 + length + 4
                if end > len(data):
                    break  # a record cut off by a kill: dropped with what follows
                if Event.FromString(data[pos + 12 : pos + 12 + length]).step <= iteration:
                    kept.append(data[pos:end])
                else:
                    dropped += 1
                pos = end
            if dropped or pos != len(data):
                with atomic_output(path) as tmp:
                    Path(tmp).write_bytes(b"".join(kept))


def progress_line(row: dict, total: int, eta: float, weights: dict[str, float]) -> str:
    """One console line per iteration. The reward is shown as its weighted terms (``weights``: term -> weight),
    which add up to it (per step, before ``ppo.reward_scale``); the episode figures read "-" until an episode
    has ended. "resets" counts the iteration's ended episodes, and of them the solver overflows and non-finite states."""
    eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) else "?"
    terms = " ".join(f"{k[2:]} {w * row[k]:+.3f}" for k, w in weights.items() if w != 0.0)
    ended = row["episodes"] > 0
    episodes = f"ep {row['episode_length_s']:.1f}s up {row['upright_rate']:.0%}" if ended else "ep - up -"
    resets = (f"resets {row['episodes']} (overflow {row.get('resets_overflow', 0)}, "
              f"non-finite {row.get('resets_nonfinite', 0)})")
    loco = f"{row['locomotion_distance']:.0%}" if math.isfinite(row["locomotion_distance"]) else "-"
    return (
        f"it {row['iteration']:>5d}/{total}  {row['steps_per_s']:>9,.0f} steps/s  "
        f"r {row['reward']:+.3f} = {terms}  {episodes}  {resets}  "
        f"ACR {row['acr']:.3f} RTR {row['rtr']:.3f} loco {loco}  map {row['loss_r2h']:.3f}/{row['loss_cycle']:.3f}  "
        f"kl {row['approx_kl']:.4f} lr {row['learning_rate']:.1e}  ETA {eta_s}"
    )
