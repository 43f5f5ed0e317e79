"""The evaluation's arithmetic without a simulation: falls counted in the summary, the split summaries, the t
quantile against printed tables, the seed and bootstrap intervals against NumPy and the normal limit, and
metrics.json files from before these fields."""

import json
import math

import numpy as np
import pytest

from crossloco.evaluation.evaluate import EpisodeResult, Evaluation
from crossloco.evaluation.report import load_evaluation, write_report
from crossloco.evaluation.stats import bootstrap_interval, bootstrap_mean_interval, seed_interval, t_quantile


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


def test_bootstrap_interval_with_one_episode_per_clip():
    """One episode per clip: the clip bootstrap is the plain one over episodes, whose percentile interval of a mean
    tends to the normal limit."""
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


def _ref_episode_bootstrap(eps, key="acr_played", resamples=1000, seed=0):
    """An independent NumPy reference of the OLD unit: episodes drawn one by one, sum T x / sum P."""
    num = np.array([getattr(e, key) * e.steps for e in eps], dtype=float)
    den = np.array([e.planned_steps for e in eps], dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(eps), size=(resamples, len(eps)))
    return tuple(np.percentile(num[idx].sum(1) / den[idx].sum(1), [2.5, 97.5]))


def _ref_clip_bootstrap(groups, key="acr_played", resamples=1000, seed=0, paired=True):
    """An independent NumPy reference of the clip bootstrap: per group and clip (sorted by name) N_c = sum T x and
    D_c = sum P over its episodes; a resample draws clip indices (one draw for all groups when ``paired``, else one
    per group in turn) and takes the mean over groups of sum N / sum D."""
    rng = np.random.default_rng(seed)
    sums = []
    for g in groups:
        names = sorted({e.clip for e in g})
        sums.append((np.array([sum(getattr(e, key) * e.steps for e in g if e.clip == c) for c in names]),
                     np.array([sum(e.planned_steps for e in g if e.clip == c) for c in names], dtype=float)))
    shared = rng.integers(0, len(sums[0][0]), size=(resamples, len(sums[0][0]))) if paired else None
    stat = np.zeros(resamples)
    for n, d in sums:
        idx = shared if paired else rng.integers(0, len(n), size=(resamples, len(n)))
        stat += n[idx].sum(1) / d[idx].sum(1)
    return tuple(np.percentile(stat / len(groups), [2.5, 97.5]))


def _clips_of(values, per_clip=4, names=None, shuffle=0, steps=50, planned=50):
    """``per_clip`` identical episodes of each clip (value v: acr_played = rtr_played = v), in shuffled order."""
    names = names or [f"clip{k:02d}" for k in range(len(values))]
    eps = [_episode(c, steps, planned, v, v) for c, v in zip(names, values) for _ in range(per_clip)]
    order = np.random.default_rng(shuffle).permutation(len(eps))
    return [eps[k] for k in order]


def test_the_bootstrap_resamples_clips_not_episodes():
    """4 identical episodes per clip: the clip bootstrap is the bootstrap over the per-clip values (one episode per
    clip gives exactly the same interval; the NumPy reference too), twice as wide as the bootstrap that draws the 24
    episodes one by one. One clip: every resample holds that clip, so the interval is a point, where the episode
    bootstrap is not. A fall weighs by its steps: the clip's unit is sum T x / sum P over its episodes."""
    v = np.array([0.9, 0.3, 0.75, 0.5, 0.62, 0.2])
    four = _clips_of(v)
    one = _clips_of(v, per_clip=1)
    clip = bootstrap_interval([four], seed=5)
    assert clip == pytest.approx(bootstrap_interval([one], seed=5), abs=1e-12)
    assert clip == pytest.approx(_ref_clip_bootstrap([four], seed=5), abs=1e-12)
    # the same per-clip values, drawn directly
    idx = np.random.default_rng(5).integers(0, 6, size=(1000, 6))
    assert clip == pytest.approx(tuple(np.percentile(v[idx].mean(1), [2.5, 97.5])), abs=1e-12)
    lo, hi = _ref_episode_bootstrap(four, seed=5)
    assert hi - lo < 0.7 * (clip[1] - clip[0])  # episodes drawn one by one: about half as wide
    # one clip, its episodes different (one fell after 30 of 50 steps): the interval collapses to sum T x / sum P
    single = [_episode("walk", 50, 50, 0.2, 0.4), _episode("walk", 30, 50, 0.9, 0.1), _episode("walk", 50, 50, 0.6, 0.7),
              _episode("walk", 50, 50, 0.8, 0.5)]
    point = (50 * 0.2 + 30 * 0.9 + 50 * 0.6 + 50 * 0.8) / 200
    assert bootstrap_interval([single], seed=2) == pytest.approx((point, point), abs=1e-12)
    lo, hi = _ref_episode_bootstrap(single, seed=2)
    assert hi - lo > 0.2
    # unequal lengths and falls over three clips: against the reference with the same draws
    mixed = [_episode("b", 40, 50, 0.7, 0.6), _episode("a", 50, 50, 0.3, 0.2), _episode("b", 50, 50, 0.9, 0.8),
             _episode("c", 10, 80, 0.5, 0.9), _episode("a", 20, 50, 0.1, 0.4), _episode("c", 80, 80, 0.6, 0.3)]
    for key in ("acr_played", "rtr_played"):
        assert bootstrap_interval([mixed], key, seed=7) == pytest.approx(_ref_clip_bootstrap([mixed], key, seed=7), abs=1e-12)


