"""DIV over the authors' windows of locomotion (crossloco/evaluation/diversity.py) against NumPy references: the
expectation over all pairs of the kept steps, the chi distribution of Gaussian features, independent subsets,
which steps a window keeps."""

import math

import numpy as np
import pytest

from crossloco.evaluation.diversity import diversity, locomotion_windows, window_diversity


def _all_pairs_mean(pool: np.ndarray) -> float:
    """1/M^2 sum_{a, b} ||x_a - x_b||: E[DIV] when i and j are each uniform over the pool and independent."""
    return float(np.linalg.norm(pool[:, None, :] - pool[None, :, :], axis=2).mean())


def test_window_div_is_the_all_pairs_mean_of_the_whole_locomotion_windows():
    rng = np.random.default_rng(0)
    L = 20
    lengths = [45, 19, 60, 20]  # 2 windows (5 steps left over), none (too short), 3, 1
    feats = [rng.normal(size=(n, 4)) * (1 + i) for i, n in enumerate(lengths)]
    speeds = [np.full(n, 1.0) for n in lengths]
    speeds[2][L:2 * L] = 0.1  # the third episode's second window stands: not locomotion
    # what must not enter the pool, made far from the rest: the leftover, the short episode, the standing window
    feats[0][40:] += 50.0
    feats[1] += 50.0
    feats[2][L:2 * L] += 50.0
    kept = [feats[0][:20], feats[0][20:40], feats[2][:20], feats[2][40:60], feats[3]]
    pool = np.concatenate(kept)
    got = window_diversity(feats, window_steps=L, pairs=30, reference_speed=speeds, repeats=4000, seed=1)
    assert got.windows == 5 and got.pairs == 30
    assert got.mean == pytest.approx(_all_pairs_mean(pool), rel=0.01)
    # the same windows, by hand
    assert all(np.array_equal(a, b) for a, b in zip(locomotion_windows(feats, L, speeds), kept))
    # no speeds: every whole window, the standing one too
    every = window_diversity(feats, window_steps=L, pairs=30, repeats=4000, seed=1)
    assert every.windows == 6
    assert every.mean == pytest.approx(_all_pairs_mean(np.concatenate(kept + [feats[2][20:40]])), rel=0.01)


def test_the_two_subsets_are_drawn_independently_as_the_authors_do():
    # two steps 1 apart, S_d = M = 2: independent subsets pair a step with itself half the time (E = 1/2);
    # disjoint ones (the pooled DIV) never do
    feats = [np.array([[0.0]]), np.array([[1.0]])]
    got = window_diversity(feats, window_steps=1, pairs=2, repeats=4000, seed=2)
    assert got.pairs == 2 and abs(got.mean - 0.5) < 0.02
    assert diversity(np.concatenate(feats), subset=1)[0] == 1.0
    # four steps, two at 0 and two at 1: 1/2 independent, 2/3 disjoint
    four = [np.array([[0.0], [0.0]]), np.array([[1.0], [1.0]])]
    assert abs(window_diversity(four, window_steps=2, pairs=2, repeats=4000, seed=3).mean - 0.5) < 0.02
    assert abs(diversity(np.concatenate(four), subset=2, repeats=4000, seed=3)[0] - 2 / 3) < 0.02


def test_window_div_of_gaussian_features_follows_the_chi_distribution():
    # x, y ~ N(mu, s^2 I_D) distinct: ||x - y|| = s sqrt(2) chi_D, E[chi_D] = sqrt(2) Gamma((D+1)/2) / Gamma(D/2);
    # a pair is one step twice with probability 1/M, and then 0
    D, s = 15, 7.0
    rng = np.random.default_rng(4)
    feats = [rng.normal(size=(700, D)) * s + 2.0 for _ in range(10)]  # 2 windows of 300 each, 100 steps dropped
    got = window_diversity(feats, pairs=2000, repeats=10)
    m = 10 * 2 * 300
    expected = (1 - 1 / m) * s * math.sqrt(2) * math.sqrt(2) * math.exp(math.lgamma((D + 1) / 2) - math.lgamma(D / 2))
    assert got.windows == 20 and got.pairs == 2000
    assert abs(got.mean - expected) < 0.02 * expected and got.std < 0.05 * s
    assert window_diversity(feats).pairs == 500  # the authors' S_d by default


def test_identical_windows_give_zero_and_div_scales_with_the_features():
    same = [np.tile(np.arange(15.0), (600, 1)) for _ in range(3)]
    assert window_diversity(same)[:2] == (0.0, 0.0)
    feats = [np.random.default_rng(5).normal(size=(650, 15)) for _ in range(4)]
    base = window_diversity(feats, repeats=5, seed=6)
    for k in (0.01, 3.0):
        scaled = window_diversity([k * f for f in feats], repeats=5, seed=6)
        assert scaled.mean == pytest.approx(k * base.mean, rel=1e-12) and scaled.std == pytest.approx(k * base.std, rel=1e-9)


