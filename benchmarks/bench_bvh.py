"""Time crossloco.motion.bvh load + crossloco.motion.kinematics forward kinematics on one CPU core.

    python benchmarks/bench_bvh.py [FILE] [--repeat N]
    python benchmarks/bench_bvh.py --smoke     # the shipped walk clip, once: checks that it runs (CI)

Without FILE it uses the longest LaFAN1 clip in ../shared/data/lafan1 (obstacles1, 5391 frames).
Target: < 1 s for load + FK of a >= 5000-frame clip.
"""

from __future__ import annotations

import os

# one core: pin BLAS/OpenMP pools before NumPy is imported, and the process to one CPU
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SMOKE_CLIP = Path(__file__).resolve().parents[1] / "data" / "synthetic" / "walk.bvh"


def _frames_header(path: Path) -> int:
    with open(path, "rb") as fh:
        for line in fh:
            m = re.match(rb"\s*Frames:\s*(\d+)", line)
            if m:
                return int(m.group(1))
    return -1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--smoke", action="store_true", help=f"{SMOKE_CLIP.name} once, unless FILE is given")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be positive")
    if args.smoke:
        args.file, args.repeat = args.file or SMOKE_CLIP, 1

    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass

    from crossloco.core.progress import progress
    from crossloco.motion.bvh import load_bvh
    from crossloco.motion.kinematics import forward_kinematics

    path = args.file
    if path is None:
        clips = sorted((DATA / "lafan1").glob("*.bvh"))
        if not clips:
            print(f"no FILE given and no LaFAN1 clips under {DATA / 'lafan1'}", file=sys.stderr)
            return 2
        path = max(clips, key=_frames_header)

    load_t, fk_t = [], []
    for _ in progress(range(args.repeat), desc="load + FK", unit="run", quiet=args.quiet):
        t0 = time.perf_counter()
        m = load_bvh(path)
        t1 = time.perf_counter()
        forward_kinematics(m)
        t2 = time.perf_counter()
        load_t.append(t1 - t0)
        fk_t.append(t2 - t1)
    best = min(a + b for a, b in zip(load_t, fk_t))
    print(f"file      {path}")
    print(f"frames    {m.num_frames}  joints {m.num_joints}  channels/frame {sum(map(len, m.channels))}")
    print(f"load      {min(load_t):.3f} s (best of {len(load_t)})")
    print(f"fk        {min(fk_t):.3f} s")
    print(f"total     {best:.3f} s  ({m.num_frames / best:,.0f} frames/s, target < 1 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
