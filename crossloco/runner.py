"""The training runner: Algorithm 1 of CrossLoco, one iteration at a time.

One iteration::

    for t in 1..T (24 steps per env, no grad):
        a ~ pi(a | s_r, x_h)                                  policy on [s_r (47) | x_h (188)]
        s̄_root, p_h <- motion library, one step ahead          targets for the step's reward
        env.step(a): physics, Warp reward kernels, and in between
            r_cpd = correspondence(p_h, p_r) from the current mappers  (torch, batched)
        store (p_h, p_r) pairs; the library advances, ended envs sample a new clip and start
    PPO update (GAE, clipped surrogate, adaptive KL)
    mapper update on the iteration's (p_h, p_r) pairs, minimising L_r2r; then the pairs are dropped

Presets (see :data:`PRESETS`) change the config only. Everything needed to continue a run exactly —
networks, optimisers, normalisers, RNG states, the env's physical state and each env's place in its
clip — goes into the checkpoint, so ``--resume`` reproduces the iterations an uninterrupted run would.
"""

from __future__ import annotations

import csv
import json
import math
import random
import time
from pathlib import Path

import numpy as np
import torch
import warp as wp

from crossloco.kernels import imitation as imit_k
from crossloco.kernels import observations as obs_k

from . import distributed as dist
from .checkpoint import CheckpointError, load as load_checkpoint, load_latest
from .config import LOCOMOTION_SPEED, PRESETS, TrainConfig, config_from_checkpoint, config_to_dict, make_config, override
from .env import REWARD_TERMS as ENV_REWARD_TERMS, AliengoEnv
from .interop import launch_on_torch_stream
from .io import atomic_output, write_text_atomic
from .mappers import MapperTrainer, Mappers
from .motion_library import TRAIN, MotionLibrary
from .networks import ActorCritic
from .ppo import PPO

__all__ = ["PRESETS", "make_config", "Runner", "TrainingError", "CheckpointError", "load_checkpoint", "config_from_checkpoint"]

METRICS = (
    "iteration", "env_steps", "wall_s", "steps_per_s", "reward", "r_cpd", "r_root", "r_tor", "r_lim", "r_imit",
    "acr", "rtr", "locomotion_distance", "episode_length_s", "episodes", "upright_rate", "loss_r2h", "loss_cycle",
    "value_loss", "surrogate_loss", "entropy", "approx_kl", "learning_rate", "action_std",
    "grad_norm_actor", "grad_norm_critic",
    "resets_nonfinite", "resets_contact", "resets_low_base", "resets_overflow", "resets_root_distance",
    "t_rollout_s", "t_ppo_s", "t_mapper_s",
)  # fmt: skip


LOGGED_TERMS = (*ENV_REWARD_TERMS, "r_imit")  # unweighted; r = w . terms (r_imit: the deepmimic preset's)


class TrainingError(RuntimeError):
    pass


