"""Evaluation of a trained policy: ACR, DIV and RTR (the paper's Table 1) and the health of the motion.

Every clip of the motion set is played from its start (``episodes`` > 1 adds starts spread evenly over the
clip) with the deterministic policy (mean action; ``stochastic=True``: actions sampled from pi as in training,
from a seeded generator), one env per (clip, start), until the clip ends, the episode length passes or the
robot falls. Per step the env gives r_cpd (from the run's own mappers), r_root,
the joint torques and the joint-limit count; per episode:

* ACR: mean r_cpd over its steps; RTR: mean r_root (paper Sec. 5.2).
* upright: the episode ended by clip end or time-out, not by a fall; completion: the share of the planned
  steps it ran.
* torque: mean ||tau|| [N m]; limit violations: joints outside their limits, summed over steps, per second.
* speed, s̄_root speed: mean planar speed of the base and of the reference it tracks [m/s]. Over the
  locomotion episodes (s̄_root at >= 0.2 m/s on average) their ratio of distances says whether the robot walks
  or stands while s̄_root walks away, which RTR alone does not tell apart from a slow, accurate gait.

Totals weight every step equally (so long clips count more, as in the paper's per-step averages).

DIV (the paper's diversity, after Guo et al. 2020): the features Psi(s_r) = [root linear velocity (3, heading
frame), joint angles (12)] of every evaluated step are standardised per dimension over the pool; two random
subsets of ``div_subset`` steps are drawn (without replacement) and DIV is the mean Euclidean distance
between paired features; repeated ``div_repeats`` times, reported as mean +- std. The default subset size is
300 (Guo et al. use 200-300 sequences) or half the pool if smaller.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import warp as wp

from .config import LOCOMOTION_SPEED  # an episode whose s̄_root moves this fast on average is locomotion
from .io import atomic_output, write_text_atomic
from .networks import action_noise

__all__ = ["EpisodeResult", "Evaluation", "evaluate", "diversity", "correct_rate", "write_report", "load_evaluation", "compare_table"]

TABLE_COLUMNS = ("ACR", "DIV", "RTR", "upright", "completion", "torque_Nm", "limit_violations_per_s")


@dataclass
class EpisodeResult:
    clip: str
    start_s: float
    steps: int
    planned_steps: int
    acr: float
    rtr: float
    upright: bool
    torque_nm: float
    limit_violations_per_s: float
    # mean planar speed of the base and of s̄_root over the episode [m/s] (NaN: written before they were kept)
    speed_mps: float = float("nan")
    ref_speed_mps: float = float("nan")

    @property
    def completion(self) -> float:
        return self.steps / max(self.planned_steps, 1)


@dataclass
class Evaluation:
    source: str
    method: str
    episodes: list[EpisodeResult]
    div_mean: float
    div_std: float
    div_subset: int
    div_repeats: int
    # mean factors of r_cpd over the evaluated steps: r2h_factor = exp(-e_r2h), cycle_factor = exp(-e_cycle)
    totals: dict = field(default_factory=dict)
    # per episode: the (p_r (T, 17), p_h (T, 23)) pairs of its steps, for the Correct Rate stand-in
    poses: list = field(default_factory=list, repr=False)
    actions: str = "mean"  # "mean" (deployment) or "sampled, seed S" (pi's noise, as in training)

    def locomotion(self, min_ref_speed: float = LOCOMOTION_SPEED) -> list[EpisodeResult]:
        """The episodes whose s̄_root moves at ``min_ref_speed`` m/s or more on average."""
        return [e for e in self.episodes if e.ref_speed_mps >= min_ref_speed]

    def speed_ratio(self, min_ref_speed: float = LOCOMOTION_SPEED) -> float:
        """How much ground the robot covers on locomotion: the base's distance over s̄_root's, summed over the
        locomotion episodes (NaN if there are none)."""
        loco = self.locomotion(min_ref_speed)
        ref = sum(e.ref_speed_mps * e.steps for e in loco)
        return float(sum(e.speed_mps * e.steps for e in loco) / ref) if ref > 0 else float("nan")

    def rtr_locomotion(self, min_ref_speed: float = LOCOMOTION_SPEED) -> float:
        """RTR over the locomotion episodes' steps (NaN if there are none): in-place clips, where standing still
        tracks s̄_root, do not lift it."""
        loco = self.locomotion(min_ref_speed)
        steps = sum(e.steps for e in loco)
        return float(sum(e.rtr * e.steps for e in loco) / steps) if steps > 0 else float("nan")

    def summary(self) -> dict:
        steps = np.array([e.steps for e in self.episodes], dtype=float)
        w = steps / steps.sum()

        def avg(key):
            return float(np.sum(w * np.array([getattr(e, key) for e in self.episodes], dtype=float)))

        return {
            "method": self.method, "source": self.source, "episodes": len(self.episodes), "steps": int(steps.sum()),
            "ACR": avg("acr"), "RTR": avg("rtr"), "DIV": self.div_mean, "DIV_std": self.div_std,
            "upright": float(np.mean([e.upright for e in self.episodes])),
            "completion": float(np.mean([e.completion for e in self.episodes])),
            "torque_Nm": avg("torque_nm"), "limit_violations_per_s": avg("limit_violations_per_s"),
            "speed_ratio_locomotion": _finite_or_none(self.speed_ratio()),
            "RTR_locomotion": _finite_or_none(self.rtr_locomotion()),
            "div_subset": self.div_subset, "div_repeats": self.div_repeats, "actions": self.actions, **self.totals,
        }  # fmt: skip


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None  # JSON has no NaN


def diversity(features: np.ndarray, subset: int | None = None, repeats: int = 10, seed: int = 0):
    """DIV of a pool of features (M, D): mean paired distance of two random subsets, over ``repeats``.
    Returns ``(mean, std, subset)``."""
    m = len(features)
    if m < 2:
        return float("nan"), float("nan"), 0
    subset = min(subset or 300, m // 2)
    f = (features - features.mean(0)) / (features.std(0) + 1e-8)
    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(repeats):
        idx = rng.choice(m, size=2 * subset, replace=False)
        vals.append(np.linalg.norm(f[idx[:subset]] - f[idx[subset:]], axis=1).mean())
    return float(np.mean(vals)), float(np.std(vals)), subset


def evaluate(runner, episodes: int = 1, method: str | None = None, div_subset: int | None = None,
             div_repeats: int = 10, progress=None, observe=None, stochastic: bool = False, seed: int = 0) -> Evaluation:
    """Play every clip of ``runner.motion`` (a :class:`crossloco.runner.Runner`, e.g. from ``Runner.from_policy``
    with ``num_envs = clips x episodes``) as described in the module docstring. ``observe(runner) -> (N, 235)``
    replaces the policy input (e.g. ``x_h`` predicted from the past instead of the motion library's).
    ``stochastic``: a = mu(o) + sigma * eps, eps ~ N(0, I) from a generator seeded with ``seed``."""
    env, motion = runner.env, runner.motion
    n, C = env.num_envs, motion.num_clips
    if n != C * episodes:
        raise ValueError(f"the runner has {n} envs; evaluating {C} clips x {episodes} episodes needs {C * episodes}")
    dev = runner.device
    clip = torch.arange(n, device=dev) % C
    k = torch.arange(n, device=dev) // C
    length = motion.clip_len_t[clip].long()
    margin = int(round(motion.cfg.min_remaining_s * motion.cfg.rate_hz))
    start = (k * torch.clamp(length - 1 - margin, min=0) // max(episodes, 1)).int()
    runner.start_episodes(clip, start)
    planned = env.episode_limit_t.clone().long()
    T = int(planned.max())

    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = torch.zeros(n, device=dev)
    sums = torch.zeros(n, 7, device=dev)  # r_cpd, r_root, |tau|, limit count; base and s̄_root speed, their steps
    upright = torch.zeros(n, dtype=torch.bool, device=dev)
    tau = wp.to_torch(env.tau)
    # per step, on the device (no host sync in the loop): Psi(s_r) before the step, the (p_r, p_h) pair the
    # runner's hook captured before resets, and which envs were still in their first episode
    feats = torch.zeros(T, n, 15, device=dev)
    p_r_log, p_h_log = torch.zeros(T, n, 17, device=dev), torch.zeros(T, n, 23, device=dev)
    alive_log = torch.zeros(T, n, dtype=torch.bool, device=dev)
    runner._step = 0
    obs = observe(runner) if observe else runner.observations()
    t_end = T
    noise = action_noise(stochastic, dev, seed)
    with torch.no_grad():
        for t in range(T):
            s_r = env.obs["s_r"]
            feats[t] = torch.cat([s_r[:, 17:20], s_r[:, 5:17]], 1)
            alive_log[t] = alive
            obs, rewards, dones, info = runner.step(runner.policy.act_inference(obs, noise))
            if observe:
                obs = observe(runner)
            p_r_log[t], p_h_log[t] = runner.pairs_r[runner._step], runner.pairs_h[runner._step]
            a = alive.float()
            limit_count = -rewards["r_lim"] if not runner.cfg.env.reward.soft_limits else (rewards["r_lim"] < 0).float()
            sums[:, :4] += a[:, None] * torch.stack([rewards["r_cpd"], rewards["r_root"], tau.norm(dim=1), limit_count], 1)
            # planar speeds of the base and of the step's s̄_root, over the steps that did not end the episode
            # (there the observed base is already the reset one)
            m = (a * (~dones).float())[:, None]
            sums[:, 4:] += m * torch.stack([*env.planar_speeds(), torch.ones_like(a)], 1)
            steps += a
            upright |= alive & dones & info["time_outs"]
            alive &= ~dones
            if progress and (t % 50 == 0 or t == T - 1):
                progress(t + 1, T)
            if t % 25 == 24 and not bool(alive.any()):  # a sync every 25 steps, to stop once every episode ended
                t_end = t + 1
                break
    steps_np, sums_np = steps.cpu().numpy(), sums.cpu().numpy()
    dt = runner.cfg.env.policy_dt
    results = []
    for i in range(n):
        s = max(steps_np[i], 1.0)
        results.append(EpisodeResult(
            clip=motion.names[int(clip[i])], start_s=float(start[i]) / motion.cfg.rate_hz, steps=int(steps_np[i]),
            planned_steps=int(planned[i]), acr=float(sums_np[i, 0] / s), rtr=float(sums_np[i, 1] / s),
            upright=bool(upright[i]), torque_nm=float(sums_np[i, 2] / s),
            limit_violations_per_s=float(sums_np[i, 3] / (s * dt)),
            speed_mps=float(sums_np[i, 4] / max(sums_np[i, 6], 1.0)), ref_speed_mps=float(sums_np[i, 5] / max(sums_np[i, 6], 1.0)),
        ))  # fmt: skip
    live = alive_log[:t_end].cpu()
    div_mean, div_std, subset = diversity(feats[:t_end].cpu()[live].numpy(), div_subset, div_repeats)
    # the two factors of r_cpd = exp(-e_r2h) exp(-e_cycle) (Eq. 6), averaged over the evaluated steps like ACR:
    # how much of the correspondence the cycle term carries (r2h-only trains on the first factor alone)
    with torch.no_grad():
        live_dev = alive_log[:t_end]
        e_r2h, e_cycle = runner.mappers.errors(p_h_log[:t_end][live_dev], p_r_log[:t_end][live_dev])
        totals = {"r2h_factor": float(torch.exp(-e_r2h).mean()), "cycle_factor": float(torch.exp(-e_cycle).mean())}
    p_r, p_h = p_r_log[:t_end].cpu(), p_h_log[:t_end].cpu()
    poses = [(p_r[live[:, i], i].numpy(), p_h[live[:, i], i].numpy()) for i in range(n)]
    return Evaluation(str(runner.cfg.motion.motions or "synthetic"), method or runner.cfg.preset, results,
                      div_mean, div_std, subset, div_repeats, totals=totals, poses=poses,
                      actions=f"sampled, seed {seed}" if stochastic else "mean")


def correct_rate(evaluations: list[Evaluation], candidates: int = 4, epochs: int = 200, seed: int = 0) -> list[float]:
    """An automatic stand-in for the paper's user study (Correct Rate): can the human source of a robot motion
    be recognised among ``candidates`` clips (the true one and random others of other clips; chance =
    1 / candidates)?

    An evaluator R2H mapper (3 x 256 ReLU, standardised poses) is trained afresh on the (p_r, p_h) pairs of the
    rollouts of all compared methods together, so it favours no method. Two-fold cross-fitting: episodes are
    split by index parity, the mapper trained on one half scores the other, so a mapper that memorised a
    method's pairs cannot recognise them. For each scored episode each candidate clip's human poses over the
    episode's span (frame-aligned from the start, the last frame held) are compared with the mapper's
    prediction from the robot poses; the lowest mean squared error is the guess. Returns the accuracy of each
    evaluation (each episode one trial).
    """
    from .networks import mlp

    rng = np.random.default_rng(seed)
    everything = [(e, i) for e, ev in enumerate(evaluations) for i in range(len(ev.poses))]
    pr_all = np.concatenate([evaluations[e].poses[i][0] for e, i in everything])
    ph_all = np.concatenate([evaluations[e].poses[i][1] for e, i in everything])
    mu_r, sd_r, mu_h, sd_h = pr_all.mean(0), pr_all.std(0) + 1e-6, ph_all.mean(0), ph_all.std(0) + 1e-6
    correct, trials = np.zeros(len(evaluations)), np.zeros(len(evaluations))
    for fold in (0, 1):
        train = [(e, i) for e, i in everything if i % 2 != fold]
        x = torch.as_tensor((np.concatenate([evaluations[e].poses[i][0] for e, i in train]) - mu_r) / sd_r, dtype=torch.float32)
        y = torch.as_tensor((np.concatenate([evaluations[e].poses[i][1] for e, i in train]) - mu_h) / sd_h, dtype=torch.float32)
        gen = torch.Generator().manual_seed(seed + fold)
        torch.manual_seed(seed + fold)
        net = mlp(17, (256, 256, 256), 23, "relu")
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        for _ in range(epochs):
            for idx in torch.randperm(len(x), generator=gen).split(4096):
                loss = (net(x[idx]) - y[idx]).square().mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            for e, ev in enumerate(evaluations):
                humans = [(h - mu_h) / sd_h for _, h in ev.poses]
                for i, (p, _) in enumerate(ev.poses):
                    pool = [j for j in range(len(humans)) if ev.episodes[j].clip != ev.episodes[i].clip]
                    if i % 2 != fold or len(p) == 0 or len(pool) < candidates - 1:
                        continue
                    pred = net(torch.as_tensor((p - mu_r) / sd_r, dtype=torch.float32)).numpy()
                    errors = []
                    for j in [i, *rng.choice(pool, candidates - 1, replace=False)]:
                        h = humans[j][np.minimum(np.arange(len(pred)), len(humans[j]) - 1)]
                        errors.append(float(((h - pred) ** 2).mean()))
                    correct[e] += int(np.argmin(errors) == 0)
                    trials[e] += 1
    return [float(c / t) if t else float("nan") for c, t in zip(correct, trials)]

def write_report(ev: Evaluation, out_dir: str | Path) -> dict:
    """``metrics.json``, ``metrics.md`` and ``per_clip.csv`` in ``out_dir`` (each written atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = ev.summary()
    write_text_atomic(out / "metrics.json", json.dumps({"summary": summary, "episodes": [asdict(e) | {"completion": e.completion} for e in ev.episodes]}, indent=2) + "\n")
    lines = [
        f"# Evaluation: {ev.method}", "", f"Motions: {ev.source}; {summary['episodes']} episodes, {summary['steps']} steps "
        f"({'deterministic policy' if ev.actions == 'mean' else 'actions ' + ev.actions + ', as in training'}). DIV: subset {ev.div_subset}, {ev.div_repeats} repetitions (crossloco/evaluate.py).", "",
        "| ACR | DIV | RTR | upright | completion | torque [N m] | limit violations / s |", "|---|---|---|---|---|---|---|",
        f"| {summary['ACR']:.3f} | {summary['DIV']:.2f} ± {summary['DIV_std']:.2f} | {summary['RTR']:.3f} | {summary['upright']:.0%} | "
        f"{summary['completion']:.0%} | {summary['torque_Nm']:.1f} | {summary['limit_violations_per_s']:.3f} |", "",
        *([f"r_cpd = exp(-e_r2h) · exp(-e_cycle) (Eq. 6): mean factors {summary['r2h_factor']:.3f} and "
           f"{summary['cycle_factor']:.3f} over the evaluated steps.", ""] if "cycle_factor" in summary else []),
        (f"Locomotion (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average, {len(ev.locomotion())} episodes): RTR "
         f"{summary['RTR_locomotion']:.3f}, and the base covers {summary['speed_ratio_locomotion']:.0%} of s̄_root's distance."
         if summary["speed_ratio_locomotion"] is not None else
         f"No locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average)."), "",
        "| clip | start [s] | steps | ACR | RTR | upright | completion | torque | limits / s | speed / s̄_root [m/s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for e in ev.episodes:
        lines.append(f"| {e.clip} | {e.start_s:.1f} | {e.steps} | {e.acr:.3f} | {e.rtr:.3f} | {'yes' if e.upright else 'no'} | "
                     f"{e.completion:.0%} | {e.torque_nm:.1f} | {e.limit_violations_per_s:.3f} | {e.speed_mps:.2f} / {e.ref_speed_mps:.2f} |")
    write_text_atomic(out / "metrics.md", "\n".join(lines) + "\n")
    if ev.poses:
        with atomic_output(out / "poses.npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, p_r=np.concatenate([p for p, _ in ev.poses]), p_h=np.concatenate([h for _, h in ev.poses]),
                                    lengths=np.array([len(p) for p, _ in ev.poses]), clips=np.array([e.clip for e in ev.episodes]))
    with atomic_output(out / "per_clip.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["clip", "start_s", "steps", "planned_steps", "completion", "acr", "rtr", "upright", "torque_nm",
                        "limit_violations_per_s", "speed_mps", "ref_speed_mps"])
            for e in ev.episodes:
                w.writerow([e.clip, e.start_s, e.steps, e.planned_steps, f"{e.completion:.4f}", f"{e.acr:.5f}", f"{e.rtr:.5f}",
                            int(e.upright), f"{e.torque_nm:.3f}", f"{e.limit_violations_per_s:.4f}", f"{e.speed_mps:.4f}",
                            f"{e.ref_speed_mps:.4f}"])
    return summary


def compare_table(summaries: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """The paper's layout (rows: methods; columns: ACR, DIV, RTR, then the extras) as ``compare.md`` and a
    bar chart ``compare.png`` in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cr = all("correct_rate" in s for s in summaries)
    cyc = all("cycle_factor" in s for s in summaries)  # evaluations written before it was measured lack it
    spd = all(s.get("speed_ratio_locomotion") is not None for s in summaries)  # likewise, or no locomotion
    loc = all(s.get("RTR_locomotion") is not None for s in summaries)
    lines = ["| method | ACR | DIV | RTR | upright | completion | torque [N m] | limit violations / s |"
             + (" exp(-e_cycle) |" if cyc else "") + (" RTR, locomotion† |" if loc else "")
             + (" locomotion distance† |" if spd else "") + (" correct rate* |" if cr else ""),
             "|---|---|---|---|---|---|---|---|" + ("---|" if cyc else "") + ("---|" if loc else "") + ("---|" if spd else "")
             + ("---|" if cr else "")]
    for s in summaries:
        lines.append(f"| {s['method']} | {s['ACR']:.3f} | {s['DIV']:.2f} ± {s['DIV_std']:.2f} | {s['RTR']:.3f} | {s['upright']:.0%} | "
                     f"{s['completion']:.0%} | {s['torque_Nm']:.1f} | {s['limit_violations_per_s']:.3f} |"
                     + (f" {s['cycle_factor']:.3f} |" if cyc else "") + (f" {s['RTR_locomotion']:.3f} |" if loc else "")
                     + (f" {s['speed_ratio_locomotion']:.0%} |" if spd else "")
                     + (f" {s['correct_rate']:.0%} |" if cr else ""))
    if spd or loc:
        lines += ["", f"† on the locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average): RTR over their "
                  "steps, and the base's distance over s̄_root's (Evaluation.rtr_locomotion, Evaluation.speed_ratio)."]
    if cr:
        lines += ["", "\\* automatic stand-in for the paper's user study: the share of robot motions whose human source an "
                  "evaluator R2H mapper, trained on the rollouts of all methods together (two-fold cross-fitted), picks "
                  "out of 4 candidate clips (chance 25%; crossloco/evaluate.py `correct_rate`)."]
    md = out / "compare.md"
    write_text_atomic(md, "\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), constrained_layout=True)
    names = [s["method"] for s in summaries]
    colors = plt.cm.tab10(np.arange(len(names)) % 10)
    for ax, key in zip(axes, ("ACR", "DIV", "RTR")):
        vals = [s[key] for s in summaries]
        err = [s["DIV_std"] for s in summaries] if key == "DIV" else None
        ax.bar(names, vals, yerr=err, color=colors, capsize=4)
        ax.set_title(key)
        ax.grid(axis="y", alpha=0.3)
        for lbl in ax.get_xticklabels():
            lbl.set_rotation(20)
    png = out / "compare.png"
    with atomic_output(png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return md, png


def load_evaluation(out_dir: str | Path) -> Evaluation:
    """An :class:`Evaluation` back from the folder :func:`write_report` wrote (summary numbers and poses)."""
    out = Path(out_dir)
    data = json.loads((out / "metrics.json").read_text())
    summ = data["summary"]
    episodes = [EpisodeResult(**{k: v for k, v in e.items() if k != "completion"}) for e in data["episodes"]]
    poses = []
    if (out / "poses.npz").is_file():
        z = np.load(out / "poses.npz")
        cuts = np.cumsum(z["lengths"])[:-1]
        poses = list(zip(np.split(z["p_r"], cuts), np.split(z["p_h"], cuts)))
    totals = {k: summ[k] for k in ("r2h_factor", "cycle_factor") if k in summ}
    return Evaluation(summ["source"], summ["method"], episodes, summ["DIV"], summ["DIV_std"], summ["div_subset"],
                      summ["div_repeats"], totals=totals, poses=poses, actions=summ.get("actions", "mean"))
