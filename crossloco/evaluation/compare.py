"""Comparison of methods over seeds: the paper's Table 1 layout, intervals, and the correct-rate stand-in.

Evaluations (:class:`crossloco.evaluation.evaluate.Evaluation`) with the same method name are seeds of one method
(:func:`method_rows`): per method and split the mean over seeds with a 95% t interval, and for ACR and RTR a 95%
percentile bootstrap interval over clips (:mod:`crossloco.evaluation.stats`). :func:`compare_table` writes them as
compare.md, compare.json and compare.png.

Paired against a baseline (:func:`paired_rows`): every evaluation on one motion set plays the same episodes (clip and
start), so each method's ACR and RTR can be set against the baseline's episode by episode.

Correct rate (:func:`correct_rate`): an automatic stand-in for the paper's user study, in its direction (one
human clip, four robot motions of one method), judged by a mapper never trained on the method's own rollouts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from crossloco.config import LOCOMOTION_SPEED
from crossloco.core.io import atomic_output, write_text_atomic

from .diversity import WINDOW_STEPS
from .evaluate import Evaluation, finite_or_none, method_groups, nan_if_none, ordered_splits
from .judge import planned_acr
from .report import format_interval
from .stats import BOOTSTRAP_RESAMPLES, bootstrap_interval, bootstrap_mean_interval, seed_cell, seed_interval

__all__ = ["correct_rate", "method_rows", "paired_rows", "compare_table"]

JUDGE_BATCH = 4096  # pairs per Adam step of the correct-rate judge



class _Judge:
    """An evaluator R2H mapper mu(p_r) -> p_h, in the pose statistics of the rollouts it was trained on."""

    def __init__(self, net, mu_r, sd_r, mu_h, sd_h):
        self.net, self.mu_r, self.sd_r, self.mu_h, self.sd_h = net, mu_r, sd_r, mu_h, sd_h

    def human(self, p_h: np.ndarray) -> np.ndarray:
        """Human poses, standardised (the space the judge compares in)."""
        return (p_h - self.mu_h) / self.sd_h

    def __call__(self, p_r: np.ndarray) -> np.ndarray:
        """The predicted human poses of robot poses (T, 17), standardised like :meth:`human`."""
        with torch.no_grad():
            return self.net(torch.as_tensor((p_r - self.mu_r) / self.sd_r, dtype=torch.float32)).numpy()


def _fit_judge(p_r: np.ndarray, p_h: np.ndarray, epochs: int, seed: int) -> _Judge:
    """Train an evaluator R2H mapper (3 x 256 ReLU, the paper's mapper size) on pairs (p_r (M, 17), p_h (M, 23)),
    both standardised by their own statistics: Adam 1e-3, mini-batches of :data:`JUDGE_BATCH`, ``epochs`` passes."""
    from crossloco.learn.networks import mlp

    mu_r, sd_r, mu_h, sd_h = p_r.mean(0), p_r.std(0) + 1e-6, p_h.mean(0), p_h.std(0) + 1e-6
    x = torch.as_tensor((p_r - mu_r) / sd_r, dtype=torch.float32)
    y = torch.as_tensor((p_h - mu_h) / sd_h, dtype=torch.float32)
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = mlp(p_r.shape[1], (256, 256, 256), p_h.shape[1], "relu")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=gen).split(JUDGE_BATCH):
            loss = (net(x[idx]) - y[idx]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return _Judge(net.eval(), mu_r, sd_r, mu_h, sd_h)


def correct_rate(evaluations: list[Evaluation], candidates: int = 4, epochs: int = 200, seed: int = 0,
                 max_steps: int = 1000) -> list[dict]:
    """An automatic stand-in for the paper's user study (Correct Rate, Sec. 5.2), in the paper's direction:
    given one human clip, which of ``candidates`` robot motions of the same method (the one played from that
    clip and ``candidates - 1`` from other clips, drawn at random from the same evaluation; chance =
    1 / candidates) was made from it?

    The judge is an evaluator R2H mapper (3 x 256 ReLU on standardised poses, :func:`_fit_judge`). The judge of
    method M is trained on the pooled (p_r, p_h) pairs of every other method's rollouts (leave one method out;
    evaluations with the same ``method`` are seeds of one method and are all left out), so it never saw M's
    robot motion and cannot reward M for what M's own mappers learned to decode. Each candidate's robot poses are
    mapped to human poses and compared with the given clip's over their common span (the first frames, as many
    as the shortest of the clip and the four motions); the lowest mean squared error in the human pose space is
    the judge's pick, a tie shared (1/k credit for a k-way tie that includes the true motion, so a method whose
    robot motion is the same for every clip scores exactly chance). Each episode is one trial.

    Why R2H rather than H2R: the comparison then happens in the human pose space, the same clips in the same
    units for every method, so a method with small robot motions gets no smaller errors; and a user faced with
    four robot motions asks of each whether it could come from the given human motion, which is the R2H question.

    What it measures: whether a pose map learned from the other methods' robot motion can tell the method's robot
    motions apart by their human source. What it does not: human judgement (the paper's 15 subjects), or the
    quality of a transfer that differs from the other methods' correspondence (it depends on the pool of other
    methods). With one method there are no other methods: NaN.

    The judge trains for ``epochs`` passes over its pairs, at most ``max_steps`` Adam steps (a pool of 15 runs on 51
    long clips holds ~400k pairs: 200 passes would take hours on a CPU, and 1000 steps of 4096 pairs already see
    each pair ~10 times).

    Returns, per evaluation, ``{"all": rate, <split>: rate, ...}`` (the trials whose human clip is in that split).
    """
    methods = list(method_groups(evaluations))
    out = [{"all": float("nan")} for _ in evaluations]
    if len(methods) < 2:
        return out
    rng = np.random.default_rng(seed)
    for m, method in enumerate(methods):
        pool = [ev for ev in evaluations if ev.method != method and ev.poses]
        if not pool:
            continue
        p_r = np.concatenate([p for ev in pool for p, _ in ev.poses])
        passes = min(epochs, max(1, max_steps // -(-len(p_r) // JUDGE_BATCH)))
        judge = _fit_judge(p_r, np.concatenate([h for ev in pool for _, h in ev.poses]), passes, seed + m)
        for k, ev in enumerate(evaluations):
            if ev.method == method:
                out[k] = _identify(ev, judge, candidates, rng)
    return out


def _identify(ev: Evaluation, judge: _Judge, candidates: int, rng) -> dict:
    """The trials of :func:`correct_rate` on one evaluation: accuracy over all trials and per split, and under
    ``"credits"`` each trial's credit per split (1 for the right pick, 1/k for a k-way tie with it, else 0)."""
    played = [i for i, (p, _) in enumerate(ev.poses) if len(p)]
    preds = {i: judge(ev.poses[i][0]) for i in played}
    credit: dict[str, list[float]] = {"all": []}
    for i in played:
        others = [j for j in played if ev.episodes[j].clip != ev.episodes[i].clip]
        if len(others) < candidates - 1:
            continue
        shown = [i, *rng.choice(others, candidates - 1, replace=False)]
        span = min(len(ev.poses[i][1]), *(len(preds[j]) for j in shown))
        human = judge.human(ev.poses[i][1][:span])
        err = np.array([((human - preds[j][:span]) ** 2).mean() for j in shown])
        best = np.isclose(err, err.min(), rtol=1e-9, atol=0.0)
        c = float(best[0]) / best.sum()
        credit["all"].append(c)
        credit.setdefault(ev.episodes[i].split, []).append(c)
    return {**{k: float(np.mean(v)) if v else float("nan") for k, v in credit.items()}, "credits": credit}


