"""The training runner: Algorithm 1 of CrossLoco as a loop over iterations.

One iteration::

    rollout: for t in 1..T (24 steps per env, no grad)
        a ~ pi(a | s_r, x_h)                                  policy on [s_r (47) | x_h (188) | e_root (3)]
        obs, r, done, extras = task.step(a)                   env terms (r_root, r_tor, r_lim), resets
        store the transition and the step's pair (p_h, p_r)   p_r before any reset
    r_cpd = exp(-e_r2h - e_cycle) of the T x N pairs           one batched call, the current mappers (Eq. 8)
    stored rewards += w_cpd r_cpd; GAE returns
    PPO update (clipped surrogate, adaptive KL)
    mapper update on the pairs, minimising L_r2r              on CUDA: its own stream, beside the next rollout

The rollout of iteration k+1 is scored with the mappers fitted at k, as in Algorithm 1; on one GPU the mapper
update of k runs on a second CUDA stream while the rollout of k+1 runs, and r_cpd of k+1 waits for it, and the
rollout's T steps are one CUDA graph after the first iteration (``ppo.rollout_cuda_graph``; crossloco/learn/cuda_graph.py).

Presets (see :data:`PRESETS`) change the config only. Everything needed to continue a run exactly —
networks, optimisers, normalisers, RNG states, the env's physical state and each env's place in its
clip — goes into the checkpoint, so ``--resume`` reproduces the iterations an uninterrupted run would.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import random
import time
from pathlib import Path

import numpy as np
import torch

from crossloco.config import PRESETS, TrainConfig, config_from_checkpoint, config_to_dict, make_config
from crossloco.core import distributed as dist
from crossloco.core.io import write_text_atomic
from crossloco.motion.clips import TRAIN, resolve_split
from crossloco.motion.coverage import training_ranges
from crossloco.motion.human import P_H_DIM
from crossloco.sim import reward_terms
from crossloco.sim.task import CrossLocoTask

from .cuda_graph import GraphedStep, graphs_usable
from .checkpoint import CheckpointError, load as load_checkpoint, load_latest, prune_checkpoints, slim
from .checkpoint import save as save_checkpoint
from .logger import EPISODE_STATS, METRICS, RunLogger, episode_metrics, progress_line
from .mappers import MapperTrainer, Mappers, score_pairs
from .networks import ActorCritic
from .ppo import PPO
from .rollout_log import RolloutLog
from .storage import stand_ins
from .run_folder import RunLock, record_written
from .tally import Tally

__all__ = ["PRESETS", "METRICS", "make_config", "resolve_config", "Runner", "TrainingError", "CheckpointError", "load_checkpoint",
           "config_from_checkpoint", "seed_all", "seconds_left"]


class TrainingError(RuntimeError):
    pass


def resolve_config(cfg: TrainConfig) -> TrainConfig:
    """The run's whole config before anything is built: ``cfg`` (preset, overrides and robot applied,
    :func:`crossloco.config.make_config`) with the clip split it trains on (``motion.train_clips``,
    :func:`crossloco.motion.clips.resolve_split`), which config.json and every checkpoint record. A new config;
    ``cfg`` is not changed."""
    return dataclasses.replace(cfg, motion=resolve_split(cfg.motion))


def seconds_left(deadline: float | None) -> float | None:
    """:meth:`Runner.learn`'s ``max_seconds`` from a ``time.monotonic()`` deadline (None: no limit); at least one
    iteration runs, however late."""
    return None if deadline is None else max(deadline - time.monotonic(), 1e-3)


def seed_all(seed: int) -> None:
    """Python's, NumPy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


@contextlib.contextmanager
def _rng_kept(device: torch.device):
    """Python's, NumPy's and torch's (and the device's) generator states as they were on entry, restored on exit."""
    states = random.getstate(), np.random.get_state(), torch.get_rng_state()
    cuda = torch.cuda.get_rng_state(device) if device.type == "cuda" else None
    try:
        yield
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.set_rng_state(states[2])
        if cuda is not None:
            torch.cuda.set_rng_state(cuda, device)


@contextlib.contextmanager
def _failures_said(failures: dict[str, int], log):
    """On leaving (a stop included): one line if any world's physics failed, from ``failures``, the sums of the rows'
    resets_overflow, resets_nonfinite and lost_steps."""
    try:
        yield
    finally:
        if any(failures.values()):
            log(f"physics failures: {failures['resets_overflow']} world resets after a solver overflow, "
                f"{failures['resets_nonfinite']} after a non-finite state; their {failures['lost_steps']} steps were "
                "kept out of PPO and the mappers (metrics.csv: resets_overflow, resets_nonfinite, lost_steps)")


