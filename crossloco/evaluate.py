"""Evaluation of a trained policy: ACR, DIV and RTR (the paper's Table 1) and the health of the motion.

Every clip of the motion set is played from its start (``episodes`` > 1 adds starts spread evenly over the
clip) with the deterministic policy (mean action), one env per (clip, start), until the clip ends, the
episode length passes or the robot falls. Per step the env gives r_cpd (from the run's own mappers), r_root,
the joint torques and the joint-limit count; per episode:

* ACR: mean r_cpd over its steps; RTR: mean r_root (paper Sec. 5.2).
* upright: the episode ended by clip end or time-out, not by a fall; completion: the share of the planned
  steps it ran.
* torque: mean ||tau|| [N m]; limit violations: joints outside their limits, summed over steps, per second.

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
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import warp as wp

from .io import atomic_output, write_text_atomic

__all__ = ["EpisodeResult", "Evaluation", "evaluate", "diversity", "write_report", "compare_table"]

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
    totals: dict = field(default_factory=dict)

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
            "div_subset": self.div_subset, "div_repeats": self.div_repeats,
        }  # fmt: skip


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
             div_repeats: int = 10, progress=None) -> Evaluation:
    """Play every clip of ``runner.motion`` (a :class:`crossloco.runner.Runner`, e.g. from ``Runner.from_policy``
    with ``num_envs = clips x episodes``) as described in the module docstring."""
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
    motion.clip_t.copy_(clip.int())
    motion.anchor_t.copy_(start)
    motion.frame_t.copy_(start)
    env.reset()
    runner._sync_episode_limits(None)
    planned = env.episode_limit_t.clone().long()
    T = int(planned.max())

    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = torch.zeros(n, device=dev)
    sums = torch.zeros(n, 4, device=dev)  # r_cpd, r_root, |tau|, limit count
    upright = torch.zeros(n, dtype=torch.bool, device=dev)
    tau = wp.to_torch(env.tau)
    feats = []
    obs = runner.observations()
    with torch.no_grad():
        for t in range(T):
            s_r = env.obs["s_r"]
            feats.append(torch.cat([s_r[:, 17:20], s_r[:, 5:17]], 1)[alive].cpu())  # Psi(s_r) before the step
            obs, rewards, dones, info = runner.step(runner.policy.act_inference(obs))
            a = alive.float()
            limit_count = -rewards["r_lim"] if not runner.cfg.env.reward.soft_limits else (rewards["r_lim"] < 0).float()
            sums += a[:, None] * torch.stack([rewards["r_cpd"], rewards["r_root"], tau.norm(dim=1), limit_count], 1)
            steps += a
            ended = alive & dones
            upright |= ended & info["time_outs"]
            alive &= ~dones
            if progress and (t % 50 == 0 or t == T - 1):
                progress(t + 1, T)
            if not bool(alive.any()):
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
        ))  # fmt: skip
    div_mean, div_std, subset = diversity(torch.cat(feats).numpy(), div_subset, div_repeats)
    return Evaluation(str(runner.cfg.motion.motions or "synthetic"), method or runner.cfg.preset, results,
                      div_mean, div_std, subset, div_repeats)


def write_report(ev: Evaluation, out_dir: str | Path) -> dict:
    """``metrics.json``, ``metrics.md`` and ``per_clip.csv`` in ``out_dir`` (each written atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = ev.summary()
    write_text_atomic(out / "metrics.json", json.dumps({"summary": summary, "episodes": [asdict(e) | {"completion": e.completion} for e in ev.episodes]}, indent=2) + "\n")
    lines = [
        f"# Evaluation: {ev.method}", "", f"Motions: {ev.source}; {summary['episodes']} episodes, {summary['steps']} steps "
        f"(deterministic policy). DIV: subset {ev.div_subset}, {ev.div_repeats} repetitions (crossloco/evaluate.py).", "",
        "| ACR | DIV | RTR | upright | completion | torque [N m] | limit violations / s |", "|---|---|---|---|---|---|---|",
        f"| {summary['ACR']:.3f} | {summary['DIV']:.2f} ± {summary['DIV_std']:.2f} | {summary['RTR']:.3f} | {summary['upright']:.0%} | "
        f"{summary['completion']:.0%} | {summary['torque_Nm']:.1f} | {summary['limit_violations_per_s']:.3f} |", "",
        "| clip | start [s] | steps | ACR | RTR | upright | completion | torque | limits / s |", "|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for e in ev.episodes:
        lines.append(f"| {e.clip} | {e.start_s:.1f} | {e.steps} | {e.acr:.3f} | {e.rtr:.3f} | {'yes' if e.upright else 'no'} | "
                     f"{e.completion:.0%} | {e.torque_nm:.1f} | {e.limit_violations_per_s:.3f} |")
    write_text_atomic(out / "metrics.md", "\n".join(lines) + "\n")
    with atomic_output(out / "per_clip.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["clip", "start_s", "steps", "planned_steps", "completion", "acr", "rtr", "upright", "torque_nm", "limit_violations_per_s"])
            for e in ev.episodes:
                w.writerow([e.clip, e.start_s, e.steps, e.planned_steps, f"{e.completion:.4f}", f"{e.acr:.5f}", f"{e.rtr:.5f}",
                            int(e.upright), f"{e.torque_nm:.3f}", f"{e.limit_violations_per_s:.4f}"])
    return summary


def compare_table(summaries: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """The paper's layout (rows: methods; columns: ACR, DIV, RTR, then the extras) as ``compare.md`` and a
    bar chart ``compare.png`` in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| method | ACR | DIV | RTR | upright | completion | torque [N m] | limit violations / s |", "|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(f"| {s['method']} | {s['ACR']:.3f} | {s['DIV']:.2f} ± {s['DIV_std']:.2f} | {s['RTR']:.3f} | {s['upright']:.0%} | "
                     f"{s['completion']:.0%} | {s['torque_Nm']:.1f} | {s['limit_violations_per_s']:.3f} |")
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

