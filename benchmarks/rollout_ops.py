"""The torch ops the rollout runs around each env step: what the CUDA graph holds besides the env's own work.

    python -m benchmarks.rollout_ops [--num-envs 16] [--preset crossloco] [--hidden 64,64]
    python -m benchmarks.rollout_ops --by-line                            # the kernels each line of the package launches
    python -m benchmarks.rollout_ops --device cuda:0 --num-envs 16384      # + where the rollout's device time goes

One iteration warms the runner up, then torch's CPU profiler records one rollout (``Runner._rollout_steps``,
T policy steps) with the env step's Warp work left out of the count (it launches no torch ops). Prints the
top-level ``aten::`` ops per policy step, most frequent first; views (``select``, ``view``, ``slice``) launch no
kernel, the rest are one graph node each on CUDA. ``--by-line`` counts the kernel-launching ops (torch's dispatcher,
views left out) by the line of ``crossloco/`` that called them: what a fusion would remove, where.

On CUDA it also times the rollout as training runs it (one CUDA graph) against T env steps alone (the env's own
graph), and sums the device time of one eager rollout's kernels, Warp's (physics and the env's kernels) apart from
torch's (policy, normalisers, sampling, storage, statistics), with torch's largest kernels. The rollout's time
above its env steps is given per torch kernel and per env: run two sizes to tell a cost per kernel (launch gaps:
fewer kernels pay) from a cost per env (memory traffic: less data per env pays).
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
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N (CUDA adds the device-time breakdown)")
    ap.add_argument("--repeats", type=int, default=5, help="timed rollouts on CUDA (the best is kept)")
    ap.add_argument("--by-line", action="store_true", help="also count the kernel-launching ops by the package line that called them")
    a = ap.parse_args(argv)
    from torch.profiler import ProfilerActivity, profile

    from crossloco.learn.runner import Runner, make_config

    nets = {}
    if a.hidden:
        widths = tuple(int(w) for w in a.hidden.split(","))
        nets = {f"network__{k}_hidden": widths for k in ("actor", "critic", "mapper")}
    cfg = make_config(a.preset, seed=1, env__num_envs=a.num_envs, env__device=a.device, **nets)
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
    if a.by_line:
        runner.ppo.storage.clear()
        lines = ops_by_line(lambda: runner._rollout_steps(obs))
        print(f"\n{sum(lines.values()) / steps:.1f} kernel-launching ops per policy step, by the line that called them:")
        for (where, names), n in lines.most_common(a.top):
            print(f"{n / steps:7.1f}  {where}  [{names}]")
    if runner.device.type == "cuda":
        _device_time(runner, obs, a.repeats, a.top)
    return 0


# ops that only re-describe a tensor's memory: no kernel, no graph node
VIEW_OPS = frozenset({"alias", "as_strided", "detach", "expand", "permute", "reshape", "select", "slice", "split", "squeeze",
                      "t", "transpose", "unbind", "unsqueeze", "view", "_unsafe_view"})


def ops_by_line(fn) -> collections.Counter:
    """Run ``fn`` and count the ops torch's dispatcher runs, views left out, by the innermost line of the package
    (``crossloco/...py:LINE``) on the Python stack when each ran: a Counter of (where, "op,op,...") -> count."""
    import traceback

    from torch.utils._python_dispatch import TorchDispatchMode

    import crossloco

    package = str(Path(crossloco.__file__).resolve().parent) + "/"  # the installed package, wherever this file is
    seen: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)

    class Count(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name = func.overloadpacket.__name__
            if name not in VIEW_OPS:
                frames = [f for f in traceback.extract_stack() if f.filename.startswith(package)]
                where = f"{frames[-1].filename[len(package):]}:{frames[-1].lineno}" if frames else "(outside crossloco/)"
                seen[where][name] += 1
            return func(*args, **(kwargs or {}))

    with Count():
        fn()
    return collections.Counter({(where, ",".join(ops)): sum(ops.values()) for where, ops in seen.items()})


def env_step_times(task, rollout_actions, best) -> tuple[float, float]:
    """T env steps alone, timed by ``best``, with zero actions and with the actions of the last rollout
    (``rollout_actions``: (T, N, A), the storage's; the latter is the physics a rollout compares with,
    :func:`benchmarks.common.env_steps`). The env is reset before each, for equal starts."""
    import torch

    from .common import env_steps

    task.env.reset()
    t_still = best(env_steps(task.env, torch.zeros_like(rollout_actions)))
    task.env.reset()
    t_moving = best(env_steps(task.env, rollout_actions))
    return t_still, t_moving


def is_warp_kernel(name: str) -> bool:
    """Warp names every kernel it compiles ``<function>_<hash>_cuda_kernel_forward`` (or ``_backward``)."""
    return "_cuda_kernel_" in name


def split_device_time(kernels) -> tuple[float, float, dict[str, float]]:
    """(Warp's device time, torch's, torch's by kernel name), in µs, of ``kernels``: (name, µs) pairs."""
    warp = torch_total = 0.0
    by_name: dict[str, float] = collections.defaultdict(float)
    for name, us in kernels:
        if is_warp_kernel(name):
            warp += us
        else:
            torch_total += us
            by_name[name] += us
    return warp, torch_total, dict(by_name)


def _device_time(runner, obs, repeats: int, top: int) -> None:
    import torch
    from torch.profiler import ProfilerActivity, profile

    from .common import syncs, time_call

    task, steps = runner.task, runner.cfg.ppo.num_steps_per_env
    _, sync = syncs(str(runner.device))

    def best(fn) -> float:  # ms, the fastest of the repeats after time_call's warm-up call
        return 1e3 * time_call(fn, sync, repeats, min_time=0.0)["time_min_s"]

    def rollout():
        runner.ppo.storage.clear()
        runner.rollout(obs)

    t_rollout = best(rollout)  # a CUDA graph replay after the warm-up call captures it (ppo.rollout_cuda_graph)
    t_still, t_env = env_step_times(task, runner.ppo.storage.actions, best)
    task.env.reset()
    runner.ppo.storage.clear()
    with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
        runner._rollout_steps(obs)  # eagerly: the same kernels as the graph, each visible to the profiler
        torch.cuda.synchronize()
    kernels = [(e.name, e.device_time) for e in prof.events() if e.device_type.name == "CUDA"]
    graphed = "a CUDA graph" if runner._rollout_graph.captured else "eager"
    print(f"\n{task.num_envs} envs on {torch.cuda.get_device_name(runner.device)}: the rollout ({steps} steps, {graphed}) "
          f"{t_rollout:.1f} ms; {steps} env steps alone {t_env:.1f} ms with the rollout's actions "
          f"(+{t_rollout - t_env:.1f} ms, {t_rollout / t_env - 1:+.1%}), {t_still:.1f} ms with zero actions")
    print(kernel_summary(kernels, t_rollout, t_env, steps, top, task.num_envs))


def kernel_summary(kernels, t_rollout_ms: float, t_env_ms: float, steps: int, top: int, num_envs: int) -> str:
    """The device-time lines of ``--device cuda``: Warp's and torch's kernel time in one eager rollout (``kernels``:
    (name, µs) pairs), the graphed rollout's time above its env steps per torch kernel and per env (run it at two
    sizes: a cost per kernel stays put as envs grow, a cost per env grows with them), and torch's ``top`` kernels by
    time."""
    warp, torch_us, by_name = split_device_time(kernels)
    n_torch = sum(1 for name, _ in kernels if not is_warp_kernel(name))
    extra_us = 1e3 * (t_rollout_ms - t_env_ms)
    lines = [f"device time of one eager rollout's kernels: Warp {warp / 1e3:.1f} ms, torch {torch_us / 1e3:.1f} ms "
             f"({len(kernels)} kernels)",
             f"the rollout's time above its env steps per torch kernel: {extra_us / max(n_torch, 1):.1f} µs "
             f"({n_torch} torch kernels per rollout, {n_torch / steps:.1f} per step; "
             f"{torch_us / max(n_torch, 1):.1f} µs of work each); per env: {extra_us / num_envs:.2f} µs"]
    lines += [f"{us / 1e3:8.2f} ms  {name[:100]}" for name, us in sorted(by_name.items(), key=lambda kv: -kv[1])[:top]]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