# the per-split figures of the comparison (mean over seeds, t interval) and the extras over all clips
ROW_KEYS = ("ACR", "DIV", "DIV_windows", "RTR", "MF", "ACR_played", "RTR_played", "upright", "completion")
JUDGE_KEYS = {"judge_ACR": "judge", "judge_ACR_lomo": "lomo"}  # method_rows' cell -> judge_scores' episodes
EXTRA_KEYS = ("torque_Nm", "limit_violations_per_s", "r2h_factor", "cycle_factor", "RTR_locomotion",
              "speed_ratio_locomotion")


def method_rows(evaluations: list[Evaluation], correct_rates: list[dict] | None = None,
                resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, judged: dict | None = None) -> list[dict]:
    """One row per method (evaluations with the same ``method`` are its seeds, in the order they first come):
    ``{"method", "seeds", "splits": {split: {"episodes", KEY: {"mean", "ci95", ...}}}, "extras": {...}}`` with
    split "all" and each split present. Each KEY of :data:`ROW_KEYS` (and "correct_rate" when given) has the mean
    over seeds and ``ci95``, its 95% t interval over seeds (None for one seed); ACR and RTR also have
    ``bootstrap95`` (:func:`bootstrap_interval` over clips, paired over seeds); DIV and DIV_windows also
    ``sd_repeats``, the mean s.d. over its subset repetitions. Each of :data:`EXTRA_KEYS` (over all clips) has its
    mean and ``ci95`` too.
    With ``judged`` (:func:`crossloco.evaluation.judge.judge_scores`), "judge_ACR" (and "judge_ACR_lomo") likewise:
    the common judge's ACR per seed, with the bootstrap over clips."""
    rows = []
    for method, ks in method_groups(evaluations).items():
        evs = [evaluations[k] for k in ks]
        summaries = [ev.summary() for ev in evs]
        names = ["all", *ordered_splits(s for ev in evs for s in ev.split_names())]
        splits = {}
        for name in names:
            parts = [s if name == "all" else s["splits"].get(name) for s in summaries]
            seeds = [p for p in parts if p]
            cell = {"episodes": int(sum(p["episodes"] for p in seeds)), "seeds": len(seeds)}
            keys = ROW_KEYS + (("correct_rate",) if correct_rates else ())
            for key in keys:
                vals = ([correct_rates[k].get(name, float("nan")) for k, p in zip(ks, parts) if p] if key == "correct_rate"
                        else [nan_if_none(p.get(key)) for p in seeds])
                cell[key] = seed_cell(vals)
            for key, which in JUDGE_KEYS.items():
                if judged and judged.get(which):
                    eps = [[e for e in judged[which][k] if name == "all" or e.split == name] for k in ks]
                    cell[key] = seed_cell([planned_acr(g) for g in eps if g])
                    cell[key]["bootstrap95"] = list(bootstrap_interval([g for g in eps if g], "acr_played", resamples, seed))
            for key, attr in (("ACR", "acr_played"), ("RTR", "rtr_played")):
                eps = [[e for e in ev.episodes if name == "all" or e.split == name] for ev in evs]
                cell[key]["bootstrap95"] = list(bootstrap_interval(eps, attr, resamples, seed))
            if correct_rates:  # over the judge's trials of every seed
                trials = [correct_rates[k].get("credits", {}).get(name, []) for k in ks]
                cell["correct_rate"]["bootstrap95"] = list(bootstrap_mean_interval(trials, resamples, seed))
            cell["DIV"]["sd_repeats"] = finite_or_none(seed_interval([nan_if_none(p["DIV_std"]) for p in seeds])[0])
            cell["DIV_windows"]["sd_repeats"] = finite_or_none(
                seed_interval([nan_if_none(p.get("DIV_windows_std")) for p in seeds])[0])
            splits[name] = cell
        extras = {key: seed_cell([nan_if_none(s.get(key)) for s in summaries]) for key in EXTRA_KEYS}
        rows.append({"method": method, "seeds": len(evs), "splits": splits, "extras": extras})
    return rows


