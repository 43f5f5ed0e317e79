"""The reward's terms, named once: r = sum_k w_k r_k over :data:`TERMS` (paper Sec. 4.3, and the deepmimic preset's
tracking term).

Each :class:`RewardTerm` names its weight (a field of :class:`crossloco.config.RewardConfig`) and who computes it:

* ``"env"``: an output of the env's fused kernel (``kernels/rewards.fused_reward``, in the order of the entries),
  kept in the env's array of the term's name (``QuadrupedEnv.r_root``, ...); the kernel also writes their weighted
  sum, sanitised (the env's ``rewards["total"]``);
* ``"task"``: computed by the task after the env's step (``kernels/imitation.py``) and added to the env's total;
* ``"mappers"``: r_cpd, which needs the co-trained mappers; whoever holds them scores the step's (p_h, p_r) pair
  (:func:`crossloco.learn.mappers.score_pairs`) and adds it with :func:`total`.

The env, the task, the runner's logs (metrics.csv's term columns, in this order), evaluation, the recorded rollouts
and drive read their names and weights here. A new term is one entry plus its kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RewardTerm", "TERMS", "NAMES", "ENV_TERMS", "TASK_TERMS", "MAPPER_TERMS", "PAPER_TERMS", "weights",
           "total"]


@dataclass(frozen=True)
class RewardTerm:
    name: str  # the term's name: extras["terms"], the env's array, metrics.csv's column
    weight: str  # its weight's field of RewardConfig
    source: str  # "env", "task" or "mappers" (the module docstring)
    paper: bool = True  # one of the paper's four terms (the recorded rollouts keep those)


TERMS = (
    RewardTerm("r_cpd", "w_cpd", "mappers"),  # exp(-e_r2h - e_cycle), crossloco/learn/mappers.py
    RewardTerm("r_root", "w_root", "env"),  # exp(-||s_root - s̄_root||)
    RewardTerm("r_tor", "w_tor", "env"),  # -||tau|| (RewardConfig.torque_term)
    RewardTerm("r_lim", "w_lim", "env"),  # -sum_j 1[q_j outside its limits] (or the soft distance)
    RewardTerm("r_imit", "w_imitation", "task", paper=False),  # the deepmimic preset's tracking reward
)
NAMES = tuple(t.name for t in TERMS)
ENV_TERMS = tuple(t.name for t in TERMS if t.source == "env")  # fused_reward's outputs, in its order
TASK_TERMS = tuple(t.name for t in TERMS if t.source == "task")
MAPPER_TERMS = tuple(t.name for t in TERMS if t.source == "mappers")
PAPER_TERMS = tuple(t.name for t in TERMS if t.paper)
_NAME_SET = frozenset(NAMES)


def weights(reward_cfg) -> dict[str, float]:
    """Each term's weight in ``reward_cfg`` (a :class:`crossloco.config.RewardConfig`), in :data:`TERMS` order."""
    return {t.name: getattr(reward_cfg, t.weight) for t in TERMS}


def total(terms: dict, weights: dict[str, float], partial=None):
    """``partial`` + sum of ``weights[k] * terms[k]`` over the terms given, added one at a time in :data:`TERMS`
    order (tensors or floats). ``partial`` is the sum of the terms already added: the env's total (its terms,
    summed by the fused kernel), the task's rewards (the env's and the task's terms); None: start from the first."""
    unknown = terms.keys() - _NAME_SET
    if unknown:
        raise KeyError(f"no reward term(s) {sorted(unknown)}; the terms are {', '.join(NAMES)}")
    out = partial
    for name in NAMES:
        if name in terms:
            part = weights[name] * terms[name]
            out = part if out is None else out + part
    return out
