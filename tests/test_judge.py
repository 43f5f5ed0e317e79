"""The common judge and the mapper-free motion following: a robot motion that follows the human scores clearly above
one that ignores it, on both; CCC against its NumPy definition and analytic cases; real rollouts of the shipped
policy against a standing controller."""

import math

import numpy as np
import pytest

from crossloco.evaluation.evaluate import EpisodeResult, Evaluation, evaluate
from crossloco.evaluation.following import concordance, episode_moments, following, following_by_split
from crossloco.evaluation.judge import fit_judge, judge_scores, planned_acr

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CLIPS, STEPS = 16, 100
HELD = {"c0", "c1", "c2", "c3"}
SMALL = (64, 64)  # judge width for the synthetic cases (the default is the paper's 3 x 256)
LATENT = 5


def _human(rng):
    """Per clip: a smooth latent motion z (T, 5), the human pose p_h = tanh(z W_h) (T, 23) and root signals (T, 3),
    different for every clip. Returns [(z, p_h, root)] and W_h."""
    t = np.linspace(0, 3, STEPS)[:, None]
    out = []
    for _ in range(CLIPS):
        z = np.sin(rng.uniform(0.5, 3.0, LATENT) * t + rng.uniform(0, 6.3, LATENT)) * rng.uniform(0.5, 1.5, LATENT)
        root = np.stack([rng.uniform(-1, 1.5) + 0.3 * np.sin(2 * t[:, 0]), rng.uniform(-0.3, 0.3) + 0 * t[:, 0],
                         rng.uniform(-0.5, 0.5) * np.cos(t[:, 0])], 1)
        out.append((z, root))
    return out


def _evaluation(method, human, robot_of, rng):
    """An Evaluation whose every clip is played whole: p_r = robot_of(p_h, clip) (+ noise), root signals likewise."""
    episodes, poses, follow = [], [], []
    for c, (z, root) in enumerate(human):
        p_h = np.tanh(z @ W_H).astype(np.float32)
        p_r, root_r = robot_of(z, root, c)
        name = f"c{c}"
        episodes.append(EpisodeResult(clip=name, start_s=0.0, steps=STEPS, planned_steps=STEPS, acr_played=0.5,
                                      rtr_played=0.5, upright=True, torque_nm=1.0, limit_violations_per_s=0.0,
                                      split="held-out" if name in HELD else "train"))
        poses.append(((p_r + rng.normal(0, 0.05, p_r.shape)).astype(np.float32), p_h))
        follow.append(np.concatenate([root_r + rng.normal(0, 0.05, root_r.shape), root], 1))
    return Evaluation("synthetic", method, episodes, 0.0, 0.0, 0, 0, poses=poses, follow=follow)


W_H = np.random.default_rng(7).normal(size=(LATENT, 23)) / 2


@pytest.fixture(scope="module")
def methods():
    """Two methods whose robot pose is a function of the human's motion (each its own, alike), one whose robot
    walks one gait whatever the clip."""
    rng = np.random.default_rng(0)
    human = _human(rng)
    a = rng.normal(size=(LATENT, 17)) / 2
    b = a + 0.1 * rng.normal(size=a.shape)  # another method's map, close to the first: LOMO can judge each by the other
    gait = np.sin(np.linspace(0, 20, STEPS))[:, None] * rng.normal(size=17)  # one gait, whatever the clip
    follows = lambda w: lambda z, root, c: (np.tanh(z @ w), 0.9 * root)  # noqa: E731
    ignores = lambda z, root, c: (gait, np.tile([0.6, 0.0, 0.0], (STEPS, 1)))  # noqa: E731
    return [_evaluation("follows-a", human, follows(a), rng), _evaluation("follows-b", human, follows(b), rng),
            _evaluation("ignores", human, ignores, rng)]


def _held(episodes):
    return [e for e in episodes if e.split == "held-out"]


def test_judge_ranks_following_above_ignoring_on_clips_it_never_saw(methods):
    scores = judge_scores(methods, steps=300, hidden=SMALL)
    judged = {ev.method: planned_acr(_held(eps)) for ev, eps in zip(methods, scores["judge"])}
    assert judged["follows-a"] > judged["ignores"] + 0.2 and judged["follows-b"] > judged["ignores"] + 0.2
    # an ignoring robot leaves the judge the mean human pose at best: exp(-e_r2h) <= ~exp(-1) per step
    assert judged["ignores"] < math.exp(-0.8)
    # leave one method out: each judged by a model fitted on the other two alone; the ranking holds
    lomo = {ev.method: planned_acr(_held(eps)) for ev, eps in zip(methods, scores["lomo"])}
    assert lomo["follows-a"] > lomo["ignores"] + 0.1 and lomo["follows-b"] > lomo["ignores"] + 0.1
    assert set(scores["lomo_fits"]) == {"follows-a", "follows-b", "ignores"}
    # the fit is reported, on unseen pairs and on the held-out clips, and it fits better than the mean pose
    fit = scores["fit"]
    assert fit["pairs_per_method"] == (CLIPS - len(HELD)) * STEPS and fit["methods"] == ["follows-a", "follows-b", "ignores"]
    assert 0 < fit["validation"]["e_r2h"] < 0.9 and fit["held_out"]["pairs"] == 3 * len(HELD) * STEPS


