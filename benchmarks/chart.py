"""Where a training iteration's time goes, as a stacked bar per env count, from ``iteration`` benchmark files.

    python -m benchmarks.chart iteration.json [more.json ...] --out iteration.png

`python -m benchmarks iteration` draws it beside its own files (``<name>.png``).
The pieces of :mod:`benchmarks.iteration` are grouped into what bounds them: the physics substeps (the env
step less its own Warp kernels), the env step's reward/observation/termination kernels, policy and critic
inference, the mappers (r_cpd and their update), the motion library, the PPO update, and the rest of the
iteration (host: storage, statistics, launches). Several files merge, so that sizes measured in separate calls
share one chart; a size present in more than one file keeps its last row.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .iteration import (INFERENCE_PIECE, KERNELS_PIECE, MAPPER_PIECE, MOTION_PIECE, OTHER_PIECE, PPO_PIECE,
                        RCPD_PIECE, STEP_PIECE)

# category -> the iteration pieces it sums; before them, the env step split into its physics and its own kernels
SUMS = {"policy inference": [INFERENCE_PIECE], "mappers": [RCPD_PIECE, MAPPER_PIECE], "motion library": [MOTION_PIECE],
        "PPO update": [PPO_PIECE], "host, bookkeeping": [OTHER_PIECE]}
CATEGORIES = ["physics", "env kernels", *SUMS]


def shares(rows: list[dict]) -> dict[int, dict]:
    """{num_envs: {"iteration_ms", "env_steps_per_s", "peak_mem_bytes_per_env", "ms": {category: ms}}}.

    The category times are the pieces' own (timed alone); on one GPU the mapper update overlaps the next
    rollout, so they may add up to more than the iteration. ``rows`` are the ``rows`` of an iteration file.
    """
    by_size: dict[int, dict[str, dict]] = {}
    for r in rows:
        by_size.setdefault(int(r["num_envs"]), {})[r["piece"]] = r
    out = {}
    for n, pieces in sorted(by_size.items()):
        missing = {"iteration", STEP_PIECE, KERNELS_PIECE} - set(pieces)
        if missing:
            raise ValueError(f"{n} envs: no {', '.join(sorted(missing))} row")
        ms = {k: float(v["ms_per_iteration"]) for k, v in pieces.items()}
        kernels = min(ms[KERNELS_PIECE], ms[STEP_PIECE])
        cat = {"physics": ms[STEP_PIECE] - kernels, "env kernels": kernels,
               **{name: sum(ms.get(p, 0.0) for p in parts) for name, parts in SUMS.items()}}
        it = pieces["iteration"]
        out[n] = {"iteration_ms": ms["iteration"], "env_steps_per_s": it.get("env_steps_per_s"),
                  "peak_mem_bytes_per_env": it.get("peak_mem_bytes_per_env"), "ms": cat}
    return out


def read_rows(paths) -> tuple[list[dict], str]:
    """The rows of one or more iteration files (later files win per size) and a title from their devices."""
    merged: dict[int, list[dict]] = {}
    devices = []
    for p in paths:
        data = json.loads(Path(p).read_text())
        if data.get("benchmark") != "iteration":
            raise ValueError(f"{p}: not an iteration benchmark file (benchmark={data.get('benchmark')!r})")
        for n in {int(r["num_envs"]) for r in data["rows"]}:
            merged[n] = [r for r in data["rows"] if int(r["num_envs"]) == n]
        name = data.get("meta", {}).get("device_name")
        if name and name not in devices:
            devices.append(name)
    return [r for n in sorted(merged) for r in merged[n]], ", ".join(devices) or "unknown device"


def plot_shares(rows: list[dict], out: str | Path, title: str = "") -> Path:
    """A stacked bar per env count: each category's share of the summed pieces, labelled with env-steps/s and
    peak GPU memory per env; writes ``out`` atomically and returns it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crossloco.core.io import atomic_output

    table = shares(rows)
    sizes = list(table)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(sizes), 4.8), constrained_layout=True)
    bottom = [0.0] * len(sizes)
    x = range(len(sizes))
    for k, name in enumerate(CATEGORIES):
        pct = [100.0 * table[n]["ms"][name] / max(sum(table[n]["ms"].values()), 1e-12) for n in sizes]
        ax.bar(x, pct, bottom=bottom, width=0.6, label=name, color=plt.cm.tab10.colors[k])
        bottom = [b + p for b, p in zip(bottom, pct)]
    for i, n in enumerate(sizes):
        t = table[n]
        mem = t["peak_mem_bytes_per_env"]
        label = f"{t['env_steps_per_s'] / 1e6:.2f}M/s" if t["env_steps_per_s"] else ""
        if mem:
            label += f"\n{mem / 1024:.0f} KiB/env"
        ax.text(i, 101, label, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(list(x), [f"{n:,}" for n in sizes])
    ax.set_xlabel("envs")
    ax.set_ylabel("% of the iteration's timed pieces")
    ax.set_ylim(0, 118)
    ax.set_title(title or "training iteration", fontsize=10)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    out = Path(out)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.chart", description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help="iteration benchmark .json files (later files win per env count)")
    ap.add_argument("--out", required=True, help="the .png to write")
    ap.add_argument("--title", default="", help="chart title (default: the devices and sizes)")
    a = ap.parse_args(argv)
    try:
        rows, devices = read_rows(a.files)
        path = plot_shares(rows, a.out, a.title or f"training iteration on {devices}")
    except (OSError, ValueError, KeyError) as exc:
        print(f"benchmarks.chart: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
