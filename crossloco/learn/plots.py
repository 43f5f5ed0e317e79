"""Training curves of a run, from its ``metrics.csv`` (headless matplotlib)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from crossloco.core.words import count

__all__ = ["metrics_rows", "read_metrics", "plot_training"]

PANELS = (
    ("ACR (mean r_cpd)", ("acr",)),
    ("RTR (mean r_root), locomotion distance", ("rtr", "locomotion_distance")),
    ("episode length [s]", ("episode_length_s",)),
    ("upright rate", ("upright_rate",)),
    ("mapper losses", ("loss_r2h", "loss_cycle")),
    ("reward per step", ("reward",)),
)


def metrics_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a metrics.csv; a row whose iteration is no whole number (a line appended by hand, a damaged
    file) is a ValueError naming the file and line, which says what to do."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = []
        for row in reader:
            try:
                row["iteration"] = str(int(row.get("iteration")))
            except (TypeError, ValueError):
                raise ValueError(f"{path}: line {reader.line_num}: {str(row.get('iteration'))[:40]!r} is no iteration "
                                 "number; remove that line (the file is damaged) and try again") from None
            rows.append(row)
    return rows


def read_metrics(run: str | Path) -> dict[str, list[float]]:
    path = Path(run) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no metrics (has the run finished an iteration?)")
    rows = metrics_rows(path)
    if not rows:
        raise ValueError(f"{path}: no rows")

    def num(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    return {k: [num(r[k]) for r in rows] for k in rows[0]}


def plot_training(run: str | Path | list, out: str | Path | None = None, labels: list[str] | None = None) -> Path:
    """Write ``training.png`` (or ``out``) with the main curves against env steps; returns the path.

    ``run`` may be a list of run folders: their curves share the panels (one colour per run, named by
    ``labels`` or the folder names), as for comparing a method with its baselines; ``out`` is then required.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crossloco.core.io import atomic_output, writing

    from .run_folder import record_written

    runs = [Path(r) for r in run] if isinstance(run, (list, tuple)) else [Path(run)]
    if len(runs) > 1 and out is None:
        raise ValueError("several runs need an output path")
    labels = list(labels) if labels else [r.name for r in runs]
    if len(labels) != len(runs):
        raise ValueError(f"{count(len(labels), 'label')} for {count(len(runs), 'run')}")
    metrics = [read_metrics(r) for r in runs]
    colors = plt.cm.tab10.colors
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), constrained_layout=True)
    for ax, (title, keys) in zip(axes.flat, PANELS):
        for j, (m, name) in enumerate(zip(metrics, labels)):
            x = [v / 1e6 for v in m["env_steps"]]
            for k, (key, style) in enumerate(zip(keys, ("-", "--", ":"))):
                if key not in m:  # a metric newer than the run
                    continue
                label = " ".join(t for t in (name if len(runs) > 1 else "", key if len(keys) > 1 else "") if t)
                ax.plot(x, m[key], style, color=colors[(j if len(runs) > 1 else k) % len(colors)], label=label or None, lw=1.4)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env steps [M]", fontsize=8)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0] and (len(keys) > 1 or ax is axes.flat[0]):
            ax.legend(fontsize=7)
    if len(runs) == 1:
        m = metrics[0]
        fig.suptitle(f"{runs[0].name}: {count(int(m['iteration'][-1]), 'iteration')}, {m['wall_s'][-1] / 60:.1f} min", fontsize=11)
    else:
        fig.suptitle(", ".join(f"{n} {int(m['iteration'][-1])} it" for n, m in zip(labels, metrics)), fontsize=10)
    if out is None:  # the run's own file, which --overwrite may remove
        out = runs[0] / "training.png"
        record_written(runs[0], out)
    out = Path(out)
    with writing(out), atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out