def test_judge_scores_are_eq8_of_the_frozen_judge(methods):
    from crossloco.evaluation.judge import judge_episodes

    mappers, _ = fit_judge(methods, steps=20, hidden=SMALL)
    import torch

    ev = methods[0]
    eps = judge_episodes(mappers, ev)
    p_r, p_h = ev.poses[5]
    with torch.no_grad():
        e1, e2 = mappers.errors(torch.as_tensor(p_h), torch.as_tensor(p_r))
    assert eps[5].acr_played == pytest.approx(float(torch.exp(-e1 - e2).mean()), rel=1e-5)
    assert [e.clip for e in eps] == [e.clip for e in ev.episodes]  # the rest of each episode unchanged
    with pytest.raises(ValueError, match="two methods"):
        judge_scores(methods[:1], steps=1)
    bare = Evaluation("x", "bare", ev.episodes, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="poses"):
        judge_scores([ev, bare], steps=1)


def test_concordance_against_its_definition_and_analytic_cases():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    y = 0.7 * x + 0.3 * y + 0.2
    ref = [2 * np.cov(x[:, c], y[:, c], bias=True)[0, 1] / (x[:, c].var() + y[:, c].var() + (x[:, c].mean() - y[:, c].mean()) ** 2)
           for c in range(3)]
    np.testing.assert_allclose(concordance(episode_moments(np.concatenate([x, y], 1))), ref, rtol=1e-10)
    # pooled moments of two halves = moments of the whole
    whole = episode_moments(np.concatenate([x, y], 1))
    halves = episode_moments(np.concatenate([x[:200], y[:200]], 1)) + episode_moments(np.concatenate([x[200:], y[200:]], 1))
    np.testing.assert_allclose(halves, whole)
    np.testing.assert_allclose(concordance(episode_moments(np.concatenate([x, x], 1))), 1.0)
    np.testing.assert_allclose(concordance(episode_moments(np.concatenate([-x, x], 1))), -1.0, atol=0.05)
    still = np.concatenate([np.zeros_like(x), x], 1)  # a robot that does not move
    np.testing.assert_allclose(concordance(episode_moments(still)), 0.0)
    half = concordance(episode_moments(np.concatenate([0.5 * (x - x.mean(0)), x - x.mean(0)], 1)))
    np.testing.assert_allclose(half, 2 * 0.5 / (0.25 + 1), rtol=0.02)  # the right direction at half the speed


def test_following_ranks_and_resamples_clips(methods):
    mf = {ev.method: following_by_split(ev) for ev in methods}
    assert mf["follows-a"]["held-out"]["MF"] > 0.8 and abs(mf["ignores"]["held-out"]["MF"]) < 0.2
    lo, hi = mf["follows-a"]["all"]["MF_bootstrap95"]
    assert lo <= mf["follows-a"]["all"]["MF"] <= hi
    # one clip's episodes are one unit: copies of one episode under one clip name give a point interval
    one = following([methods[0].follow[0]] * 4, ["c0"] * 4)
    assert one["MF_bootstrap95"][0] == pytest.approx(one["MF_bootstrap95"][1])
    assert following([], [])["MF"] is None
    with pytest.raises(ValueError):
        following([methods[0].follow[0]], [])


def test_shipped_policy_follows_the_human_and_a_standing_robot_does_not():
    """Real rollouts on the shipped synthetic clips: the shipped policy against a controller that holds the
    spawn pose whatever the human does, on the mapper-free measure and on the common judge."""
    from crossloco.learn.trained import load_trained

    from .test_evaluate import SHIPPED, _Stand

    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=3.0)
    walker = evaluate(runner.task, runner.policy, runner.mappers, episodes=1, method="shipped", falls=False)
    stander = evaluate(runner.task, _Stand(), runner.mappers, episodes=1, method="stands", falls=False)
    mf_walk, mf_stand = walker.summary()["MF"], stander.summary()["MF"]
    assert mf_walk > 0.3 and mf_walk > mf_stand + 0.25, (mf_walk, mf_stand)
    scores = judge_scores([walker, stander], steps=300)
    judged = [planned_acr(eps) for eps in scores["judge"]]
    assert judged[0] > judged[1] + 0.05, judged


def test_compare_table_reports_the_judge_beside_own_acr(methods, tmp_path):
    import json

    from crossloco.evaluation.compare import compare_table, method_rows

    judged = judge_scores(methods, steps=100, hidden=SMALL)
    rows = method_rows(methods, judged=judged)
    for row, ev, eps, lomo in zip(rows, methods, judged["judge"], judged["lomo"]):
        held = row["splits"]["held-out"]
        assert held["judge_ACR"]["mean"] == pytest.approx(planned_acr(_held(eps)))
        assert held["judge_ACR_lomo"]["mean"] == pytest.approx(planned_acr(_held(lomo)))
        assert held["ACR"]["mean"] == pytest.approx(0.5)  # own ACR: what each evaluation says of itself
        lo, hi = held["judge_ACR"]["bootstrap95"]
        assert lo <= held["judge_ACR"]["mean"] <= hi
        assert held["MF"]["mean"] == pytest.approx(following_by_split(ev)["held-out"]["MF"])
    md, _ = compare_table(methods, tmp_path, judged=judged)
    assert (tmp_path / "tradeoff.png").stat().st_size > 1000
    text = md.read_text()
    assert "| own ACR | judge-ACR‡ | judge-ACR, LOMO‡ | DIV | RTR | MF§ |" in text and "the common judge" in text
    table = json.loads((tmp_path / "compare.json").read_text())
    assert table["judge_fit"]["pairs_per_method"] == (CLIPS - len(HELD)) * STEPS
    assert set(table["judge_lomo_fits"]) == {"follows-a", "follows-b", "ignores"}