def test_no_window_gives_no_div():
    short = [np.ones((299, 15)), np.zeros((120, 15))]  # shorter than a window: skipped
    got = window_diversity(short)
    assert got.windows == 0 and got.pairs == 0 and math.isnan(got.mean) and math.isnan(got.std)
    standing = [np.random.default_rng(7).normal(size=(900, 15))]
    got = window_diversity(standing, reference_speed=[np.full(900, 0.05)])
    assert got.windows == 0 and math.isnan(got.mean)
    with pytest.raises(ValueError, match="window_steps"):
        window_diversity(standing, window_steps=0)
    with pytest.raises(ValueError, match="reference speeds"):
        window_diversity(standing, reference_speed=[])


def _evaluation(follow: bool = True):
    """Four episodes by hand: train walking 650 steps, train standing 400; held-out walking sideways 620, walking
    but shorter than a window 250."""
    from crossloco.evaluation.evaluate import EpisodeResult, Evaluation

    rng = np.random.default_rng(8)
    spec = [("walk", "train", 650, (1.0, 0.0)), ("stand", "train", 400, (0.0, 0.0)),
            ("side", "held-out", 620, (0.0, 0.5)), ("short", "held-out", 250, (1.0, 0.0))]
    episodes, feats, roots, poses = [], [], [], []
    for clip, split, n, (vx, vy) in spec:
        episodes.append(EpisodeResult(clip=clip, start_s=0.0, steps=n, planned_steps=n, acr_played=0.5, rtr_played=0.5,
                                      upright=True, torque_nm=10.0, limit_violations_per_s=0.0, speed_mps=math.hypot(vx, vy),
                                      ref_speed_mps=math.hypot(vx, vy), split=split, pushes=0))
        feats.append(rng.normal(size=(n, 15)).astype(np.float32))
        root = rng.normal(scale=0.1, size=(n, 6))
        root[:, 3], root[:, 4] = vx, vy  # s̄_root's forward and lateral velocity
        roots.append(root)
        poses.append((rng.normal(size=(n, 17)), rng.normal(size=(n, 23))))
    pooled = diversity(np.concatenate(feats))
    return Evaluation("by hand", "hand", episodes, pooled[0], pooled[1], pooled[2], 10, poses=poses, features=feats,
                      follow=roots if follow else [])


def test_the_summary_reports_window_div_overall_and_per_split_and_the_files_keep_it(tmp_path):
    import crossloco.evaluation.diversity as div_module
    from crossloco.evaluation import evaluate as evaluate_module
    from crossloco.evaluation.compare import method_rows
    from crossloco.evaluation.report import load_evaluation, write_report

    assert evaluate_module.diversity is div_module.diversity  # the old import path still works
    ev = _evaluation()
    f = ev.features
    walking = {"train": [f[0][:300], f[0][300:600]], "held-out": [f[2][:300], f[2][300:600]]}  # by hand
    s = ev.summary()
    ref = window_diversity(walking["train"] + walking["held-out"])
    assert (s["DIV_windows"], s["DIV_windows_std"], s["div_windows"], s["div_window_pairs"]) == (*ref[:2], 4, 500)
    assert s["div_window_steps"] == 300 and s["DIV_windows"] > 0
    for name, windows in walking.items():
        ref = window_diversity(windows)
        part = s["splits"][name]
        assert (part["DIV_windows"], part["DIV_windows_std"], part["div_windows"]) == (ref.mean, ref.std, 2)
    # without the root signals each episode's mean s̄_root speed decides: the same windows here
    assert _evaluation(follow=False).summary()["DIV_windows"] == s["DIV_windows"]
    # no features (a file from before they were kept): none
    bare = _evaluation()
    bare.features = []
    assert bare.summary()["DIV_windows"] is None and bare.summary()["splits"]["train"]["div_windows"] == 0
    write_report(ev, tmp_path)
    md = (tmp_path / "metrics.md").read_text()
    assert f"| DIV, windows | {s['DIV_windows']:.2f} ± {s['DIV_windows_std']:.2f} (4 windows) |" in md
    back = load_evaluation(tmp_path).summary()  # from the features poses.npz keeps
    assert back["DIV_windows"] == pytest.approx(s["DIV_windows"], rel=1e-12)
    assert back["splits"]["held-out"]["DIV_windows"] == pytest.approx(s["splits"]["held-out"]["DIV_windows"], rel=1e-12)
    cell = method_rows([ev], resamples=50)[0]["splits"]
    assert cell["all"]["DIV_windows"]["mean"] == s["DIV_windows"]
    assert cell["all"]["DIV_windows"]["sd_repeats"] == pytest.approx(s["DIV_windows_std"])
    assert cell["train"]["DIV_windows"]["mean"] == s["splits"]["train"]["DIV_windows"]
