"""Training curves of a run, from its ``metrics.csv`` (headless matplotlib)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

__all__ = ["read_metrics", "plot_training"]

PANELS = (
    ("ACR (mean r_cpd)", ("acr",)),
    ("RTR (mean r_root)", ("rtr",)),
    ("episode length [s]", ("episode_length_s",)),
    ("upright rate", ("upright_rate",)),
    ("mapper losses", ("loss_r2h", "loss_cycle")),
    ("reward per step", ("reward",)),
)


def read_metrics(run: str | Path) -> dict[str, list[float]]:
    path = Path(run) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no metrics (has the run finished an iteration?)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no rows")

    def num(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    return {k: [num(r[k]) for r in rows] for k in rows[0]}


def plot_training(run: str | Path, out: str | Path | None = None) -> Path:
    """Write ``training.png`` (or ``out``) with the main curves against env steps; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_output

    run = Path(run)
    m = read_metrics(run)
    x = [v / 1e6 for v in m["env_steps"]]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), constrained_layout=True)
    for ax, (title, keys) in zip(axes.flat, PANELS):
        for k in keys:
            ax.plot(x, m[k], label=k if len(keys) > 1 else None, lw=1.6)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env steps [M]", fontsize=8)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize=8)
    fig.suptitle(f"{run.name}: {int(m['iteration'][-1])} iterations, {m['wall_s'][-1] / 60:.1f} min", fontsize=11)
    out = Path(out) if out else run / "training.png"
    with atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out