class Runner:
    """``Runner(cfg, out_dir)`` builds env, motion library, policy and mappers; :meth:`learn` trains."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, log=print, motions: MotionLibrary | None = None,
                 part: str = "train"):
        """``part``: the clips of the motion set to play, "train" (its training split; training) or "all"
        (evaluation and export: held-out clips too, labelled in ``motion.splits``)."""
        # data-parallel (crossloco/distributed.py): this process simulates its share of the envs on its device
        self.rank, self.world = dist.rank(), dist.world_size()
        if cfg.env.num_envs % self.world:
            raise ValueError(f"{cfg.env.num_envs} envs do not split evenly over {self.world} processes")
        env_cfg = override(cfg.env, num_envs=cfg.env.num_envs // self.world)
        if self.world > 1 and env_cfg.device.startswith("cuda"):
            env_cfg = override(env_cfg, device=f"cuda:{self.rank}")
        self.cfg, self.log = cfg, (log if self.rank == 0 else (lambda s: None))
        self.out = Path(out_dir)
        self.ckpt_dir = self.out / "checkpoints"
        self._seed(cfg.seed)
        if cfg.tf32 and torch.cuda.is_available():
            torch.backends.cuda.matmul.allow_tf32 = True
            torch.backends.cudnn.allow_tf32 = True
        self.env = AliengoEnv(cfg=env_cfg)
        self.device = self.env.torch_device
        n = self.env.num_envs
        self.motion = motions or MotionLibrary.from_path(cfg.motion.motions, env_cfg.device, cfg.motion, part=part)
        if part == TRAIN:  # the run's record of its split, in config.json and every checkpoint
            cfg = self.cfg = override(cfg, motion__train_clips=tuple(self.motion.names))
        self.motion.bind(n, seed=cfg.seed + 1000 * self.rank)
        self.num_obs = 47 + self.motion.x_h_dim
        if cfg.env.observe_root_error:  # [s_r | x_h | e_root (3)]; e_root from s̄_root of the current frame
            self.num_obs += obs_k.ROOT_ERROR_DIM
        self.policy = ActorCritic(self.num_obs, self.num_obs, 12, cfg.network).to(self.device)
        self.ppo = PPO(self.policy, cfg.ppo, n, self.num_obs, self.num_obs, 12, self.device)
        self.mappers = Mappers(cfg.network).to(self.device)
        self.mapper_trainer = MapperTrainer(self.mappers, cfg.mapper)
        if self.world > 1:
            dist.broadcast_module(self.policy)
            dist.broadcast_module(self.mappers)
            torch.manual_seed(cfg.seed + 1000 * self.rank)  # each rank explores with its own action noise
        T = cfg.ppo.num_steps_per_env
        self.pairs_h = torch.zeros(T, n, 23, device=self.device)  # (p_h, p_r) of the iteration, for L_r2r
        self.pairs_r = torch.zeros(T, n, 17, device=self.device)
        self.env.correspondence = self._correspondence
        self.imitation = cfg.env.reward.w_imitation != 0.0
        if self.imitation:
            ic = cfg.env.imitation
            f = lambda *v: torch.tensor(v, dtype=torch.float32, device=self.device)  # noqa: E731
            self._imit_w = f(ic.w_pose, ic.w_velocity, ic.w_end_effector, ic.w_root_pose, ic.w_root_velocity)
            self._imit_k = f(ic.k_pose, ic.k_velocity, ic.k_end_effector, ic.k_root_position, ic.k_root_rotation,
                             ic.k_root_velocity)
            self.r_imit = torch.zeros(n, device=self.device)
            self.imit_terms = torch.zeros(n, 5, device=self.device)
            self._imit_nonfinite = torch.zeros(n, dtype=torch.int32, device=self.device)
            self._imit_ref = torch.zeros(n, self.motion.ref_table.shape[1], device=self.device)  # gathered each step
            # Warp views of the tensors the kernel reads and writes every step, wrapped once
            t = wp.from_torch
            self._imit_state = [t(self.env.obs["s_r"]), t(self.env.obs["root"]), t(self.env.root_reference), t(self._imit_ref)]
            self._imit_params = [t(self._imit_w), t(self._imit_k)]
            self._imit_out = [t(self.r_imit), t(self.imit_terms), t(self._imit_nonfinite)]
        self._p_h_next = None
        self._step = 0
        self.iteration = 0
        self.env_steps = 0
        self.wall_s = 0.0
        # running per-env episode sums (device) and finished-episode totals since the last log line
        self.ep_len = torch.zeros(n, device=self.device)
        self._start_episodes()

    # ------------------------------------------------------------------ setup helpers
    @staticmethod
    def _seed(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _start_episodes(self) -> None:
        """Every env at its spawn state on a freshly sampled clip."""
        self.env.reset()
        self.motion.reset(None)
        self._sync_episode_limits(None)

    def start_episodes(self, clips, starts=None, env_ids=None) -> None:
        """Put envs ``env_ids`` (all if None) at their spawn state, playing ``clips`` (clip indices, one per env)
        from frames ``starts`` (0 if None); used by evaluation, export and benchmarks to play chosen clips."""
        m, dev = self.motion, self.device
        ids = torch.arange(self.env.num_envs, device=dev) if env_ids is None else torch.as_tensor(env_ids, device=dev).long()
        clips = torch.as_tensor(clips, device=dev).int().expand(len(ids))
        starts = torch.zeros_like(clips) if starts is None else torch.as_tensor(starts, device=dev).int().expand(len(ids))
        m.clip_t[ids], m.anchor_t[ids], m.frame_t[ids] = clips, starts, starts
        self.env.reset(ids)
        self._sync_episode_limits(None)

    def _sync_episode_limits(self, mask: torch.Tensor | None) -> None:
        """Episodes end at the clip's last frame, or at the episode length if that comes first."""
        steps = torch.clamp(self.motion.episode_steps(), min=1, max=self.cfg.env.max_episode_steps).int()
        lim = self.env.episode_limit_t
        lim.copy_(steps if mask is None else torch.where(mask, steps, lim))

    def _correspondence(self, p_r: torch.Tensor) -> torch.Tensor:
        """env hook, between physics and rewards: r_cpd from the current mappers, and the pair (p_h, p_r)
        before any reset overwrites p_r."""
        self.pairs_h[self._step].copy_(self._p_h_next)
        self.pairs_r[self._step].copy_(p_r)
        if self.imitation:  # the baseline's tracking reward needs the pre-reset state too
            self._imitation_reward()
        return self.mappers.correspondence_reward(self._p_h_next, p_r, self.cfg.mapper.cpd_mode)

    def _imitation_reward(self) -> None:
        self.motion.imitation_reference(1, out=self._imit_ref)
        launch_on_torch_stream(imit_k.imitation_reward, self.env.num_envs, self.env.device,
                               [*self._imit_state, *self._imit_params], self._imit_out)

    def step(self, actions: torch.Tensor):
        """One policy step (N, 12): the motion library's targets for the step's end, the env step (whose
        reward calls :meth:`_correspondence`), then the library moves on and ended envs get a new clip.
        Returns ``(obs (N, 235), rewards, dones, info)`` (views the next step overwrites)."""
        root_ref, self._p_h_next = self.motion.reference(1)
        self.env.root_reference.copy_(root_ref)
        _, rewards, dones, info = self.env.step(actions)
        if self.imitation:  # r = env terms (r_cpd, r_root weighted 0 in the preset) + w_imitation r_imit
            rewards = {**rewards, "r_imit": self.r_imit, "total": rewards["total"] + self.cfg.env.reward.w_imitation * self.r_imit}
        self.motion.advance(dones)
        self._sync_episode_limits(dones)
        return self.observations(), rewards, dones, info

    @classmethod
    def from_policy(cls, path, num_envs: int, device: str = "cpu", motions=None, out_dir=None, log=print,
                    **overrides) -> "Runner":
        """A runner around a trained policy (run folder, checkpoint or policy file), for evaluation and export:
        its config with ``num_envs``, ``device`` and ``motions`` (None: the shipped clips) replaced. The
        training-only early termination on root distance is off (an episode is judged whole), unless
        ``env__max_root_distance`` is passed."""
        import tempfile

        from .checkpoint import load_policy

        cfg, ac, mappers = load_policy(path)
        cfg = override(cfg, **{"env__num_envs": num_envs, "env__device": device, "motion__motions": motions and str(motions),
                               "env__max_root_distance": 0.0, **overrides})
        runner = cls(cfg, out_dir or tempfile.mkdtemp(prefix="crossloco-"), log=log, part="all")
        runner.policy.load_state_dict(ac.state_dict())
        runner.mappers.load_state_dict(mappers.state_dict())
        runner.policy.eval()
        runner.mappers.eval()
        return runner

    def observations(self) -> torch.Tensor:
        """Policy and critic input (N, 235): [s_r (47) | x_h (188)], with ``env.observe_root_error`` then
        e_root (3) (N, 238)."""
        parts = [self.env.obs["s_r"], self.motion.features()]
        if self.cfg.env.observe_root_error:
            self.motion.reference(0)  # s̄_root now: after a reset, the new clip's start
            parts.append(self.env.root_error(self.motion.root_ref_wp))
        return torch.cat(parts, dim=1)

    # ------------------------------------------------------------------ training
    def learn(self, num_iterations: int, save_interval: int | None = None, max_seconds: float | None = None,
              bar=None) -> dict:
        """Run iterations until ``self.iteration == num_iterations`` (or, with ``max_seconds``, until the
        first iteration that ends past that wall time); checkpoint every ``save_interval`` and at the end.
        ``bar``: a :func:`crossloco.progress.progress` bar advanced once per iteration (the log lines go through
        it). Returns the last metrics row."""
        from .progress import first_run_note

        log = bar.write if bar is not None else self.log
        save_interval = save_interval or self.cfg.save_interval
        self.out.mkdir(parents=True, exist_ok=True)
        self.ckpt_dir.mkdir(exist_ok=True)
        writer = None
        if self.rank == 0:  # one process logs and writes
            write_text_atomic(self.out / "config.json", json.dumps(config_to_dict(self.cfg), indent=2) + "\n")
            writer = self._tensorboard()
        start_iter, t0 = self.iteration, time.time()
        obs = self.observations()
        row = {}
        try:
            while self.iteration < num_iterations:
                first = self.iteration == start_iter  # the first one compiles the step's kernels on a cold cache
                with first_run_note(quiet=not first or bar is None or bool(bar.disable) or self.rank > 0):
                    row = self._iteration(obs)
                obs = self.observations()
                self.iteration += 1
                row["iteration"] = self.iteration
                if self.rank == 0:
                    self._write_metrics(row, writer)
                done_iters = self.iteration - start_iter
                eta = (time.time() - t0) / done_iters * (num_iterations - self.iteration)
                if self.rank == 0:
                    log(self._progress_line(row, num_iterations, eta))
                    if bar is not None:
                        bar.update()
                out_of_time = max_seconds is not None and time.time() - t0 > max_seconds
                if self.iteration % save_interval == 0 or self.iteration == num_iterations or out_of_time:
                    self.save()
                if out_of_time:
                    log(f"time limit reached after iteration {self.iteration}: checkpoint saved, continue with --resume")
                    break
        finally:
            if writer is not None:
                writer.close()
        return row

    def _iteration(self, obs: torch.Tensor) -> dict:
        cfg, env = self.cfg, self.env
        n, T = env.num_envs, cfg.ppo.num_steps_per_env
        t_start = time.time()
        sums = torch.zeros(1 + len(LOGGED_TERMS), device=self.device)  # total and the unweighted terms, summed over steps
        # finished episodes, their steps, falls among them; base and s̄_root distance over the locomotion steps
        ep = torch.zeros(5, device=self.device)
        counts_before = env.counts()
        zero = torch.zeros(n, device=self.device)  # r_imit of the presets without the imitation reward
        with torch.no_grad():
            for t in range(T):
                self._step = t
                actions = self.ppo.act(obs, obs)
                obs, rewards, dones, info = self.step(actions)
                self.ppo.process_env_step(rewards["total"], dones, info["time_outs"])
                sums += torch.stack([rewards["total"], *(rewards.get(k, zero) for k in LOGGED_TERMS)]).sum(1)
                self.ep_len += 1
                d = dones.float()
                fell = (info["falls"] & ~info["time_outs"]).float()  # a time-out in the same step is not a fall
                # locomotion: steps whose s̄_root moves >= LOCOMOTION_SPEED; an ended env's base is the reset one
                v_base, v_ref = env.planar_speeds()
                m = ((v_ref >= LOCOMOTION_SPEED) & ~dones).float()
                ep += torch.stack([d.sum(), (self.ep_len * d).sum(), fell.sum(), (m * v_base).sum(), (m * v_ref).sum()])
                self.ep_len *= 1 - d
            self.ppo.compute_returns(obs)
        if self.device.type == "cuda":  # the host runs ahead of the GPU: wait, or the rollout's tail counts as PPO time
            torch.cuda.synchronize(self.device)
        t_rollout = time.time()
        losses = self.ppo.update()
        if not all(math.isfinite(v) for v in losses.values()) or not self._finite(self.policy):
            raise TrainingError(self._nonfinite_message("PPO loss or policy parameters"))
        t_ppo = time.time()
        mapper_losses = self.mapper_trainer.update(self.pairs_h.view(-1, 23), self.pairs_r.view(-1, 17))
        if not all(math.isfinite(v) for v in mapper_losses.values()) or not self._finite(self.mappers):
            raise TrainingError(self._nonfinite_message("mapper loss or parameters"))
        t_end = time.time()

        self.env_steps += n * T * self.world
        self.wall_s += t_end - t_start
        s = (dist.mean_over_ranks(sums) / (n * T)).tolist()  # every rank's envs (equal shares)
        e = (dist.mean_over_ranks(ep) * self.world).tolist()
        c = env.counts()
        delta = {k: c[k] - counts_before[k] for k in ("nonfinite", "contact", "low_base", "overflow", "root_distance")}
        return {
            "env_steps": self.env_steps, "wall_s": round(self.wall_s, 3),
            "steps_per_s": n * T * self.world / (t_end - t_start),
            "reward": s[0], **dict(zip(LOGGED_TERMS, s[1:])),
            "acr": s[1], "rtr": s[2], "locomotion_distance": e[3] / e[4] if e[4] > 0 else float("nan"),
            "episode_length_s": (e[1] / e[0] * cfg.env.policy_dt) if e[0] else float("nan"),
            "episodes": int(e[0]), "upright_rate": (1.0 - e[2] / e[0]) if e[0] else float("nan"),
            **mapper_losses, **losses, "action_std": float(self.policy.std.detach().mean()),
            **{f"resets_{k}": v for k, v in delta.items()},
            "t_rollout_s": t_rollout - t_start, "t_ppo_s": t_ppo - t_rollout, "t_mapper_s": t_end - t_ppo,
        }  # fmt: skip

    @staticmethod
    def _finite(module: torch.nn.Module) -> bool:
        return bool(torch.stack([torch.isfinite(p).all() for p in module.parameters()]).all())  # one host sync

    def _nonfinite_message(self, what: str) -> str:
        last = self.ckpt_dir / "last.pt"
        where = f"last good checkpoint: {last}" if last.exists() else "no checkpoint saved yet"
        return f"iteration {self.iteration + 1}: non-finite {what}; training stopped ({where})"

    # ------------------------------------------------------------------ logging
    def _tensorboard(self):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:  # pragma: no cover - a declared dependency
            self.log("tensorboardX not installed: no TensorBoard events")
            return None
        return SummaryWriter(str(self.out / "tensorboard"))  # a resume cut the old files back (_truncate_tensorboard)

    def _write_metrics(self, row: dict, writer) -> None:
        path = self.out / "metrics.csv"
        new = not path.exists()
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRICS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in METRICS})
        if writer is not None:
            for k in METRICS[1:]:
                v = row.get(k)
                if isinstance(v, (int, float)) and math.isfinite(v):
                    writer.add_scalar(f"train/{k}", v, self.iteration)

    def _progress_line(self, row: dict, total: int, eta: float) -> str:
        """One line per iteration. The reward is shown as its weighted terms, which add up to it (per step, before
        ``ppo.reward_scale``); the episode figures read "-" until an episode has ended."""
        eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) else "?"
        rc = self.cfg.env.reward
        weights = dict(zip(LOGGED_TERMS, (*rc.weights, rc.w_imitation)))
        terms = " ".join(f"{k[2:]} {weights[k] * row[k]:+.3f}" for k in LOGGED_TERMS if weights[k] != 0.0)
        ended = row["episodes"] > 0
        episodes = f"ep {row['episode_length_s']:.1f}s up {row['upright_rate']:.0%}" if ended else "ep - up -"
        loco = f"{row['locomotion_distance']:.0%}" if math.isfinite(row["locomotion_distance"]) else "-"
        return (
            f"it {row['iteration']:>5d}/{total}  {row['steps_per_s']:>9,.0f} steps/s  "
            f"r {row['reward']:+.3f} = {terms}  {episodes}  "
            f"ACR {row['acr']:.3f} RTR {row['rtr']:.3f} loco {loco}  map {row['loss_r2h']:.3f}/{row['loss_cycle']:.3f}  "
            f"kl {row['approx_kl']:.4f} lr {row['learning_rate']:.1e}  ETA {eta_s}"
        )

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        rng = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
        if self.device.type == "cuda":
            rng["cuda"] = torch.cuda.get_rng_state(self.device)
        return {
            "format": "crossloco-checkpoint-1",
            "iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s,
            "config": config_to_dict(self.cfg),
            "ppo": self.ppo.state_dict(), "mappers": self.mapper_trainer.state_dict(),
            "env": self.env.state_dict(), "motion": self.motion.state_dict(),
            "ep_len": self.ep_len.cpu(), "rng": rng,
        }  # fmt: skip

    def save(self) -> Path:
        """``checkpoints/ckpt_<iteration>.pt`` and ``checkpoints/last.pt``, each written atomically. With several
        processes, rank 0 writes those and every other rank its envs' state to ``env_rank<r>.pt``."""
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        state = self.state_dict()
        state["world_size"] = self.world
        if self.rank > 0:
            with atomic_output(self.ckpt_dir / f"env_rank{self.rank}.pt") as tmp:
                torch.save({"format": state["format"], **{k: state[k] for k in ("env", "motion", "ep_len", "rng", "iteration")}}, tmp)
            return self.ckpt_dir / f"env_rank{self.rank}.pt"
        path = self.ckpt_dir / f"ckpt_{self.iteration:06d}.pt"
        for p in (path, self.ckpt_dir / "last.pt"):
            with atomic_output(p) as tmp:
                torch.save(state, tmp)
        return path

    def load_state_dict(self, state: dict) -> None:
        self.iteration, self.env_steps, self.wall_s = state["iteration"], state["env_steps"], state["wall_s"]
        self.ppo.load_state_dict(state["ppo"])
        self.mapper_trainer.load_state_dict(state["mappers"])
        if state.get("world_size", 1) != self.world:
            # another process count: networks, optimisers and statistics carry over, episodes start afresh
            self.log(f"checkpoint written by {state.get('world_size', 1)} process(es), resuming with {self.world}: "
                     "networks continue, every env starts a new episode")
            self._start_episodes()
            return
        if self.rank > 0:
            own = load_checkpoint(self.ckpt_dir / f"env_rank{self.rank}.pt") if (self.ckpt_dir / f"env_rank{self.rank}.pt").is_file() else None
            if own is None or own["iteration"] != state["iteration"]:
                self._start_episodes()
                return
            state = {**state, **own}
        self.env.load_state_dict(state["env"])
        self.motion.load_state_dict(state["motion"])
        self.ep_len.copy_(state["ep_len"])
        rng = state["rng"]
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        torch.set_rng_state(rng["torch"])
        if "cuda" in rng and self.device.type == "cuda":
            torch.cuda.set_rng_state(rng["cuda"], self.device)

    def resume(self, state: dict | None = None) -> bool:
        """Continue from ``state`` or else the run's newest intact checkpoint (``checkpoints/last.pt``, or the newest
        ``ckpt_*.pt`` if that is damaged: :func:`crossloco.checkpoint.load_latest`); False if the run has none.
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
            self._truncate_metrics(self.iteration)
            self._truncate_tensorboard(self.iteration)
        return True

    def _truncate_tensorboard(self, iteration: int) -> None:
        """Drop TensorBoard scalars after ``iteration`` from the run's event files (each rewritten atomically; the
        kept records are copied byte for byte), so a resumed run's replayed iterations are logged once."""
        folder = self.out / "tensorboard"
        if not folder.is_dir():
            return
        try:
            from tensorboardX.proto.event_pb2 import Event
        except ImportError:  # pragma: no cover - a declared dependency
            return
        for path in sorted(folder.glob("events.out.tfevents.*")):
            data, kept, pos, dropped = path.read_bytes(), [], 0, 0
            while pos + 12 <= len(data):  # TFRecord: u64 length, u32 crc, payload, u32 crc
                length = int.from_bytes(data[pos : pos + 8], "little")
                end = pos + 12 + length + 4
                if end > len(data):
                    break  # a record cut off by a kill: dropped with what follows
                if Event.FromString(data[pos + 12 : pos + 12 + length]).step <= iteration:
                    kept.append(data[pos:end])
                else:
                    dropped += 1
                pos = end
            if dropped or pos != len(data):
                with atomic_output(path) as tmp:
                    Path(tmp).write_bytes(b"".join(kept))

    def _truncate_metrics(self, iteration: int) -> None:
        """Drop metrics rows after ``iteration`` (written after the last checkpoint of a killed run)."""
        path = self.out / "metrics.csv"
        if not path.exists():
            return
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        keep = [r for r in rows if int(r["iteration"]) <= iteration]
        with atomic_output(path) as tmp:
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=METRICS)
                w.writeheader()
                w.writerows(keep)


def train_worker(rank: int, world: int, port: int, cfg: TrainConfig, out_dir: str, resume: bool,
                 save_interval: int | None, max_seconds: float | None, log=print) -> None:
    """One process of a data-parallel run (``crossloco train --gpus N`` spawns N): NCCL on CUDA, gloo on the CPU."""
    backend = "nccl" if cfg.env.device.startswith("cuda") else "gloo"
    if backend == "nccl":
        torch.cuda.set_device(rank)
    dist.setup(rank, world, backend, port)
    try:
        runner = Runner(cfg, out_dir, log=log)
        if resume:
            runner.resume()
        runner.learn(cfg.num_iterations, save_interval, max_seconds)
    finally:
        dist.teardown()