PAIRED_KEYS = ("acr", "rtr")  # EpisodeResult's planned-step means, a fall's unplayed steps counting 0


def paired_rows(evaluations: list[Evaluation], baseline: str, resamples: int = BOOTSTRAP_RESAMPLES,
                seed: int = 0) -> list[dict]:
    """Every other method against ``baseline``, episode by episode. Episodes match by (clip, start), and the
    episodes of a clip that start at the same time (a clip too short for several starts) count once; an episode's
    value for a method is the mean over its seeds and such repeats. Per split and key of
    :data:`PAIRED_KEYS`: ``mean_diff``, the mean over matched episodes of method - baseline; ``bootstrap95``, a 95%
    percentile bootstrap interval of that mean (clips resampled with replacement); ``share_higher``, the share of
    matched episodes where the method's value is the higher. ValueError (one line) for a baseline that is not a
    method, a method that shares no episode with it, or one that puts a clip in another split."""
    by_method = {m: [evaluations[k] for k in ks] for m, ks in method_groups(evaluations).items()}
    if baseline not in by_method:
        raise ValueError(f"baseline '{baseline}' is none of the methods compared ({', '.join(by_method)})")

    def episode_means(evs: list[Evaluation]) -> dict[tuple, dict]:
        acc: dict[tuple, list] = {}
        for ev in evs:
            for e in ev.episodes:
                acc.setdefault(e.start_key, []).append(e)
        return {k: {"split": es[0].split, **{key: float(np.mean([getattr(e, key) for e in es])) for key in PAIRED_KEYS}}
                for k, es in acc.items()}

    base = episode_means(by_method[baseline])
    rows = []
    for method, evs in by_method.items():
        if method == baseline:
            continue
        mine = episode_means(evs)
        common = [k for k in mine if k in base]
        if not common:
            raise ValueError(f"'{method}' and the baseline '{baseline}' played no episode in common (other motion sets?)")
        split_apart = sorted({k[0] for k in common if mine[k]["split"] != base[k]["split"]})
        if split_apart:  # a clip held out by one and trained on by the other: its rows would mix the two
            raise ValueError(f"'{method}' and the baseline '{baseline}' split the clips differently "
                             f"({', '.join(split_apart[:3])}{', ...' if len(split_apart) > 3 else ''})")
        splits = {}
        for name in ["all", *ordered_splits(base[k]["split"] for k in common)]:
            keys = [k for k in common if name == "all" or base[k]["split"] == name]
            cell = {"episodes": len(keys)}
            for key in PAIRED_KEYS:
                d = np.array([mine[k][key] - base[k][key] for k in keys])
                cell[key.upper()] = {"mean_diff": float(d.mean()), "share_higher": float((d > 0).mean()),
                                     "bootstrap95": list(bootstrap_mean_interval([d], resamples, seed,
                                                                                 clips=[[k[0] for k in keys]]))}
            splits[name] = cell
        rows.append({"method": method, "baseline": baseline, "splits": splits})
    return rows


