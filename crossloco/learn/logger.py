"""A training run's logs: ``metrics.csv`` (one row per iteration), TensorBoard events and the console line.

A resumed run replays the iterations after its checkpoint; :meth:`RunLogger.truncate` first cuts metrics.csv
and the event files back to that iteration, so every iteration appears once in each.
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

from crossloco.core.io import atomic_output
from crossloco.sim.reward_terms import NAMES as TERM_NAMES

__all__ = ["METRICS", "EPISODE_STATS", "RunLogger", "episode_metrics", "progress_line"]

METRICS = (
    "iteration", "env_steps", "wall_s", "steps_per_s", "reward", *TERM_NAMES,  # the terms, unweighted, table order
    "acr", "rtr", "locomotion_distance", "episode_length_s", "episodes", "upright_rate", "loss_r2h", "loss_cycle",
    "value_loss", "surrogate_loss", "entropy", "approx_kl", "learning_rate", "action_std",
    "grad_norm_actor", "grad_norm_critic",
    "resets_nonfinite", "resets_contact", "resets_low_base", "resets_overflow", "resets_root_distance",
    "solver_iteration_limits", "nonfinite_r_cpd", "t_rollout_s", "t_ppo_s", "t_mapper_s",
)  # fmt: skip


# a rollout's episode sums (crossloco.learn.tally.Tally): episodes ended, their steps, falls among them, and the
# planar distance of the base and of s̄_root over the locomotion steps (s̄_root moving >= LOCOMOTION_SPEED)
EPISODE_STATS = ("episodes", "episode_steps", "falls", "base_distance", "reference_distance")


def episode_metrics(e: dict[str, float], policy_dt: float) -> dict:
    """metrics.csv's episode columns from a rollout's episode sums ``e`` (:data:`EPISODE_STATS`, over every rank);
    NaN where no episode ended (no locomotion step: locomotion_distance)."""
    ended = e["episodes"]
    return {
        "locomotion_distance": e["base_distance"] / e["reference_distance"] if e["reference_distance"] > 0 else float("nan"),
        "episode_length_s": (e["episode_steps"] / ended * policy_dt) if ended else float("nan"),
        "episodes": int(ended), "upright_rate": (1.0 - e["falls"] / ended) if ended else float("nan"),
    }


class RunLogger:
    """``RunLogger(out_dir, log=print)``: appends rows to ``out_dir/metrics.csv`` and to TensorBoard
    (``out_dir/tensorboard``, if tensorboardX imports). Use as a context manager, or call :meth:`close`."""

    def __init__(self, out_dir: str | Path, log=print):
        self.out, self.log = Path(out_dir), log
        self._writer = None

    def __enter__(self) -> "RunLogger":
        try:
            from tensorboardX import SummaryWriter
        except ImportError:  # pragma: no cover - a declared dependency
            self.log("tensorboardX not installed: no TensorBoard events")
        else:
            self._writer = SummaryWriter(str(self.out / "tensorboard"))
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def write(self, row: dict) -> None:
        """One iteration's row (keys of :data:`METRICS`; missing ones are left empty)."""
        path = self.out / "metrics.csv"
        new = not path.exists()
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRICS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in METRICS})
        if self._writer is not None:
            for k in METRICS[1:]:
                v = row.get(k)
                if isinstance(v, (int, float)) and math.isfinite(v):
                    self._writer.add_scalar(f"train/{k}", v, row["iteration"])

    def truncate(self, iteration: int) -> None:
        """Drop what was logged after ``iteration`` (the rows and events a killed run wrote after its last checkpoint)."""
        self._truncate_metrics(iteration)
        self._truncate_tensorboard(iteration)

    def _truncate_metrics(self, iteration: int) -> None:
        path = self.out / "metrics.csv"
        if not path.exists():
            return
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        keep = [r for r in rows if int(r["iteration"]) <= iteration]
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
    has ended."""
    eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) else "?"
    terms = " ".join(f"{k[2:]} {w * row[k]:+.3f}" for k, w in weights.items() if w != 0.0)
    ended = row["episodes"] > 0
    episodes = f"ep {row['episode_length_s']:.1f}s up {row['upright_rate']:.0%}" if ended else "ep - up -"
    loco = f"{row['locomotion_distance']:.0%}" if math.isfinite(row["locomotion_distance"]) else "-"
    return (
        f"it {row['iteration']:>5d}/{total}  {row['steps_per_s']:>9,.0f} steps/s  "
        f"r {row['reward']:+.3f} = {terms}  {episodes}  "
        f"ACR {row['acr']:.3f} RTR {row['rtr']:.3f} loco {loco}  map {row['loss_r2h']:.3f}/{row['loss_cycle']:.3f}  "
        f"kl {row['approx_kl']:.4f} lr {row['learning_rate']:.1e}  ETA {eta_s}"
    )
