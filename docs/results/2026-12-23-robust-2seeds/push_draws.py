"""The held-out push row (1 m/s every 2 s) of each policy over three draws of the push directions (`crossloco
robustness --seed 0/1/2`): 72 episodes per policy instead of 24. Run from the repository root:

    python docs/results/2026-12-23-robust-2seeds/push_draws.py > docs/results/2026-12-23-robust-2seeds/push_draws.md
    python docs/results/2026-12-23-robust-2seeds/push_draws.py METHOD=RUN_FOLDER,RUN_FOLDER ...   # other runs

A run folder holds `heldout-perturbations/` (draw 0) and `heldout-push-seed1/`, `heldout-push-seed2/`.
"""

import sys
from pathlib import Path

from crossloco.evaluation.robustness import load_report

HERE = Path(__file__).parent
SEED0 = {"all_s1": HERE.parent / "2026-12-23-robust-157m" / "all_s1" / "heldout-perturbations"}
POLICIES = {"all": ["all_s1", "all_s2"], "all_push15": ["all_push15_s1", "all_push15_s2"], "go2-all": ["go2_all_s1", "go2_all_s2"]}
POLICIES = {m: [HERE / r for r in runs] for m, runs in POLICIES.items()}


def row(folder: Path) -> tuple[dict, dict]:
    conditions = {c["name"]: c["splits"]["held-out"] for c in load_report(folder)["conditions"]}
    return conditions["push-1.0"], conditions["nominal"]


def main(argv: list[str]) -> None:
    policies = {a.split("=")[0]: [Path(r) for r in a.split("=")[1].split(",")] for a in argv} or POLICIES
    print("| method | run | upright, draw 0 / 1 / 2 | mean of draws | ACR (nominal) | RTR (nominal) |")
    print("|---|---|---|---|---|---|")
    for method, runs in policies.items():
        means = []
        for run in runs:
            folders = [SEED0.get(run.name, run / "heldout-perturbations"), run / "heldout-push-seed1", run / "heldout-push-seed2"]
            rows = [row(f) for f in folders]
            up = [r[0]["upright"] for r in rows]
            acr = sum(r[0]["ACR"] for r in rows) / 3
            rtr = sum(r[0]["RTR"] for r in rows) / 3
            means.append(sum(up) / 3)
            print(f"| {method} | {run.name} | {' / '.join(f'{u:.0%}' for u in up)} | {sum(up) / 3:.0%} | "
                  f"{acr:.3f} ({rows[0][1]['ACR']:.3f}) | {rtr:.3f} ({rows[0][1]['RTR']:.3f}) |")
        print(f"| {method} | both seeds | | **{sum(means) / len(means):.0%}** | | |")


if __name__ == "__main__":
    main(sys.argv[1:])
