"""One training iteration broken down: env physics + Warp kernels, policy inference, r_cpd, motion library,
PPO update, mapper update; ms, % of the iteration, and peak GPU memory per env.

The iteration itself (``Runner.run_iteration``: 24 policy steps per env, r_cpd, then both updates) is timed
whole, as the mean of ``CONSECUTIVE`` iterations run back to back (on one GPU each mapper update overlaps the
next rollout, as in training); each piece is then timed alone on the same runner, the same number of times it runs in an iteration, so
the pieces add up to about the whole ("other" is the rest: rollout bookkeeping, storage, statistics). The env
step is timed with the actions of the last rollout (zero actions would time the solver at rest).
One more row, not part of that sum, times the env step's own Warp kernels with the physics substeps removed.
"""

from __future__ import annotations

import time
from pathlib import Path

from .common import env_steps, machine_info, markdown_table, syncs, write_outputs

CONSECUTIVE = 4
# the pieces' names, as the .md and .json files hold them (benchmarks/chart.py groups them)
STEP_PIECE = "env step (physics + Warp reward/observation/termination kernels)"
INFERENCE_PIECE = "policy + critic inference"
RCPD_PIECE = "r_cpd (mappers, torch)"
MOTION_PIECE = "motion library (x_h, s_root, p_h kernels)"
PPO_PIECE = "PPO update"
MAPPER_PIECE = "mapper update"
OTHER_PIECE = "other (storage, statistics, bookkeeping)"
KERNELS_PIECE = "of the env step: its Warp kernels alone (physics removed)"
COLUMNS = ["num_envs", "piece", "ms_per_iteration", "percent", "env_steps_per_s", "peak_mem_bytes_per_env"]


def _timed(fn, sync, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_iteration(device: str, sizes: list[int], out_dir, name: str = "iteration", repeats: int = 3, log=print) -> dict:
    import torch
    import warp as wp

    from crossloco.learn.runner import Runner, make_config

    info = machine_info(device)
    _, tsync = syncs(device)
    rows = []
    for n in sizes:
        cuda = wp.get_device(device).is_cuda
        if cuda:
            torch.cuda.reset_peak_memory_stats()
        runner = Runner(make_config("crossloco", env__num_envs=n, env__device=device), f"/tmp/bench_iteration_{n}", log=lambda s: None)
        task = runner.task
        T = runner.cfg.ppo.num_steps_per_env
        obs = runner.run_iteration(task.observations())[1]  # warm-up: kernel loading, graph capture, allocator

        def iterations():
            """CONSECUTIVE iterations back to back, as in training: each one's mapper update may overlap the next
            one's rollout, and only the last one's is waited for alone."""
            o = task.observations()
            for _ in range(CONSECUTIVE):
                o = runner.run_iteration(o)[1]

        total = _timed(iterations, tsync, repeats) / CONSECUTIVE
        peak = None
        if cuda:
            peak = torch.cuda.max_memory_allocated() + int(getattr(wp, "get_mempool_used_mem_high", lambda d: 0)(device))
        env, motion, ppo, mappers = task.env, task.motion, runner.ppo, runner.mappers
        env_only = env_steps(env, ppo.storage.actions)  # the last rollout's actions: the physics as training asks it
        p_r, p_h = env.obs["p_r"].clone(), motion.reference(1)[1].clone()

        def inference():
            with torch.no_grad():
                for _ in range(T):
                    ppo.actor_critic.act_inference(obs)
                    ppo.actor_critic.evaluate(obs)

        def correspondence():
            for _ in range(T):
                mappers.correspondence_reward(p_h, p_r)  # the rollout scores T x N pairs at once; timed per step as before

        def env_kernels_only():
            """The env step with the physics substeps removed: what is left is its Warp kernels (targets,
            observations, contacts, rewards, terminations, resets), captured in a graph on CUDA like the real step."""
            solver_step, env.solver.step = env.solver.step, lambda *a, **k: None
            env.discard_graph()  # recapture without the physics (and again after, with it)
            try:
                return _timed(env_only, tsync, repeats)
            finally:
                env.solver.step = solver_step
                env.discard_graph()
                env.reset()

        def motion_lib():
            for _ in range(T):
                motion.features()
                motion.reference(1)

        def fill_storage():
            with torch.no_grad():
                ppo.storage.clear()
                for _ in range(T):
                    ppo.act(obs, obs)
                    ppo.process_env_step(torch.zeros(n, device=runner.device), torch.zeros(n, dtype=torch.bool, device=runner.device),
                                         torch.zeros(n, dtype=torch.bool, device=runner.device))
                ppo.compute_returns(obs)

        def ppo_update():
            fill_storage()
            ppo.update()

        t_fill = _timed(fill_storage, tsync, repeats)
        pieces = {
            STEP_PIECE: _timed(env_only, tsync, repeats),
            INFERENCE_PIECE: _timed(inference, tsync, repeats),
            RCPD_PIECE: _timed(correspondence, tsync, repeats),
            MOTION_PIECE: _timed(motion_lib, tsync, repeats),
            PPO_PIECE: max(_timed(ppo_update, tsync, repeats) - t_fill, 0.0),
            MAPPER_PIECE: _timed(lambda: runner.mapper_trainer.update(runner.pairs_h.view(-1, 23), runner.pairs_r.view(-1, 17)),
                                    tsync, repeats),
        }
        pieces[OTHER_PIECE] = max(total - sum(pieces.values()), 0.0)
        # a part of the env step, not added to the sum above: the step's own reward, observation and termination kernels
        kernels = env_kernels_only()
        for piece, t in [("iteration", total), *pieces.items(), (KERNELS_PIECE, kernels)]:
            rows.append({"num_envs": n, "piece": piece, "ms_per_iteration": 1e3 * t, "percent": 100.0 * t / total,
                         "env_steps_per_s": n * T / total if piece == "iteration" else None,
                         "peak_mem_bytes_per_env": (peak / n if peak else None) if piece == "iteration" else None})
        log(f"  {n} envs: iteration {1e3 * total:.0f} ms ({n * T / total:,.0f} env-steps/s)")
        del runner
    table = markdown_table(["envs", "piece", "ms / iteration", "%", "env-steps/s", "peak memory / env"],
                           [[r["num_envs"], r["piece"], r["ms_per_iteration"], r["percent"], r["env_steps_per_s"],
                             r["peak_mem_bytes_per_env"]] for r in rows])
    intro = [f"device: {info['device_name']} ({device}); versions: torch {info['torch']}, warp {info['warp']}; commit {info['git_commit']}",
             f"one iteration = 24 policy steps per env + r_cpd + PPO update + mapper update (crossloco preset, 3 x 512 networks), "
             f"mean of {CONSECUTIVE} back to back",
             f"best of {repeats}; each piece timed alone as often as it runs in an iteration; peak memory: torch + Warp mempool (CUDA)"]
    payload = {"benchmark": "iteration", "meta": {**info, "sizes": sizes, "repeats": repeats}, "columns": COLUMNS, "rows": rows}
    write_outputs(out_dir, name, f"Training iteration breakdown ({device})", intro, table, payload, log=log)
    from .chart import plot_shares

    plot_shares(rows, Path(out_dir) / f"{name}.png", f"training iteration on {info['device_name']}")
    return payload
