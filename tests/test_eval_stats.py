"""The evaluation's arithmetic without a simulation: falls counted in the summary, the split summaries, the t
quantile against printed tables, the seed and bootstrap intervals against NumPy and the normal limit, and
metrics.json files from before these fields."""

import json
import math

import numpy as np
import pytest

from crossloco.evaluation.evaluate import EpisodeResult, Evaluation
from crossloco.evaluation.report import load_evaluation, write_report
from crossloco.evaluation.stats import bootstrap_interval, seed_interval, t_quantile


def _episode(clip, steps, planned, acr, rtr, split="train", upright=None):
    return EpisodeResult(clip, 0.0, steps, planned, acr, rtr, steps == planned if upright is None else upright, 20.0, 0.0,
                         split=split)


def _evaluation():
    eps = [_episode("a", 100, 100, 0.9, 0.8), _episode("b", 25, 100, 0.8, 0.9),  # b falls at a quarter
           _episode("c", 50, 50, 0.6, 0.7, "held-out"), _episode("d", 10, 40, 1.0, 1.0, "held-out")]
    return Evaluation("test", "m", eps, 1.5, 0.1, 100, 10,
                      div_by_split={"train": {"DIV": 1.2, "DIV_std": 0.05, "div_subset": 60},
                                    "held-out": {"DIV": 1.9, "DIV_std": 0.2, "div_subset": 30}})


def test_summary_counts_the_steps_after_a_fall_as_zero_by_hand():
    s = _evaluation().summary()
    # by hand: sums of the played rewards over the planned steps
    assert s["ACR"] == pytest.approx((0.9 * 100 + 0.8 * 25 + 0.6 * 50 + 1.0 * 10) / (100 + 100 + 50 + 40))
    assert s["RTR"] == pytest.approx((0.8 * 100 + 0.9 * 25 + 0.7 * 50 + 1.0 * 10) / 290)
    assert s["ACR_played"] == pytest.approx((0.9 * 100 + 0.8 * 25 + 0.6 * 50 + 1.0 * 10) / 185)
    assert s["RTR_played"] == pytest.approx((0.8 * 100 + 0.9 * 25 + 0.7 * 50 + 1.0 * 10) / 185)
    assert s["ACR"] == pytest.approx(s["ACR_played"] * 185 / 290)
    assert (s["steps"], s["planned_steps"], s["episodes"]) == (185, 290, 4)
    assert s["upright"] == 0.5 and s["completion"] == pytest.approx((1 + 0.25 + 1 + 0.25) / 4)
    train, held = s["splits"]["train"], s["splits"]["held-out"]
    assert list(s["splits"]) == ["train", "held-out"]
    assert train["ACR"] == pytest.approx((90 + 20) / 200) and train["ACR_played"] == pytest.approx(110 / 125)
    assert held["RTR"] == pytest.approx((35 + 10) / 90) and held["RTR_played"] == pytest.approx(45 / 60)
    assert held["upright"] == 0.5 and held["completion"] == pytest.approx(0.625) and held["episodes"] == 2
    assert (train["DIV"], held["DIV"], held["div_subset"], s["DIV"]) == (1.2, 1.9, 30, 1.5)
    # the per-episode figures: the played mean times the completion
    assert [e.acr for e in _evaluation().episodes] == pytest.approx([0.9, 0.2, 0.6, 0.25])


