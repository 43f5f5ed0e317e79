"""Throughput of the environment step against the bare physics of the same model (``crossloco sim bench``).

For each env count: the full :meth:`QuadrupedEnv.step` (physics + observation, termination and reward
kernels + resets) with zero actions, the captured ``SolverMuJoCo`` substeps alone on the same model,
solver and standing start state, then the full step with uniform random actions in [-1, 1] (robots
stumble and fall, so contacts, solver work and resets grow). Rates are policy env-steps/s
(one = ``decimation`` physics steps of one robot) and physics steps/s (x decimation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch
import warp as wp

from crossloco.config import EnvConfig, override

from .env import QuadrupedEnv


@dataclass
class BenchRow:
    num_envs: int
    build_s: float
    zero_sps: float  # policy env-steps/s, zero actions
    random_sps: float  # policy env-steps/s, random actions
    physics_sps: float  # policy env-steps/s of the captured solver substeps alone
    resets_per_step: float  # with random actions
    overflows: int

    @property
    def ratio(self) -> float:
        """Full step (zero actions) over bare physics, both from the standing start state."""
        return self.zero_sps / self.physics_sps if self.physics_sps else float("nan")


def _sync(env: QuadrupedEnv) -> None:
    if env.device.is_cuda:
        torch.cuda.synchronize(env.torch_device)


def _timed(env: QuadrupedEnv, steps: int, fn) -> float:
    _sync(env)
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    _sync(env)
    return time.perf_counter() - t0


def bare_physics_rate(env: QuadrupedEnv, steps: int) -> float:
    """Policy env-steps/s of ``decimation`` solver substeps alone (captured on CUDA)."""
    cfg = env.cfg
    s0, s1 = env.state_0, env.state_1

    def substeps():
        a, b = s0, s1
        for _ in range(cfg.decimation):
            env.solver.step(a, b, env.control, None, cfg.sim_dt)
            a, b = b, a
        if a is not s0:  # odd substep count: keep s0 the current state
            s0.assign(a)

    with wp.ScopedDevice(env.device):
        substeps()  # loads modules before capture
        run = substeps
        if env.device.is_cuda:
            with wp.ScopedCapture() as cap:
                substeps()
            run = lambda: wp.capture_launch(cap.graph)  # noqa: E731
        run()
        dt = _timed(env, steps, run)  # torch's device sync also waits for Warp's stream
    env.reset()
    return env.num_envs * steps / dt


def bench(num_envs: list[int], device: str, steps: int, warmup: int, cfg: EnvConfig | None = None, log=print) -> list[BenchRow]:
    rows = []
    for n in num_envs:
        c = override(cfg or EnvConfig(), num_envs=n, device=device)
        t0 = time.perf_counter()
        env = QuadrupedEnv(cfg=c)
        zeros = torch.zeros(n, env.num_joints, device=env.torch_device)
        for _ in range(warmup):
            env.step(zeros)
        _sync(env)
        build = time.perf_counter() - t0
        t_zero = _timed(env, steps, lambda: env.step(zeros))
        env.reset()
        phys = bare_physics_rate(env, steps)  # same standing state and default targets as the zero-action run
        gen = torch.Generator(device=env.torch_device).manual_seed(0)
        rand = torch.empty(n, env.num_joints, device=env.torch_device)
        before = env.counts()
        t_rand = _timed(env, steps, lambda: env.step(rand.uniform_(-1.0, 1.0, generator=gen)))
        after = env.counts()
        row = BenchRow(
            num_envs=n,
            build_s=build,
            zero_sps=n * steps / t_zero,
            random_sps=n * steps / t_rand,
            physics_sps=phys,
            resets_per_step=(after["resets"] - before["resets"]) / steps,
            overflows=after["overflow"],
        )
        log(format_row(row, c.decimation))
        rows.append(row)
        del env
    return rows


HEADER = (
    "| envs | step, zero actions | bare physics | step / physics | step, random actions | physics steps/s (random) "
    "| resets/step | overflows | build+warmup s |\n|---|---|---|---|---|---|---|---|---|"
)


def _m(x: float) -> str:
    return f"{x / 1e6:.2f}M" if x >= 1e5 else f"{x / 1e3:.1f}k"


def format_row(r: BenchRow, decimation: int) -> str:
    return (
        f"| {r.num_envs:,} | {_m(r.zero_sps)} | {_m(r.physics_sps)} | {r.ratio:.0%} | {_m(r.random_sps)} "
        f"| {_m(r.random_sps * decimation)} | {r.resets_per_step:.2f} | {r.overflows} | {r.build_s:.1f} |"
    )
