"""Where the held-out push row's drop in ACR and RTR comes from: the falls (a fallen episode's remaining planned
steps count 0) or the tracking of the episodes that stay up. For each run, draw 0 of `crossloco robustness`
(`heldout-perturbations/nominal` and `push-1.0`), the share of the planned steps the falls left unplayed, and the
change from nominal over all held-out episodes (weighted by planned steps, as the reports' means are) and over the
episodes upright in both conditions. Run from the repository
root:

    python docs/results/2026-12-23-augment-push15/push_cost.py > docs/results/2026-12-23-augment-push15/push_cost.md
"""

import csv
from pathlib import Path

RESULTS = Path(__file__).resolve().parent.parent
RUNS = {
    "augment_push15 (Aliengo shipped)": ["2026-12-23-augment-push15/augment_push15_s1", "2026-12-23-augment-push15/augment_push15_s2"],
    "all_push15 (Aliengo before)": ["2026-12-23-robust-2seeds/all_push15_s1", "2026-12-23-robust-2seeds/all_push15_s2"],
    "go2_all (Go2 shipped)": ["2026-12-23-robust-2seeds/go2_all_s1", "2026-12-23-robust-2seeds/go2_all_s2"],
}


def held_out(run: Path, condition: str) -> dict[tuple[str, str], dict]:
    with open(run / "heldout-perturbations" / condition / "per_clip.csv") as f:
        return {(r["clip"], r["start_s"]): r for r in csv.DictReader(f) if r["split"] == "held-out"}


def weighted(rows: list[dict], key: str) -> float:
    steps = [int(r["planned_steps"]) for r in rows]
    return sum(float(r[key]) * s for r, s in zip(rows, steps)) / sum(steps)


def main() -> None:
    print("| method | run | episodes | fallen under pushes | planned steps lost to the falls | ΔACR / ΔRTR, all "
          "| upright in both | ΔACR / ΔRTR, those |")
    print("|---|---|---|---|---|---|---|---|")
    for method, runs in RUNS.items():
        for name in runs:
            nominal, pushed = held_out(RESULTS / name, "nominal"), held_out(RESULTS / name, "push-1.0")
            keys = sorted(nominal)
            assert keys == sorted(pushed), f"{name}: the two conditions played different episodes"
            both = [k for k in keys if nominal[k]["upright"] == "1" and pushed[k]["upright"] == "1"]
            fallen = sum(pushed[k]["upright"] != "1" for k in keys)
            lost = sum(int(pushed[k]["planned_steps"]) - int(pushed[k]["steps"]) for k in keys) / sum(
                int(pushed[k]["planned_steps"]) for k in keys)
            d_all = [weighted([pushed[k] for k in keys], m) - weighted([nominal[k] for k in keys], m) for m in ("acr", "rtr")]
            d_up = [weighted([pushed[k] for k in both], m) - weighted([nominal[k] for k in both], m) for m in ("acr", "rtr")]
            print(f"| {method} | {Path(name).name} | {len(keys)} | {fallen} | {lost:.1%} | {d_all[0]:+.3f} / {d_all[1]:+.3f} "
                  f"| {len(both)} | {d_up[0]:+.3f} / {d_up[1]:+.3f} |")


if __name__ == "__main__":
    main()