def test_t_quantile_matches_the_printed_tables():
    for df, t in ((1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (5, 2.571), (10, 2.228), (30, 2.042), (120, 1.980)):
        assert t_quantile(0.975, df) == pytest.approx(t, abs=6e-4), df
    assert t_quantile(0.995, 1) == pytest.approx(63.657, abs=1e-3) and t_quantile(0.95, 3) == pytest.approx(2.353, abs=1e-3)
    assert t_quantile(0.975, 100_000) == pytest.approx(1.959964, abs=1e-4)  # the normal quantile in the limit
    with pytest.raises(ValueError):
        t_quantile(0.975, 0)


def test_seed_interval_is_mean_plus_minus_t_s_over_root_n():
    v = np.array([0.71, 0.78, 0.74])
    mean, half = seed_interval(v)
    assert mean == pytest.approx(v.mean()) and half == pytest.approx(4.303 * v.std(ddof=1) / math.sqrt(3), rel=1e-4)
    v5 = np.array([2.1, 2.5, 2.2, 2.9, 2.4])
    assert seed_interval(v5)[1] == pytest.approx(2.776 * v5.std(ddof=1) / math.sqrt(5), rel=2e-4)
    one = seed_interval([0.5])
    assert one[0] == 0.5 and math.isnan(one[1])  # no interval from one seed
    assert seed_interval([0.71, float("nan"), 0.78, None, 0.74]) == pytest.approx((mean, half))  # missing ones left out


def test_bootstrap_interval_over_episodes():
    same = [_episode(f"c{i}", 40, 50, 0.5, 0.5) for i in range(20)]
    assert bootstrap_interval([same]) == pytest.approx((0.4, 0.4))  # every resample is the same: falls counted
    # many episodes of equal length: the percentile interval of a mean tends to mean +- 1.96 sd / sqrt(n)
    rng = np.random.default_rng(0)
    x = rng.uniform(0.2, 1.0, 400)
    eps = [_episode(f"c{i}", 50, 50, v, v) for i, v in enumerate(x)]
    lo, hi = bootstrap_interval([eps], "acr_played", resamples=4000, seed=1)
    half = 1.96 * x.std() / math.sqrt(len(x))
    assert lo == pytest.approx(x.mean() - half, abs=0.15 * half) and hi == pytest.approx(x.mean() + half, abs=0.15 * half)
    assert bootstrap_interval([eps], seed=3) == bootstrap_interval([eps], seed=3) != bootstrap_interval([eps], seed=4)
    # two seeds: the interval of the mean of the seeds' values, half width 1.96 sqrt(v1/n1 + v2/n2) / 2
    y = rng.uniform(0.0, 0.6, 200)
    eps2 = [_episode(f"c{i}", 50, 50, v, v) for i, v in enumerate(y)]
    lo, hi = bootstrap_interval([eps, eps2], "rtr_played", resamples=4000)
    half = 1.96 * math.sqrt(x.var() / len(x) + y.var() / len(y)) / 2
    assert (lo + hi) / 2 == pytest.approx((x.mean() + y.mean()) / 2, abs=0.15 * half)
    assert hi - lo == pytest.approx(2 * half, rel=0.15)
    assert all(math.isnan(v) for v in bootstrap_interval([[]]))


def test_reports_round_trip_and_old_metrics_files_still_load(tmp_path):
    ev = _evaluation()
    summary = write_report(ev, tmp_path / "new")
    back = load_evaluation(tmp_path / "new")
    assert [e.split for e in back.episodes] == ["train", "train", "held-out", "held-out"]
    assert back.summary() == summary
    # a metrics.json as written before: "acr"/"rtr" per played step, no split, a standardised DIV
    old = {"summary": {"method": "old", "source": "synthetic", "episodes": 2, "steps": 75, "ACR": 0.85, "RTR": 0.9,
                       "DIV": 5.1, "DIV_std": 0.02, "upright": 0.5, "completion": 0.625, "torque_Nm": 20.0,
                       "limit_violations_per_s": 0.0, "div_subset": 37, "div_repeats": 10, "cycle_factor": 0.99},
           "episodes": [{"clip": "a", "start_s": 0.0, "steps": 50, "planned_steps": 50, "acr": 0.9, "rtr": 0.95,
                         "upright": True, "torque_nm": 20.0, "limit_violations_per_s": 0.0, "completion": 1.0},
                        {"clip": "b", "start_s": 0.0, "steps": 25, "planned_steps": 100, "acr": 0.8, "rtr": 0.8,
                         "upright": False, "torque_nm": 20.0, "limit_violations_per_s": 0.0, "completion": 0.25}]}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "metrics.json").write_text(json.dumps(old))
    s = load_evaluation(tmp_path / "old").summary()
    assert s["ACR_played"] == pytest.approx((0.9 * 50 + 0.8 * 25) / 75) and s["ACR"] == pytest.approx(65 / 150)
    assert list(s["splits"]) == ["train"] and s["splits"]["train"]["episodes"] == 2
    assert s["DIV"] is None and s["DIV_standardised"] == 5.1  # not the paper's DIV, and not called DIV