class Runner:
    """``Runner(cfg, out_dir)`` builds the task, policy, PPO and mappers from ``cfg`` resolved
    (:func:`resolve_config`; ``self.cfg``, which every part reads and none writes); :meth:`learn` trains. A ``task``
    given must be built from that config."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, log=print, task: CrossLocoTask | None = None):
        self.rank, self.world = dist.rank(), dist.world_size()
        self.log = log if self.rank == 0 else (lambda s: None)
        self.out = Path(out_dir)
        self.ckpt_dir = self.out / "checkpoints"
        seed_all(cfg.seed)
        if cfg.tf32 and torch.cuda.is_available():
            torch.backends.cuda.matmul.allow_tf32 = True
            torch.backends.cudnn.allow_tf32 = True
        self.cfg = cfg = resolve_config(cfg)  # with the split it trains on
        self.task = task or CrossLocoTask(cfg, part=TRAIN)
        motion = self.task.motion  # what it trains on, recorded with the policy for the fall diagnosis
        self.motion_ranges = training_ranges(motion.clips, motion.splits or [TRAIN] * motion.num_clips)
        self.device, n, num_obs = self.task.device, self.task.num_envs, self.task.num_obs
        num_critic = self.task.num_critic_obs
        self.policy = ActorCritic(num_obs, num_critic, self.task.num_actions, cfg.network).to(self.device)
        self.ppo = PPO(self.policy, cfg.ppo, n, num_obs, num_critic, self.task.num_actions, self.device)
        self.mappers = Mappers(cfg.network, robot_dim=self.task.env.p_r_dim, pose_distance=cfg.mapper.pose_distance).to(self.device)
        self.mapper_trainer = MapperTrainer(self.mappers, cfg.mapper)
        if self.world > 1:
            dist.broadcast_module(self.policy)
            dist.broadcast_module(self.mappers)
            torch.manual_seed(cfg.seed + 1000 * self.rank)  # each rank explores with its own action noise
        T = cfg.ppo.num_steps_per_env
        self.pairs_h = torch.zeros(T, n, P_H_DIM, device=self.device)  # (p_h, p_r) of the iteration: r_cpd and L_r2r
        self.pairs_r = torch.zeros(T, n, self.task.env.p_r_dim, device=self.device)
        # the mapper update on a stream of its own (one process: NCCL collectives must not race across streams)
        overlap = cfg.mapper.overlap_rollout and self.device.type == "cuda" and self.world == 1
        self._mapper_stream = torch.cuda.Stream(self.device) if overlap else None
        self._mapper_losses: torch.Tensor | None = None  # (2,) of the update in flight
        self.reward_weights = reward_terms.weights(cfg.env.reward)  # term -> weight
        self.iteration = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.init_source: str | None = None  # the checkpoint whose weights started this run (init_from)
        self.ep_len = torch.zeros(n, device=self.device)  # steps of each env's running episode
        self._log = RolloutLog(("reward", *reward_terms.NAMES), cfg.ppo.num_steps_per_env, n, self.device)
        # the rollout as one CUDA graph; the motion library draws the clips of the episodes that start
        self._rollout_graph = GraphedStep(self._rollout_steps, graphs_usable(cfg.ppo.rollout_cuda_graph, self.device),
                                          warmup=1, name="rollout", config_key="ppo.rollout_cuda_graph",
                                          generators=(self.task.motion.generator,))

    # ------------------------------------------------------------------ training
    def learn(self, num_iterations: int, save_interval: int | None = None, max_seconds: float | None = None,
              bar=None, keep_last: int | None = None, logger: str = "tensorboard", lock: bool = True,
              preview: tuple | None = None) -> dict:
        """Run iterations until ``self.iteration == num_iterations`` (or, with ``max_seconds``, until the
        first iteration that ends past that wall time); checkpoint every ``save_interval`` and at the end, keeping
        the ``keep_last`` newest ``ckpt_*.pt`` (None: all) besides ``last.pt``. ``bar``: a
        :func:`crossloco.core.progress.progress` bar advanced once per iteration (the log lines go through it).
        ``logger``: :data:`crossloco.learn.logger.LOGGERS`. Rank 0 holds the run folder's lock
        (:class:`~crossloco.learn.run_folder.RunLock`) throughout unless ``lock`` is False (a parent process holds
        it). ``preview``: ``(interval, fn)``, ``fn(runner)`` called on rank 0 after every ``interval``-th iteration
        (``crossloco.export.previews.TrainingPreviews``), with the RNG states kept across it so that it cannot change
        the training. Returns the last metrics row (None when the run is already at ``num_iterations``)."""
        with RunLock(self.out) if lock and self.rank == 0 else contextlib.nullcontext():
            return self._learn(num_iterations, save_interval, max_seconds, bar, keep_last, logger, preview)

    def _learn(self, num_iterations, save_interval, max_seconds, bar, keep_last, logger_name, preview) -> dict:
        from crossloco.core.progress import first_run_note

        log = bar.write if bar is not None else self.log
        save_interval = save_interval or self.cfg.save_interval
        self.out.mkdir(parents=True, exist_ok=True)
        self.ckpt_dir.mkdir(exist_ok=True)
        if self.rank == 0:  # one process logs and writes
            record_written(self.out, self.out / "config.json")
            write_text_atomic(self.out / "config.json", json.dumps(config_to_dict(self.cfg), indent=2) + "\n")
        start_iter, t0 = self.iteration, time.time()
        pending: dict | None = None  # the last row, while its (overlapped) mapper update may still run
        row: dict | None = None
        failures = dict.fromkeys(("resets_overflow", "resets_nonfinite", "lost_steps"), 0)  # over the reported rows

        def report(row: dict) -> None:
            self._finish_row(row)
            for k in failures:
                failures[k] += row[k]
            eta = (time.time() - t0) / (row["iteration"] - start_iter) * (num_iterations - row["iteration"])
            if logger is not None:
                logger.write(row)
                log(progress_line(row, num_iterations, eta, self.reward_weights))
                if bar is not None:
                    bar.update()

        obs = self.task.observations()
        run_logger = RunLogger(self.out, self.log, logger_name, config_to_dict(self.cfg)) if self.rank == 0 else None
        with run_logger or contextlib.nullcontext() as logger, _failures_said(failures, log):
            while self.iteration < num_iterations:
                first = self.iteration == start_iter  # the first one compiles the step's kernels on a cold cache
                with first_run_note(quiet=not first or bar is None or bool(bar.disable) or self.rank > 0):
                    row, obs = self.run_iteration(obs)
                self.iteration += 1
                row["iteration"] = self.iteration
                if pending is not None:  # its mapper update finished before this iteration's r_cpd
                    report(pending)
                pending = row
                # the ranks' clocks differ: they decide together (with one process, any_rank is the flag itself)
                out_of_time = max_seconds is not None and dist.any_rank(time.time() - t0 > max_seconds, self.device)
                if self._mapper_stream is None or out_of_time or self.iteration % save_interval == 0 \
                        or self.iteration == num_iterations:
                    report(pending)
                    pending = None
                if self.iteration % save_interval == 0 or self.iteration == num_iterations or out_of_time:
                    self.save(keep_last)
                if preview is not None and self.rank == 0 and self.iteration % preview[0] == 0:
                    self._join_mapper_update()
                    with _rng_kept(self.device):
                        for page in preview[1](self) or ():
                            log(f"preview: {page}")
                if out_of_time:
                    log(f"time limit reached after iteration {self.iteration}: checkpoint saved, continue with --resume")
                    break
        return row

    def run_iteration(self, obs: torch.Tensor) -> tuple[dict, torch.Tensor]:
        """One iteration from observations ``obs``: rollout, r_cpd, returns, mapper and PPO updates. Returns its
        metrics row (the mapper losses may still be in flight: :meth:`_finish_row`) and the next observations."""
        n, T = self.task.num_envs, self.cfg.ppo.num_steps_per_env
        t_start = time.time()
        self._set_curriculum()
        counts_before = self.task.env.counts()
        obs, sums, ep = self.rollout(obs)
        if self.device.type == "cuda":  # the host runs ahead of the GPU: wait, or the rollout's tail counts as PPO time
            torch.cuda.synchronize(self.device)
        t_rollout = time.time()
        nonfinite = self.score_rollout(sums)
        self.ppo.compute_returns(self.task.critic_observations(obs))
        losses = self.ppo.update()
        if not self._finite(self.policy):  # the learner's own state: bad data is kept out of it, not fatal
            raise TrainingError(self._nonfinite_message("policy parameters", self.iteration + 1))
        t_ppo = time.time()
        self._start_mapper_update()  # the random mini-batch orders drawn after PPO's, as in Algorithm 1
        t_end = time.time()

        self.env_steps += n * T * self.world
        self.wall_s += t_end - t_start
        s = sums.floats(dist.mean_over_ranks(sums.buffer) / (n * T))  # per step, every rank's envs (equal shares)
        e = ep.floats(dist.mean_over_ranks(ep.buffer) * self.world)
        c = self.task.env.counts()
        delta = {k: c[k] - counts_before[k] for k in ("nonfinite", "contact", "low_base", "overflow", "root_distance",
                                                      "solver_iteration_limit")}
        cfg = self.cfg
        row = {
            "env_steps": self.env_steps, "wall_s": round(self.wall_s, 3),
            "steps_per_s": n * T * self.world / (t_end - t_start),
            "reward": s["reward"], **{k: s[k] for k in reward_terms.NAMES},
            "acr": s["r_cpd"], "rtr": s["r_root"], **episode_metrics(e, cfg.env.policy_dt),
            "mapper_losses": self._mapper_losses, **losses, "action_std": float(self.policy.std.detach().mean()),
            **{f"resets_{k}": v for k, v in delta.items() if k != "solver_iteration_limit"},
            "solver_iteration_limits": delta["solver_iteration_limit"], "nonfinite_r_cpd": int(nonfinite),
            "t_rollout_s": t_rollout - t_start, "t_ppo_s": t_ppo - t_rollout, "t_mapper_s": t_end - t_ppo,
        }  # fmt: skip
        return row, obs

    def rollout(self, obs: torch.Tensor) -> tuple[torch.Tensor, Tally, Tally]:
        """T policy steps per env from ``obs`` into PPO's storage (rewards without r_cpd) and the pair buffers.
        Returns the next observations, the reward sums over the steps and envs ("reward", the total, and every
        term of reward_terms.NAMES; r_cpd's still 0) and the episode sums (:data:`crossloco.learn.logger.EPISODE_STATS`),
        each a :class:`~crossloco.learn.tally.Tally`. On one GPU (``ppo.rollout_cuda_graph``) the T steps are one
        CUDA graph after the first rollout, which runs them eagerly (it compiles and allocates what they use)."""
        obs, reward_sums, episode_sums = self._rollout_graph(obs)
        # the storage's write position is host state, which a replay does not advance: the rollout filled it
        self.ppo.storage.step = self.cfg.ppo.num_steps_per_env
        # the lost steps (the solver overflowed or the state went non-finite; the env reset those worlds) are not
        # physics: PPO drops their transitions, and a kept pair stands in for each of their pairs, so that neither the
        # update nor the mappers' statistics see them (a NaN p_r there would poison every later pose)
        lost = self._log.lost()
        self.ppo.storage.drop(lost)
        keep = stand_ins(~lost.flatten())
        for pairs in (self.pairs_h, self.pairs_r):
            pairs.copy_(pairs.flatten(0, 1)[keep].view_as(pairs))
        sums = Tally(("reward", *reward_terms.NAMES), device=self.device)
        sums.buffer += reward_sums
        ep = Tally(EPISODE_STATS, device=self.device)
        ep.buffer += episode_sums
        return obs, sums, ep

    @torch.no_grad()
    def _rollout_steps(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rollout's T steps from ``obs``, device work only (no host sync, so that it can be one CUDA graph):
        returns the next observations and the reward and episode sums as vectors in the order of the tallies'
        names. The running episode lengths ``self.ep_len`` are updated in place."""
        task, n = self.task, self.task.num_envs
        zero = torch.zeros(n, device=self.device)  # the terms a preset does not have
        for t in range(self.cfg.ppo.num_steps_per_env):
            actions = self.ppo.act(obs, task.critic_observations(obs))
            obs, rewards, dones, extras = task.step(actions)
            self.ppo.process_env_step(rewards, dones, extras["time_outs"])
            self.pairs_h[t].copy_(extras["p_h"])
            self.pairs_r[t].copy_(extras["p_r"])
            terms = extras["terms"]
            v_base, v_ref = task.planar_speeds()
            self._log.write(t, {"reward": rewards, **{k: terms.get(k, zero) for k in reward_terms.NAMES}, "done": dones,
                                "falls": extras["falls"], "time_outs": extras["time_outs"], "lost": extras["lost"],
                                "v_base": v_base, "v_ref": v_ref})
        reward_sums, episode_sums, ep_len = self._log.reduce(self.ep_len)
        self.ep_len.copy_(ep_len)
        return (obs, torch.stack([reward_sums[k] for k in ("reward", *reward_terms.NAMES)]),
                torch.stack([episode_sums[k] for k in EPISODE_STATS]))

    def _set_curriculum(self) -> None:
        """The share of the push and friction ranges this iteration trains with: iteration / curriculum_iterations,
        at most 1 (env.randomization.curriculum_iterations; a function of the iteration, so a resumed run agrees)."""
        dr, span = self.task.env.randomization, self.cfg.env.randomization.curriculum_iterations
        if dr is not None and span > 0:
            dr.set_difficulty(min(1.0, self.iteration / span))

    @torch.no_grad()
    def score_rollout(self, sums: Tally) -> torch.Tensor:
        """r_cpd of the rollout's T x N pairs with the current mappers (waiting for their update in flight), added
        to the stored rewards as w_cpd r_cpd and to ``sums``. Returns how many were non-finite (scored 0)."""
        self._join_mapper_update()
        r_cpd, nonfinite = score_pairs(self.mappers, self.pairs_h, self.pairs_r, self.cfg.mapper.cpd_mode,
                                       cycle_weight=self.cfg.mapper.cycle_weight)
        self.ppo.add_rewards(reward_terms.total({"r_cpd": r_cpd}, self.reward_weights))
        summed = r_cpd.sum()
        sums["reward"] += reward_terms.total({"r_cpd": summed}, self.reward_weights)
        sums["r_cpd"] += summed
        return nonfinite

    def _start_mapper_update(self) -> None:
        """Fit the mappers on this iteration's pairs (Algorithm 1), on the mapper stream if there is one."""
        self.mapper_trainer.stage(self.pairs_h, self.pairs_r)  # after this, the next rollout may overwrite the pairs
        if self._mapper_stream is None:
            self._mapper_losses = self.mapper_trainer.fit()
            return
        self._mapper_stream.wait_stream(torch.cuda.current_stream(self.device))
        with torch.cuda.stream(self._mapper_stream):
            self._mapper_losses = self.mapper_trainer.fit()

    def _join_mapper_update(self) -> None:
        if self._mapper_stream is not None:
            torch.cuda.current_stream(self.device).wait_stream(self._mapper_stream)

    def _finish_row(self, row: dict) -> None:
        """Read the row's mapper losses (a host sync) and check the mappers stayed finite."""
        self._join_mapper_update()
        losses = row.pop("mapper_losses")
        row["loss_r2h"], row["loss_cycle"] = (float("nan"),) * 2 if losses is None else losses.tolist()
        if not self._finite(self.mappers):
            raise TrainingError(self._nonfinite_message("mapper parameters", row["iteration"]))

    @staticmethod
    def _finite(module: torch.nn.Module) -> bool:
        """Whether the parameters and the statistics (normalisers) of ``module`` are finite (one host sync)."""
        state = [t for t in module.state_dict().values() if t.is_floating_point()]
        return bool(torch.stack([torch.isfinite(t).all() for t in state]).all())

    def _nonfinite_message(self, what: str, iteration: int) -> str:
        last = self.ckpt_dir / "last.pt"
        where = f"last good checkpoint: {last}" if last.exists() else "no checkpoint saved yet"
        return f"iteration {iteration}: non-finite {what}; training stopped ({where})"

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        self._join_mapper_update()
        rng = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
        if self.device.type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state(self.device)
        return {
            "format": "crossloco-checkpoint-1",
            "iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s,
            "config": config_to_dict(self.cfg),
            "ppo": self.ppo.state_dict(), "mappers": self.mapper_trainer.state_dict(),
            **self.task.state_dict(), "ep_len": self.ep_len.cpu(), "rng": rng, "motion_ranges": self.motion_ranges,
            **({"init_from": self.init_source} if self.init_source else {}),
        }  # fmt: skip

    def save(self, keep_last: int | None = None) -> Path:
        """``checkpoints/ckpt_<iteration>.pt`` and ``checkpoints/last.pt``, each written atomically, then (with
        ``keep_last``) all but the ``keep_last`` newest ``ckpt_*.pt`` deleted. With several processes, rank 0 writes
        those and every other rank its envs' state to ``env_rank<r>.pt``."""
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        state = self.state_dict()
        state["world_size"] = self.world
        if self.rank > 0:
            own = {k: state[k] for k in ("format", "env", "motion", "ep_len", "rng", "iteration")}
            return save_checkpoint(own, self.ckpt_dir / f"env_rank{self.rank}.pt")
        path = self.ckpt_dir / f"ckpt_{self.iteration:06d}.pt"
        # rank 0 records the other ranks' files too: one process writes the manifest
        record_written(self.out, path, self.ckpt_dir / "last.pt",
                       *(self.ckpt_dir / f"env_rank{r}.pt" for r in range(1, self.world)))
        for p in (path, self.ckpt_dir / "last.pt"):  # ckpt first: a full disk then leaves the previous last.pt
            save_checkpoint(state, p)
        if keep_last is not None:
            prune_checkpoints(self.ckpt_dir, keep_last)
        return path

    def init_from(self, state: dict, source: str | Path) -> None:
        """Start this (new) run from the weights of ``state``, another run's training checkpoint or a policy file
        (:func:`crossloco.learn.checkpoint.load`) named ``source``: the actor, its observation normaliser and the
        action std, the critic and its normaliser where the file has them (a policy file has none: the critic starts
        fresh), and both mappers with their pose statistics. The iteration count, the optimisers, the adaptive
        learning rate and the RNG states stay this run's own. Raises :class:`CheckpointError` naming the first
        tensor whose shape differs from this run's networks (another observation or action size, hidden sizes or
        robot pose size)."""
        policy = slim(state)
        source_ac = state["ppo"]["actor_critic"] if state["format"] != policy["format"] else policy["actor"]
        pairs = ((self.policy, source_ac, "policy"), (self.mappers, policy["mappers"], "mappers"))
        for module, weights, what in pairs:
            own = module.state_dict()
            for k, v in weights.items():
                if k not in own:
                    raise CheckpointError(f"{source}: {what} tensor {k} has no counterpart in this run's networks")
                if tuple(v.shape) != tuple(own[k].shape):
                    raise CheckpointError(f"{source}: {what} tensor {k} is {tuple(v.shape)}, this run's is "
                                          f"{tuple(own[k].shape)} (another observation/action size or network)")
            missing = [k for k in own if k not in weights and not (module is self.policy and k.startswith("critic"))]
            if missing:
                raise CheckpointError(f"{source}: {what} lacks {', '.join(missing[:3])}")
        with torch.no_grad():  # in place: the optimisers (and any captured CUDA graph) keep the same parameters
            for module, weights, _ in pairs:
                own = module.state_dict()
                for k, v in weights.items():
                    own[k].copy_(v.to(own[k].dtype))
        if self.world > 1:
            dist.broadcast_module(self.policy)
            dist.broadcast_module(self.mappers)
        self.init_source = str(source)

    def load_state_dict(self, state: dict) -> None:
        self.iteration, self.env_steps, self.wall_s = state["iteration"], state["env_steps"], state["wall_s"]
        self.ppo.load_state_dict(state["ppo"])
        self.mapper_trainer.load_state_dict(state["mappers"])
        if state.get("world_size", 1) != self.world:
            # another process count: networks, optimisers and statistics carry over, episodes start afresh
            self.log(f"checkpoint written by {state.get('world_size', 1)} process(es), resuming with {self.world}: "
                     "networks continue, every env starts a new episode")
            self.task.reset()
            return
        if self.rank > 0:
            own = load_checkpoint(self.ckpt_dir / f"env_rank{self.rank}.pt") if (self.ckpt_dir / f"env_rank{self.rank}.pt").is_file() else None
            if own is None or own["iteration"] != state["iteration"]:
                self.task.reset()
                return
            state = {**state, **own}
        self.task.load_state_dict(state)
        self.ep_len.copy_(state["ep_len"])
        rng = state["rng"]
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        torch.set_rng_state(rng["torch"])
        if "cuda" in rng and self.device.type == "cuda":
            torch.cuda.set_rng_state(rng["cuda"], self.device)

    def resume(self, state: dict | None = None) -> bool:
        """Continue from ``state`` or else the run's newest intact checkpoint (``checkpoints/last.pt``, or the newest
        ``ckpt_*.pt`` if that is damaged: :func:`crossloco.learn.checkpoint.load_latest`); False if the run has none.
        metrics.csv and the TensorBoard events are cut back to its iteration, so replayed steps appear once."""
        if state is None:
            try:
                path, state, problems = load_latest(self.out)  # on the CPU: RNG states must be CPU tensors
            except FileNotFoundError:
                return False
            for problem in problems:
                self.log(f"skipped a damaged checkpoint: {problem}")
            if problems:
                self.log(f"resuming from {path}")
        self.load_state_dict(state)
        if self.rank == 0:
            RunLogger(self.out, self.log).truncate(self.iteration)
        return True
