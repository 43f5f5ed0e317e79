"""24 env steps with zero actions against the same steps with the actions of the rollout just played (after one
training iteration), on the CPU: how much of a "bare physics" reference is the solver resting. Run from the
repository root: OMP_NUM_THREADS=2 PYTHONPATH=. python benchmarks/results/2026-12-23-cpu-physics-load/physics_load.py"""
import tempfile, time
from pathlib import Path
import torch
from crossloco.learn.runner import Runner, make_config
from benchmarks.rollout_ops import env_step_times
for n in (64, 256):
    cfg = make_config("crossloco", seed=1, env__num_envs=n, env__device="cpu")
    runner = Runner(cfg, Path(tempfile.mkdtemp()) / "run", log=lambda s: None)
    _, obs = runner.run_iteration(runner.task.observations())
    runner.ppo.storage.clear(); runner.rollout(obs)
    def best(fn, k=3):
        ts = []
        for _ in range(k):
            t = time.perf_counter(); fn(); ts.append(time.perf_counter() - t)
        return 1e3 * min(ts)
    t0 = time.perf_counter(); runner.ppo.storage.clear(); runner.rollout(obs); tr = 1e3*(time.perf_counter()-t0)
    still, moving = env_step_times(runner.task, runner.ppo.storage.actions, best)
    print(f"{n} envs CPU: rollout {tr:.0f} ms; 24 env steps: zero actions {still:.0f} ms, rollout's actions {moving:.0f} ms")
