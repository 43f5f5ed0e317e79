"""End-to-end training throughput as a machine-readable record: ``throughput.json``.

``python -m benchmarks.throughput --device cuda:0 --num-envs 16k,64k --motions CLIPS --out benchmarks/results/DATE-NAME``

Per env count, a real ``crossloco train`` run of the default preset on ``--motions`` (its own process, as a user
runs it) for ``--warmup`` + ``--iterations`` iterations, then the env's bare physics alone
(:func:`crossloco.sim.bench.bench`). One row per env count:

* ``end_to_end_steps_per_s``: the median over the iterations after the warm-up of metrics.csv's ``steps_per_s``
  (env steps of the iteration over its wall time: rollout, PPO update, mapper update, logging);
* ``physics_steps_per_s``: policy env-steps/s of the solver substeps alone, captured on CUDA;
* ``split_ms``: medians of the iteration's parts from metrics.csv (``t_rollout_s``, ``t_ppo_s``, ``t_mapper_s``;
  ``other`` the rest of the iteration's wall time);
* ``overflow_warnings``: the solver's "overflow - please increase" lines in the run's output; ``overflow_resets`` and
  ``lost_steps`` from metrics.csv; ``nonfinite_stops``: 1 if the run stopped on a non-finite learner.

The record also holds the card, the versions, the commit and the command (:func:`benchmarks.common.machine_info`).
Speed targets live in benchmarks/RESULTS.md beside the records, never in tests.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from .common import REPO, machine_info

OVERFLOW_LINE = "overflow - please increase"  # MuJoCo Warp prints it from its kernels; it is not raised


def _ints(s: str) -> list[int]:
    return [int(x[:-1]) * 1024 if x.lower().endswith("k") else int(x) for x in s.split(",") if x]


def training_row(num_envs: int, device: str, motions: str | None, iterations: int, warmup: int, run_dir: Path,
                 extra: tuple[str, ...] = ()) -> dict:
    """One env count's training figures (the module docstring), from a ``crossloco train`` process."""
    cmd = [sys.executable, "-m", "crossloco.cli.main", "train", "--device", device, "--num-envs", str(num_envs),
           "--iterations", str(warmup + iterations), "--save-interval", "1000000", "--out", str(run_dir), *extra]
    if motions:
        cmd += ["--motions", motions]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    output = proc.stdout + proc.stderr
    rows = list(csv.DictReader(open(run_dir / "metrics.csv"))) if (run_dir / "metrics.csv").is_file() else []
    timed = [r for r in rows if int(r["iteration"]) > warmup]
    med = lambda key: statistics.median(float(r[key]) for r in timed) if timed else None  # noqa: E731
    # an iteration's wall time: its env steps over its rate (metrics.csv keeps the rate, not the time)
    per_iteration = [(float(b["env_steps"]) - float(a["env_steps"])) / float(b["steps_per_s"])
                     for a, b in zip(rows, rows[1:]) if int(b["iteration"]) > warmup]
    split = None
    if timed and per_iteration:
        parts = {"rollout": med("t_rollout_s"), "ppo": med("t_ppo_s"), "mappers": med("t_mapper_s")}
        total = statistics.median(per_iteration)
        split = {k: 1e3 * v for k, v in parts.items()} | {"other": 1e3 * max(total - sum(parts.values()), 0.0),
                                                           "iteration": 1e3 * total}
    return {
        "num_envs": num_envs,
        "iterations_timed": len(timed),
        "end_to_end_steps_per_s": med("steps_per_s"),
        "split_ms": split,
        "overflow_warnings": output.count(OVERFLOW_LINE),
        "overflow_resets": int(sum(float(r.get("resets_overflow") or 0) for r in rows)),
        "lost_steps": int(sum(float(r.get("lost_steps") or 0) for r in rows)),
        "nonfinite_stops": int(proc.returncode != 0 and "non-finite" in output),
        "exit_code": proc.returncode,
    }


def throughput(device: str, sizes: list[int], motions: str | None, iterations: int = 20, warmup: int = 3,
               physics_steps: int = 100, out_dir: str | Path = "benchmarks/out", extra: tuple[str, ...] = (),
               log=print) -> Path:
    """Measure every size (training, then the bare physics) and write ``out_dir/throughput.json``; returns its path."""
    from crossloco.sim.bench import bench

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    info = machine_info(device)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            log(f"throughput: {n} envs, {warmup} + {iterations} training iterations ...")
            row = training_row(n, device, motions, iterations, warmup, Path(tmp) / f"run_{n}", extra)
            (phys,) = bench([n], device, physics_steps, warmup=10, log=lambda s: None)
            row["physics_steps_per_s"] = phys.physics_sps
            rows.append({"card": info["device_name"], **row})
            log(f"  {row['end_to_end_steps_per_s'] or float('nan'):,.0f} env-steps/s end to end, "
                f"{phys.physics_sps:,.0f} physics alone, {row['overflow_warnings']} overflow warnings")
    record = {"benchmark": "throughput", "meta": {**info, "motions": motions, "preset": "crossloco",
                                                  "iterations": iterations, "warmup": warmup}, "rows": rows}
    path = out / "throughput.json"
    path.write_text(json.dumps(record, indent=1) + "\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.throughput", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--num-envs", type=_ints, default=[16384], help="comma-separated env counts (e.g. 16k,64k)")
    ap.add_argument("--motions", default=None, help="the clips to train on (default: the shipped synthetic ones)")
    ap.add_argument("--iterations", type=int, default=20, help="timed iterations (after the warm-up)")
    ap.add_argument("--warmup", type=int, default=3, help="untimed iterations first (compilation, graph capture)")
    ap.add_argument("--out", default="benchmarks/out", help="folder for throughput.json")
    a = ap.parse_args(argv)
    print(throughput(a.device, a.num_envs, a.motions, a.iterations, a.warmup, out_dir=a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
