"""One judge for every method: the correspondence of each method's robot motion scored by mappers that none of the
compared methods trained (judge-ACR).

A method's own ACR is scored by the R2H / H2R mappers it co-trained, and CrossLoco's policy was rewarded by those
very mappers, so its own ACR is partly its training objective. The judge is a fresh R2H / H2R pair (the paper's
mappers, Eqs. 6-7, trained with the cycle's gradient stopped at H2R as in the authors' code) fitted once, after
the policies, on the pooled (p_r, p_h) pairs of every compared method's rollouts on the *training* clips, the
same number of pairs from each method, then frozen. It scores every method's episodes with Eq. 8 in full,

    r_judge = exp(-e_r2h - e_cycle),    judge-ACR = sum_i sum_{t < T_i} r_judge / sum_i P_i

(the planned steps P_i, a fall's unplayed steps counting 0, as ACR: :mod:`crossloco.evaluation.evaluate`), on the
held-out clips above all, which the judge never saw. The leave-one-method-out variant ("judge-ACR, LOMO") scores
each method with a judge fitted on the other methods' rollouts alone, so that no method is judged by a model that
saw its own motion; it needs three methods or more (two leave a single method to learn from).

What it measures: whether one map from robot poses to human poses, learnt from all the methods' motion, can tell
which human pose a robot pose came from. What it does not: it depends on the pool of compared methods, and a
method whose robot motion ignores the human (the same gait for every clip) leaves the judge only the mean human
pose to predict, which scores exp(-1 - e_cycle) per step or less in the standardised distance.

The judge's fit is reported (:class:`JudgeFit`): e_r2h and e_cycle on a share of the training-clip pairs it did not
fit (its generalisation to unseen pairs of seen clips) and on the held-out clips' pairs; 1 is the error of
predicting the mean pose.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch

from crossloco.config import NetworkConfig
from crossloco.learn.mappers import ACR_MODE, Mappers, score_pairs
from crossloco.motion.clips import HELD_OUT, TRAIN
from crossloco.motion.human import P_H_DIM
from crossloco.sim.layout import P_R_DIM

from .evaluate import EpisodeResult, Evaluation, _planned_mean, method_groups

__all__ = ["JudgeFit", "fit_judge", "judge_episodes", "judge_scores", "JUDGE_STEPS"]

JUDGE_STEPS = 1500  # Adam steps of the judge (mini-batches of JUDGE_BATCH): ~20 passes over a 9-run pool's pairs
JUDGE_BATCH = 1024
JUDGE_HIDDEN = (256, 256, 256)  # the paper's mapper width (our training mappers are 3 x 512)
VALIDATION_SHARE = 0.1  # of the pooled training-clip pairs, kept out of the fit to measure it


@dataclass
class JudgeFit:
    """How well a judge fits: mean e_r2h and e_cycle (standardised, 1 = the mean pose's error) on pairs of the
    training clips it did not fit (``validation``) and on the held-out clips' pairs (``held_out``, None without)."""

    methods: list[str]
    pairs_per_method: int
    steps: int
    validation: dict
    held_out: dict | None = None
    train: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _split_pairs(ev: Evaluation, split: str) -> tuple[np.ndarray, np.ndarray]:
    """(p_r (M, 17), p_h (M, 23)): the played pairs of ``ev``'s episodes on ``split``'s clips."""
    pr = [p for (p, _), e in zip(ev.poses, ev.episodes) if e.split == split and len(p)]
    ph = [h for (p, h), e in zip(ev.poses, ev.episodes) if e.split == split and len(p)]
    if not pr:
        return np.zeros((0, P_R_DIM), np.float32), np.zeros((0, P_H_DIM), np.float32)
    return np.concatenate(pr), np.concatenate(ph)


def _by_method(evaluations: list[Evaluation]) -> dict[str, list[Evaluation]]:
    """The evaluations of each method (its seeds), methods in the order they first come."""
    return {m: [evaluations[k] for k in ks] for m, ks in method_groups(evaluations).items()}


def _errors(mappers: Mappers, p_r: np.ndarray, p_h: np.ndarray) -> dict:
    """Mean e_r2h and e_cycle of the pairs, and how many (None for no pairs)."""
    if len(p_r) == 0:
        return {"pairs": 0, "e_r2h": None, "e_cycle": None}
    with torch.no_grad():
        e_r2h, e_cycle = mappers.errors(torch.as_tensor(p_h, dtype=torch.float32), torch.as_tensor(p_r, dtype=torch.float32))
    return {"pairs": len(p_r), "e_r2h": float(e_r2h.mean()), "e_cycle": float(e_cycle.mean())}


def fit_judge(evaluations: list[Evaluation], steps: int = JUDGE_STEPS, seed: int = 0,
              hidden: tuple[int, ...] = JUDGE_HIDDEN) -> tuple[Mappers, JudgeFit]:
    """A judge fitted on the training-clip pairs of every method in ``evaluations`` (seeds of a method pooled), the
    same number from each method (the smallest method's count, drawn without replacement), :data:`VALIDATION_SHARE`
    of them kept out to measure the fit. ``steps`` Adam steps (lr 1e-3) on L_r2r (Eq. 7) with the cycle's gradient
    stopped at H2R, standardised poses. Returns the frozen mappers and their :class:`JudgeFit`."""
    rng = np.random.default_rng(seed)
    methods = _by_method(evaluations)
    pools = {}
    for name, evs in methods.items():
        parts = [_split_pairs(ev, TRAIN) for ev in evs]
        pools[name] = (np.concatenate([p for p, _ in parts]), np.concatenate([h for _, h in parts]))
    n = min(len(p) for p, _ in pools.values())
    if n < 2:
        raise ValueError(f"the judge needs played training-clip steps from every method; "
                         f"{', '.join(m for m, (p, _) in pools.items() if len(p) < 2)} has none")
    picked = [(p[idx], h[idx]) for p, h in pools.values() for idx in [rng.choice(len(p), n, replace=False)]]
    p_r, p_h = np.concatenate([p for p, _ in picked]), np.concatenate([h for _, h in picked])
    order = rng.permutation(len(p_r))
    cut = max(1, int(round(VALIDATION_SHARE * len(order))))
    val, fit = order[:cut], order[cut:]
    torch.manual_seed(seed)
    mappers = Mappers(NetworkConfig(mapper_hidden=tuple(hidden)), human_dim=p_h.shape[1], robot_dim=p_r.shape[1])
    x_r, x_h = torch.as_tensor(p_r[fit], dtype=torch.float32), torch.as_tensor(p_h[fit], dtype=torch.float32)
    mappers.update_normalizers(x_h, x_r)  # the judge's pose statistics: its training pairs, once, then frozen
    opt = torch.optim.Adam(mappers.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    batch = min(JUDGE_BATCH, len(fit))
    for _ in range(steps):
        idx = torch.randint(0, len(fit), (batch,), generator=gen)
        loss, _ = mappers.loss(x_h[idx], x_r[idx], mode="crossloco", cycle_gradient="stop")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    mappers.eval()
    held = [_split_pairs(ev, HELD_OUT) for ev in evaluations]
    held_r, held_h = np.concatenate([p for p, _ in held]), np.concatenate([h for _, h in held])
    report = JudgeFit(methods=list(methods), pairs_per_method=n, steps=steps,
                      validation=_errors(mappers, p_r[val], p_h[val]),
                      held_out=_errors(mappers, held_r, held_h) if len(held_r) else None,
                      train=_errors(mappers, p_r[fit[:20000]], p_h[fit[:20000]]))
    return mappers, report


def judge_episodes(mappers: Mappers, ev: Evaluation) -> list[EpisodeResult]:
    """``ev``'s episodes with ``acr_played`` replaced by the judge's mean r_judge over the played steps (Eq. 8 in
    full), so that every ACR summary and interval of the episodes' module applies to the judge's score unchanged."""
    out = []
    for (p_r, p_h), e in zip(ev.poses, ev.episodes):
        if len(p_r) == 0:
            out.append(dataclasses.replace(e, acr_played=0.0))
            continue
        r, _ = score_pairs(mappers, torch.as_tensor(p_h, dtype=torch.float32), torch.as_tensor(p_r, dtype=torch.float32),
                           ACR_MODE)
        out.append(dataclasses.replace(e, acr_played=float(r.mean())))
    return out


def judge_scores(evaluations: list[Evaluation], steps: int = JUDGE_STEPS, seed: int = 0,
                 leave_one_out: bool = True, hidden: tuple[int, ...] = JUDGE_HIDDEN) -> dict:
    """The common judge over ``evaluations`` (two methods or more, each with poses) and, with ``leave_one_out`` and
    three methods or more, one judge per method fitted without it. Returns ``{"fit": JudgeFit dict, "lomo_fits":
    {method: JudgeFit dict}, "judge": [episodes per evaluation], "lomo": [episodes per evaluation] or None}``, the
    episode lists as :func:`judge_episodes` gives them (in ``evaluations``' order). ValueError (one line) when an
    evaluation has no poses or there are fewer than two methods."""
    missing = [ev.method for ev in evaluations if len(ev.poses) != len(ev.episodes)]
    if missing:
        raise ValueError(f"the common judge needs every evaluation's poses (poses.npz); {', '.join(missing)} has none")
    methods = _by_method(evaluations)
    if len(methods) < 2:
        raise ValueError("the common judge needs two methods or more")
    mappers, fit = fit_judge(evaluations, steps, seed, hidden)
    out = {"fit": fit.as_dict(), "judge": [judge_episodes(mappers, ev) for ev in evaluations], "lomo": None,
           "lomo_fits": {}}
    if leave_one_out and len(methods) >= 3:
        lomo: list = [None] * len(evaluations)
        for m, name in enumerate(methods):
            others = [ev for ev in evaluations if ev.method != name]
            judge, fit_m = fit_judge(others, steps, seed + 1 + m, hidden)
            out["lomo_fits"][name] = fit_m.as_dict()
            for k, ev in enumerate(evaluations):
                if ev.method == name:
                    lomo[k] = judge_episodes(judge, ev)
        out["lomo"] = lomo
    return out


def planned_acr(episodes: list[EpisodeResult]) -> float:
    """sum_i T_i acr_i / sum_i P_i: the planned-step mean of a list of (judged) episodes (NaN for none)."""
    return _planned_mean(episodes, "acr_played")