def test_correlated_episodes_within_a_clip_widen_the_interval():
    """Episodes of a clip share its difficulty (x = u_clip + small noise): the interval over clips has the half width
    1.96 sd(clip means) / sqrt(clips), about twice the width of the one that draws the episodes as independent."""
    rng = np.random.default_rng(11)
    u = rng.uniform(0.2, 0.9, 150)
    eps = [_episode(f"clip{c:03d}", 50, 50, x, x) for c in range(150)
           for x in np.clip(u[c] + rng.normal(0, 0.02, 4), 0, 1)]
    lo, hi = bootstrap_interval([eps], resamples=4000, seed=1)
    means = np.array([np.mean([e.acr_played for e in eps if e.clip == f"clip{c:03d}"]) for c in range(150)])
    half = 1.96 * means.std() / math.sqrt(150)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)
    elo, ehi = _ref_episode_bootstrap(eps, resamples=4000, seed=1)
    assert (hi - lo) > 1.7 * (ehi - elo)


def test_the_seeds_of_one_method_draw_the_same_clips():
    """Seeds with the same clips are paired: one draw of clip indices serves every seed in a resample. A second seed
    with the values 1 - v makes every resample's mean over seeds 0.5 exactly (independent draws would not); one with
    v + 0.1 shifts the one seed's interval by 0.05 and leaves its width. Seeds whose clips differ draw in turn,
    each its own (against the reference)."""
    v = np.array([0.9, 0.3, 0.75, 0.5, 0.62, 0.2, 0.45, 0.8])
    g1 = _clips_of(v, shuffle=1)
    g2 = _clips_of(1 - v, shuffle=2)
    assert bootstrap_interval([g1, g2], seed=4) == pytest.approx((0.5, 0.5), abs=1e-12)
    assert bootstrap_interval([g1, g2], seed=4) == pytest.approx(_ref_clip_bootstrap([g1, g2], seed=4), abs=1e-12)
    lo, hi = _ref_clip_bootstrap([g1, g2], seed=4, paired=False)
    assert hi - lo > 0.1  # what per-seed draws would give
    shifted = _clips_of(v + 0.1, per_clip=3, shuffle=3)  # another count per clip: the clips, not the episodes, pair
    one = bootstrap_interval([g1], seed=4)
    assert bootstrap_interval([g1, shifted], seed=4) == pytest.approx((one[0] + 0.05, one[1] + 0.05), abs=1e-12)
    # a seed without one of the clips: each seed draws its own clips, in turn
    partial = [e for e in g2 if e.clip != "clip07"]
    assert bootstrap_interval([g1, partial], seed=4) == pytest.approx(
        _ref_clip_bootstrap([g1, partial], seed=4, paired=False), abs=1e-12)
    renamed = _clips_of(1 - v, names=[f"other{k}" for k in range(8)])
    assert bootstrap_interval([g1, renamed], seed=4) == pytest.approx(
        _ref_clip_bootstrap([g1, renamed], seed=4, paired=False), abs=1e-12)


def test_the_mean_interval_resamples_clips_when_given_them():
    """bootstrap_mean_interval with a clip label per value: the unit is the clip, sum of its values over their count
    (the reference with unequal counts); one clip: a point; without labels every value is drawn on its own (as the
    correct-rate credits are); labels that do not match the values are refused."""
    d = np.array([0.3, -0.1, 0.2, 0.25, -0.4, 0.05])
    clips = ["b", "a", "b", "b", "c", "c"]
    s, n = np.array([-0.1, 0.75, -0.35]), np.array([1.0, 3.0, 2.0])  # clips a, b, c
    idx = np.random.default_rng(9).integers(0, 3, size=(1000, 3))
    ref = tuple(np.percentile(s[idx].sum(1) / n[idx].sum(1), [2.5, 97.5]))
    assert bootstrap_mean_interval([d], seed=9, clips=[clips]) == pytest.approx(ref, abs=1e-12)
    idx = np.random.default_rng(9).integers(0, 6, size=(1000, 6))
    plain = tuple(np.percentile(d[idx].mean(1), [2.5, 97.5]))
    assert bootstrap_mean_interval([d], seed=9) == pytest.approx(plain, abs=1e-12)
    assert bootstrap_mean_interval([d], seed=9, clips=[["x"] * 6]) == pytest.approx((d.mean(), d.mean()), abs=1e-12)
    with pytest.raises(ValueError, match="5 clip labels for 6 values"):
        bootstrap_mean_interval([d], clips=[clips[:5]])
    with pytest.raises(ValueError, match="clip labels for 2 groups, values for 1"):
        bootstrap_mean_interval([d], clips=[clips, clips])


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
