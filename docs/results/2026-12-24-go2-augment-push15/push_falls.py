"""The Go2's falls under 1 m/s pushes every 2 s, its file's recipe (`go2_all`) against the Aliengo's recipe
(`go2_augment_push15`): how soon after the last push each fall came, and to which side of the base it kicked, on the
held-out clips over three draws and on the unseen LaFAN1 clips (one draw). The table is
`../2026-12-24-push-row/push_falls.py`'s. Run from the repository root:

    python docs/results/2026-12-24-go2-augment-push15/push_falls.py > docs/results/2026-12-24-go2-augment-push15/push_falls.md
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PUSH_ROW = HERE.parent / "2026-12-24-push-row"
sys.path.insert(0, str(PUSH_ROW))
from push_falls import table  # noqa: E402

RUNS = {"go2_all (Go2 file until now)": [(f"go2_all_s{s}", PUSH_ROW / f"go2_all_s{s}",
                                          PUSH_ROW / "unseen-lafan1" / f"go2_all_s{s}") for s in (1, 2)],
        "go2_augment_push15": [(f"go2_augment_push15_s{s}", HERE / f"go2_augment_push15_s{s}" / "heldout-perturbations",
                                HERE / f"go2_augment_push15_s{s}" / "unseen-lafan1") for s in (1, 2)]}

if __name__ == "__main__":
    print(table(RUNS))
