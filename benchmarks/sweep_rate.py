"""The summed env-steps/s of training runs that ran side by side, over the time they all ran.

    python -m benchmarks.sweep_rate LAYOUT RUN_DIR...     # one line: the layout's summed rate

Summing each run's own mean rate overstates a layout whose runs did not all overlap: a run that starts late or
ends early (a slower start-up, graph capture) has some iterations alone on the card, fast, and they count as if
shared. Here each run's iterations are placed on one clock (its ``metrics.csv`` was last written when its last
iteration ended; ``wall_s`` gives the earlier ends relative to that), the window is from the latest run's end of
iteration ``skip`` to the earliest run's last end, and the figure is the env steps all runs made inside that window
(linear within an iteration) over its length.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from crossloco.learn.plots import read_metrics


def iteration_clock(metrics_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_end, env_steps) per iteration of one run, on the file system's clock: the file's last write is the last
    iteration's end, and ``wall_s`` (seconds since the run started) places the others before it."""
    cols = read_metrics(metrics_csv.parent)
    wall, steps = np.array(cols["wall_s"]), np.array(cols["env_steps"])
    return metrics_csv.stat().st_mtime - (wall[-1] - wall), steps


def summed_rate(runs: list[tuple[np.ndarray, np.ndarray]], skip: int = 3) -> tuple[float, float]:
    """(env-steps/s summed over ``runs``, window length in s) over the window in which every run is past its
    first ``skip`` iterations and none has finished. ``runs``: (t_end, env_steps) per iteration, as
    :func:`iteration_clock` gives; a run's time before its first iteration's end is not placed (start-up).
    (0.0, 0.0) when the runs share no such window."""
    if not runs or any(len(t) <= skip for t, _ in runs):
        return 0.0, 0.0
    t0 = max(t[max(skip, 1) - 1] for t, _ in runs)
    t1 = min(t[-1] for t, _ in runs)
    if t1 <= t0:
        return 0.0, 0.0
    inside = sum(np.interp(t1, t, s) - np.interp(t0, t, s) for t, s in runs)
    return float(inside / (t1 - t0)), float(t1 - t0)


def own_mean_rate(metrics_csv: Path, skip: int = 3) -> float | None:
    """A run's mean ``steps_per_s`` over its iterations after the first ``skip`` (None if it has no more)."""
    rates = read_metrics(metrics_csv.parent)["steps_per_s"][skip:]
    return float(np.mean(rates)) if rates else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sweep_rate", description=__doc__.splitlines()[0])
    ap.add_argument("layout", help="the layout's name, e.g. 15x4096")
    ap.add_argument("runs", nargs="+", type=Path, help="the runs' folders (each with its metrics.csv)")
    a = ap.parse_args(argv)
    layout, dirs = a.layout, a.runs
    found = [d / "metrics.csv" for d in dirs if (d / "metrics.csv").is_file()]
    rate, window = summed_rate([iteration_clock(f) for f in found])
    means = [m for m in map(own_mean_rate, found) if m is not None]
    print(f"{layout}: {len(found)}/{len(dirs)} runs, summed {rate:,.0f} env-steps/s over the {window:.1f} s all ran "
          f"(each run's own mean summed: {sum(means):,.0f}; per run {min(means, default=0):,.0f}-"
          f"{max(means, default=0):,.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
