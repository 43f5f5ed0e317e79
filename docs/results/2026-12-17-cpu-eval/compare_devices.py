"""The same policy evaluated on the GPU and on the CPU: per-episode and per-split differences.

    python docs/results/2026-12-17-cpu-eval/compare_devices.py GPU_EVAL_DIR CPU_EVAL_DIR

Each folder is one `crossloco eval` output (per_clip.csv, metrics.json) of the same policy, clips and episodes.
"""

import csv
import json
import statistics
import sys
from pathlib import Path


def main(gpu: Path, cpu: Path) -> None:
    g = list(csv.DictReader(open(gpu / "per_clip.csv")))
    c = list(csv.DictReader(open(cpu / "per_clip.csv")))
    if [(r["clip"], r["start_s"]) for r in g] != [(r["clip"], r["start_s"]) for r in c]:
        sys.exit(f"{gpu} and {cpu} do not hold the same episodes")
    for key in ("acr", "rtr"):
        d = [abs(float(a[key]) - float(b[key])) for a, b in zip(g, c)]
        print(f"{key.upper()} per episode: max |GPU - CPU| {max(d):.4f}, mean {statistics.mean(d):.4f}")
    print(f"episodes: {len(g)}; upright differs in {sum(a['upright'] != b['upright'] for a, b in zip(g, c))}, "
          f"steps played differ in {sum(a['steps'] != b['steps'] for a, b in zip(g, c))}")
    G = json.loads((gpu / "metrics.json").read_text())["summary"]["splits"]
    C = json.loads((cpu / "metrics.json").read_text())["summary"]["splits"]
    for split in G:
        print(f"{split}: " + ", ".join(f"{k} {G[split][k]:.4f} / {C[split][k]:.4f}" for k in ("ACR", "RTR", "upright", "DIV")))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
