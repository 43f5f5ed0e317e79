"""The torch ops the rollout runs around each env step: what the CUDA graph holds besides the env's own work.

    python -m benchmarks.rollout_ops [--num-envs 16] [--preset crossloco] [--hidden 64,64]

One iteration warms the runner up, then torch's CPU profiler records one rollout (``Runner._rollout_steps``,
T policy steps) with the env step's Warp work left out of the count (it launches no torch ops). Prints the
top-level ``aten::`` ops per policy step, most frequent first; views (``select``, ``view``, ``slice``) launch no
kernel, the rest are one graph node each on CUDA.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.rollout_ops", description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--preset", default="crossloco")
    ap.add_argument("--hidden", default=None, help="hidden widths of every network, e.g. 64,64 (default: the preset's)")
    ap.add_argument("--top", type=int, default=25, help="ops to list")
    a = ap.parse_args(argv)
    from torch.profiler import ProfilerActivity, profile

    from crossloco.learn.runner import Runner, make_config

    nets = {}
    if a.hidden:
        widths = tuple(int(w) for w in a.hidden.split(","))
        nets = {f"network__{k}_hidden": widths for k in ("actor", "critic", "mapper")}
    cfg = make_config(a.preset, seed=1, env__num_envs=a.num_envs, env__device="cpu", **nets)
    runner = Runner(cfg, Path(tempfile.mkdtemp()) / "run", log=lambda s: None)
    _, obs = runner.run_iteration(runner.task.observations())  # warm-up: compilation, allocation, normaliser
    runner.ppo.storage.clear()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        runner._rollout_steps(obs)
    steps = cfg.ppo.num_steps_per_env
    ops = collections.Counter(e.name for e in prof.events() if e.name.startswith("aten::") and e.cpu_parent is None)
    print(f"{a.preset}, {a.num_envs} envs: {sum(ops.values()) / steps:.1f} top-level torch ops per policy step")
    for name, n in ops.most_common(a.top):
        print(f"{n / steps:7.1f}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