def _cell(c: dict, spec: str = ".3f", pct: bool = False) -> str:
    """mean ± t half width (several seeds) [bootstrap interval] for one figure of :func:`method_rows`."""
    scale, spec = (100.0, ".0f") if pct else (1.0, spec)
    unit = "%" if pct else ""
    if c["mean"] is None:
        return "–"
    s = f"{c['mean'] * scale:{spec}}{unit}"
    if c.get("ci95"):
        s += f" ± {(c['ci95'][1] - c['mean']) * scale:{spec}}{unit}"
    elif c.get("sd_repeats") is not None:
        s += f" (s.d. {c['sd_repeats']:{spec}})"
    if c.get("bootstrap95") and all(math.isfinite(v) for v in c["bootstrap95"]):
        s += " " + format_interval([v * scale for v in c["bootstrap95"]], spec)
    return s


def compare_table(evaluations: list[Evaluation], out_dir: str | Path, correct_rates: list[dict] | None = None,
                  resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, notes: tuple[str, ...] = (),
                  paired: list[dict] = (), judged: dict | None = None) -> tuple[Path, Path]:
    """The paper's layout (rows: methods, one per split; columns: ACR, DIV, RTR, then the extras) over seeds
    (:func:`method_rows`) as ``compare.md``, the same numbers as ``compare.json``, and a bar chart with the 95%
    intervals ``compare.png`` in ``out_dir``; with ``paired`` (:func:`paired_rows`) also every other method against
    the baseline episode by episode; with ``judged`` (:func:`crossloco.evaluation.judge.judge_scores`) the common
    judge's ACR beside each method's own, and the judge's fit in compare.json; ``notes`` end the table's text (e.g. why a column is absent). Returns the paths
    of the table and the chart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = method_rows(evaluations, correct_rates, resamples, seed, judged)
    cr = bool(correct_rates)
    jk = [k for k, which in JUDGE_KEYS.items() if judged and judged.get(which)]  # the judge's columns present
    mf = any(row["splits"]["all"]["MF"]["mean"] is not None for row in rows)
    heads = {"judge_ACR": "judge-ACR‡", "judge_ACR_lomo": "judge-ACR, LOMO‡"}
    lines = ["| method | clips | seeds | own ACR | " + "".join(f"{heads[k]} | " for k in jk) + "DIV | RTR |"
             + (" MF§ |" if mf else "") + (" correct rate* |" if cr else "")
             + " ACR, played | RTR, played | upright | completion | episodes |",
             "|---|---|---|---|" + "---|" * len(jk) + "---|---|" + ("---|" if mf else "") + ("---|" if cr else "")
             + "---|---|---|---|---|"]
    for row in rows:
        for name, c in row["splits"].items():
            if name == "all":
                continue  # every episode is in one split; compare.json keeps the figures over all clips
            lines.append(f"| {row['method']} | {name} | {c['seeds']} | {_cell(c['ACR'])} | "
                         + "".join(f"{_cell(c[k])} | " for k in jk)
                         + f"{_cell(c['DIV'], '.2f')} | {_cell(c['RTR'])} |" + (f" {_cell(c['MF'])} |" if mf else "")
                         + (f" {_cell(c['correct_rate'], pct=True)} |" if cr else "")
                         + f" {_cell(c['ACR_played'])} | {_cell(c['RTR_played'])} | {_cell(c['upright'], pct=True)} | "
                         f"{_cell(c['completion'], pct=True)} | {c['episodes']} |")
    extras = [k for k in EXTRA_KEYS if all(row["extras"][k]["mean"] is not None for row in rows)]
    labels = {"torque_Nm": "torque [N m]", "limit_violations_per_s": "limit violations / s", "r2h_factor": "exp(-e_r2h)",
              "cycle_factor": "exp(-e_cycle)",
              "RTR_locomotion": "RTR, locomotion†", "speed_ratio_locomotion": "locomotion distance†"}
    if extras:
        lines += ["", "All clips, mean over seeds (± the half width of its 95% t interval, with several seeds):", "",
                  "| method | " + " | ".join(labels[k] for k in extras) + " |", "|---|" + "---|" * len(extras)]
        spec = {"torque_Nm": ".1f"}
        lines += [f"| {row['method']} | " + " | ".join(_cell(row["extras"][k], spec.get(k, ".3f"), pct=k == "speed_ratio_locomotion")
                                                     for k in extras) + " |" for row in rows]
    lines += ["", "ACR, RTR: means over the planned steps of each episode, the steps after a fall counting 0 (\"played\": "
              "over the played steps only). DIV: mean paired distance of the raw features (root velocity [m/s], joint "
              "angles [rad]) of two random subsets of steps (crossloco/evaluation/evaluate.py); compare.json also holds "
              f"DIV_windows, over whole {WINDOW_STEPS}-step windows of locomotion only, as the authors' code computes it "
              "(crossloco/evaluation/diversity.py). Each cell: the mean over seeds; "
              "± the half width of its 95% t interval over seeds (mean ± t_{0.975,n-1} s/√n, with several seeds); in "
              f"brackets a 95% percentile bootstrap interval over clips ({resamples} resamples); DIV with one seed: "
              "(s.d.) over its subset repetitions. clips: train = the clips the policy trained on, held-out = never "
              "trained on."]
    if any(k in extras for k in ("RTR_locomotion", "speed_ratio_locomotion")):
        lines += ["", f"† on the locomotion episodes (s̄_root at ≥ {LOCOMOTION_SPEED} m/s on average): RTR over their "
                  "planned steps, and the base's distance over s̄_root's (Evaluation.rtr_locomotion, Evaluation.speed_ratio)."]
    if cr:
        lines += ["", "\\* automatic stand-in for the paper's user study, in its direction: given one human clip, the share "
                  "of trials in which an evaluator R2H mapper picks the robot motion played from it among 4 robot "
                  "motions of the same method (the other 3 from other clips; chance 25%). The judge of each method is "
                  "trained only on the other methods' rollouts (leave one method out). It measures whether a pose map "
                  "learned from the other methods' robot motion tells this method's robot motions apart by their human "
                  "source; it is not human judgement, and it depends on the pool of other methods (undefined, –, with "
                  "one method). In brackets a 95% percentile bootstrap interval over its trials. "
                  "crossloco/evaluation/compare.py `correct_rate`."]
    if paired:
        lines += ["", f"Against {paired[0]['baseline']}, episode by episode (matched by clip and start, an episode "
                  "repeated from the same start counting once; each method's value of an episode is its mean over "
                  "seeds):", "",
                  "| method | clips | episodes | ΔACR | ACR higher in | ΔRTR | RTR higher in |", "|---|---|---|---|---|---|---|"]
        for row in paired:
            for name, c in row["splits"].items():
                if name == "all":
                    continue
                lines.append(f"| {row['method']} | {name} | {c['episodes']} | " + " | ".join(
                    f"{c[k]['mean_diff']:+.3f} {format_interval(c[k]['bootstrap95'], '+.3f')} | {c[k]['share_higher']:.0%}"
                    for k in ("ACR", "RTR")) + " |")
        lines += ["", "Δ: the mean over the matched episodes of the method's value minus the baseline's (each episode's "
                  "mean over its planned steps, a fall's unplayed steps counting 0), in brackets a 95% percentile "
                  f"bootstrap interval over their clips ({resamples} resamples); higher in: the share of the matched "
                  "episodes where the method's value is the higher. crossloco/evaluation/compare.py `paired_rows`."]
    if jk:
        fit = judged["fit"]
        lines += ["", "‡ the common judge (crossloco/evaluation/judge.py): one R2H / H2R pair fitted after the "
                  f"policies on the pooled rollouts of every compared method on the training clips ({fit['pairs_per_method']} "
                  "pairs from each), frozen, scoring every method's episodes with Eq. 8 like ACR; \"own ACR\" is scored by "
                  "each method's own mappers. LOMO: each method scored by a judge fitted on the other methods alone. "
                  "The judge's fit (mean e_r2h / e_cycle, standardised, 1 = the mean pose's error): "
                  f"{_errors_text(fit['validation'])} on training-clip pairs it did not fit"
                  + (f", {_errors_text(fit['held_out'])} on the held-out clips." if fit.get("held_out") else ".")]
    if mf:
        lines += ["", "§ MF, motion following (crossloco/evaluation/following.py), no learned model: the mean over the "
                  "forward velocity, lateral velocity and heading rate of Lin's concordance between the robot's root "
                  "signal and s̄_root's over the played steps (1 = equal, 0 = unrelated, e.g. standing still)."]
    for note in notes:
        lines += ["", note]
    md = out / "compare.md"
    write_text_atomic(md, "\n".join(lines) + "\n")
    table = {"methods": rows, **({"paired": list(paired)} if paired else {}),
             **({"judge_fit": judged["fit"], "judge_lomo_fits": judged.get("lomo_fits", {})} if jk else {})}
    write_text_atomic(out / "compare.json", json.dumps(table, indent=2) + "\n")
    png = out / "compare.png"
    _compare_chart(rows, png, plt)
    if jk:
        _tradeoff_chart(rows, out / "tradeoff.png", plt)
    return md, png


def _tradeoff_chart(rows: list[dict], png: Path, plt, split: str = "held-out") -> None:
    """What the correspondence costs: the common judge's ACR of each method against its RTR, DIV and MF on
    ``split``'s clips (all clips where there is no such split), means over seeds with their 95% t intervals."""
    keys = [k for k in ("RTR", "DIV", "MF") if any(r["splits"].get(split, r["splits"]["all"])[k]["mean"] is not None
                                                   for r in rows)]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8), constrained_layout=True, squeeze=False)
    for ax, key in zip(axes[0], keys):
        for j, row in enumerate(rows):
            c = row["splits"].get(split, row["splits"]["all"])
            x, y = c[key], c["judge_ACR"]
            if x["mean"] is None or y["mean"] is None:
                continue
            err = lambda v: None if not v.get("ci95") else [[v["mean"] - v["ci95"][0]], [v["ci95"][1] - v["mean"]]]  # noqa: E731
            ax.errorbar(x["mean"], y["mean"], xerr=err(x), yerr=err(y), fmt="o", capsize=3, color=plt.cm.tab10(j % 10),
                        label=f"{row['method']} (n={row['seeds']})")
        ax.set_xlabel(f"{key}, {split}")
        ax.set_ylabel(f"judge-ACR, {split}")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Higher is better on every axis; error bars: 95% t intervals over seeds (n >= 2)", fontsize=9)
    with atomic_output(png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _errors_text(e: dict) -> str:
    return "–" if e.get("e_r2h") is None else f"{e['e_r2h']:.3f} / {e['e_cycle']:.3f} ({e['pairs']} pairs)"


def _compare_chart(rows: list[dict], png: Path, plt) -> None:
    """ACR, DIV, RTR per method, one bar per split; error bars: the 95% t interval over seeds (several seeds),
    else the bootstrap interval over clips (ACR, RTR) or the s.d. over subset repetitions (DIV)."""
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), constrained_layout=True)
    splits = [s for s in dict.fromkeys(n for row in rows for n in row["splits"]) if s != "all"] or ["all"]
    x = np.arange(len(rows))
    width = 0.8 / len(splits)
    for ax, key in zip(axes, ("ACR", "DIV", "RTR")):
        for j, name in enumerate(splits):
            means, lo, hi = [], [], []
            for row in rows:
                c = row["splits"].get(name, {}).get(key, {"mean": None})
                m = c["mean"] if c["mean"] is not None else float("nan")
                iv = c.get("ci95") or c.get("bootstrap95")
                if iv is None and c.get("sd_repeats") is not None:
                    iv = [m - c["sd_repeats"], m + c["sd_repeats"]]
                iv = iv if iv is not None else [m, m]
                means.append(m)
                lo.append(max(m - iv[0], 0.0) if math.isfinite(m) else 0.0)
                hi.append(max(iv[1] - m, 0.0) if math.isfinite(m) else 0.0)
            ax.bar(x + (j - (len(splits) - 1) / 2) * width, means, width, yerr=[lo, hi], capsize=3,
                   label=name, color=plt.cm.tab10(j % 10), hatch="//" if name == "held-out" else None)
        ax.set_title(key)
        ax.set_xticks(x, [f"{row['method']} (n={row['seeds']})" for row in rows], rotation=20)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("95% intervals: t over seeds (n ≥ 2), else bootstrap over clips (DIV: s.d. over repetitions)", fontsize=9)
    with atomic_output(png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
