"""The table of reward terms (crossloco/sim/reward_terms.py): names, weights from the config, the weighted sum."""

import dataclasses

import pytest
import torch

from crossloco.config import RewardConfig, make_config
from crossloco.learn.logger import METRICS
from crossloco.sim import reward_terms as rt


def test_every_term_names_a_weight_field_and_a_known_source():
    fields = {f.name for f in dataclasses.fields(RewardConfig)}
    for term in rt.TERMS:
        assert term.weight in fields and term.source in ("env", "task", "mappers")
    assert rt.NAMES == ("r_cpd", "r_root", "r_tor", "r_lim", "r_imit")
    assert rt.PAPER_TERMS == ("r_cpd", "r_root", "r_tor", "r_lim")
    # the paper's four terms are RewardConfig.weights, in its order (fused_reward's weights)
    assert tuple(rt.weights(RewardConfig()).values())[:4] == RewardConfig().weights


def test_metrics_columns_are_the_table_in_its_order():
    i = METRICS.index("reward")
    assert METRICS[i + 1 : i + 1 + len(rt.NAMES)] == rt.NAMES


def test_weights_follow_the_preset():
    w = rt.weights(make_config("deepmimic").env.reward)
    assert w["r_cpd"] == 0.0 and w["r_root"] == 0.0 and w["r_imit"] == 1.0


def test_total_adds_the_weighted_terms_onto_the_partial_sum_in_table_order():
    w = {"r_cpd": 2.0, "r_root": 1.0, "r_tor": 1e-4, "r_lim": 5.0, "r_imit": 0.5}
    terms = {"r_imit": torch.tensor([1.0, 2.0]), "r_cpd": torch.tensor([0.5, 0.25])}
    partial = torch.tensor([0.1, 0.2])
    want = (partial + 2.0 * terms["r_cpd"]) + 0.5 * terms["r_imit"]
    assert torch.equal(rt.total(terms, w, partial), want)
    assert torch.equal(rt.total({"r_cpd": terms["r_cpd"]}, w), 2.0 * terms["r_cpd"])
    assert rt.total({"r_cpd": 0.5}, w, 1.0) == 1.0 + 2.0 * 0.5  # floats too (drive)
    with pytest.raises(KeyError, match="r_foo"):
        rt.total({"r_foo": 1.0}, w)


def test_the_envs_total_is_the_weighted_sum_of_its_terms():
    from crossloco.config import EnvConfig
    from crossloco.sim.env import QuadrupedEnv

    env = QuadrupedEnv(num_envs=2, cfg=EnvConfig())
    assert set(env.rewards) == {"total", *rt.ENV_TERMS}
    env.step(0.3 * torch.ones(2, env.num_joints))
    w = rt.weights(env.cfg.reward)
    want = rt.total({k: env.rewards[k] for k in rt.ENV_TERMS}, w)
    torch.testing.assert_close(env.rewards["total"], want)
