"""The correct-rate stand-in on synthetic poses: robot motion that is a fixed linear view of the human motion is
identified, noise and a constant pose score chance, the judge of a method never sees that method's rollouts, and
one method alone has no judge."""

import math

import numpy as np
import pytest

import crossloco.evaluation.compare as C
from crossloco.evaluation.compare import correct_rate
from crossloco.evaluation.evaluate import EpisodeResult, Evaluation

CLIPS, T = 16, 40


@pytest.fixture(scope="module")
def humans():
    """16 distinct, smooth human clips (T, 23): views of an 8-dim latent motion."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(8, 23))
    t = np.arange(T)[:, None]
    return [np.sin(0.08 * t * (1 + 0.3 * rng.normal(size=8)) + rng.uniform(0, 6, 8)) @ A for _ in range(CLIPS)]


W = np.random.default_rng(1).normal(size=(23, 17)) / math.sqrt(23)  # every faithful method's robot pose map


def _method(humans, name, kind, seed=0):
    rng = np.random.default_rng(seed)
    poses, eps = [], []
    for k, h in enumerate(humans):
        p_r = {"linear": h @ W + 0.05 * rng.normal(size=(T, 17)), "noise": rng.normal(size=(T, 17)),
               "constant": np.full((T, 17), 0.3)}[kind]
        poses.append((p_r.astype(np.float32), h.astype(np.float32)))
        eps.append(EpisodeResult(f"clip{k}", 0.0, T, T, 0.5, 0.5, True, 1.0, 0.0, split="held-out" if k % 4 == 0 else "train"))
    return Evaluation("test", name, eps, 0, 0, 0, 0, poses=poses)


def test_linear_robot_motion_is_identified_noise_and_a_constant_pose_are_chance(humans, one_torch_thread):
    evs = [_method(humans, "A", "linear", 1), _method(humans, "B", "linear", 2), _method(humans, "B", "linear", 3),
           _method(humans, "noise", "noise", 4), _method(humans, "constant", "constant")]
    a, b1, b2, noise, const = correct_rate(evs, epochs=20)
    assert min(a["all"], b1["all"], b2["all"]) > 0.9  # chance is 25%
    assert a["train"] > 0.9 and a["held-out"] > 0.9  # trials are also counted per split of the human clip
    assert noise["all"] < 0.55  # 16 trials at p = 1/4: 9 or more right has probability 0.003
    assert const["all"] == 0.25  # four identical robot motions: a four-way tie, 1/4 credit each trial


def test_the_judge_of_a_method_never_sees_that_methods_rollouts(humans, monkeypatch):
    """Spy on the judge's training: for each method, the rows it was trained on are exactly the other methods'
    robot poses, and the robot poses it scores are all the method's own (both seeds of "B" left out together)."""
    evs = [_method(humans, "A", "noise", 1), _method(humans, "B", "noise", 2), _method(humans, "B", "noise", 3),
           _method(humans, "C", "noise", 4)]
    rows = {id(ev): {r.tobytes() for p, _ in ev.poses for r in p} for ev in evs}
    fit, calls = C._fit_judge, []

    def spy(p_r, p_h, epochs, seed):
        judge = fit(p_r, p_h, epochs, seed)
        seen, scored = {r.tobytes() for r in p_r}, set()
        calls.append((seen, scored))

        class Spy:
            def human(self, h):
                return judge.human(h)

            def __call__(self, p):
                scored.update(r.tobytes() for r in p)
                return judge(p)

        return Spy()

    monkeypatch.setattr(C, "_fit_judge", spy)
    correct_rate(evs, epochs=1)
    assert len(calls) == 3  # one judge per method
    for (seen, scored), method in zip(calls, ("A", "B", "C")):
        own = set().union(*(rows[id(ev)] for ev in evs if ev.method == method))
        others = set().union(*(rows[id(ev)] for ev in evs if ev.method != method))
        assert seen == others and scored == own and not seen & scored


def test_one_method_has_no_judge():
    evs = [_method([np.ones((T, 23))] * 4, "A", "noise", s) for s in (1, 2)]
    assert all(math.isnan(r["all"]) for r in correct_rate(evs, epochs=1))


def test_the_tables_correct_rate_has_a_bootstrap_interval_over_the_trials(humans, one_torch_thread):
    """Each trial's credit comes back with the rates; the table's cell (two seeds) is their mean over seeds with a
    percentile bootstrap interval over each seed's trials, against NumPy with the same seeded draws; a constant
    pose's credit is exactly 1/4 in every trial, so its interval is [25%, 25%]."""
    evs = [_method(humans, "A", "linear", 1), _method(humans, "A", "linear", 2), _method(humans, "noise", "noise", 4),
           _method(humans, "constant", "constant")]
    rates = correct_rate(evs, epochs=5)
    for r in rates:
        assert r["all"] == pytest.approx(np.mean(r["credits"]["all"])) and len(r["credits"]["all"]) == CLIPS
    rows = C.method_rows(evs, rates, resamples=500, seed=3)
    cell = rows[0]["splits"]["train"]["correct_rate"]
    rng, stat = np.random.default_rng(3), np.zeros(500)
    for r in rates[:2]:
        x = np.asarray(r["credits"]["train"])
        stat += x[rng.integers(0, len(x), size=(500, len(x)))].mean(1) / 2
    assert cell["bootstrap95"] == pytest.approx(list(np.percentile(stat, [2.5, 97.5])))
    assert cell["bootstrap95"][0] <= cell["mean"] <= cell["bootstrap95"][1]
    assert rows[2]["splits"]["all"]["correct_rate"]["bootstrap95"] == pytest.approx([0.25, 0.25])
    assert C._cell(rows[2]["splits"]["all"]["correct_rate"], pct=True) == "25% [25, 25]"
