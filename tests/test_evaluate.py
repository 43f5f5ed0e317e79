"""Evaluation: DIV against analytic expectations, the per-episode metrics against a hand-rolled rollout, the CLI."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.evaluate import EpisodeResult, Evaluation, correct_rate, diversity, evaluate
from crossloco.runner import Runner

from .test_mappers import numpy_reward

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"


def test_diversity_of_gaussian_pool_matches_the_chi_mean():
    # x, y ~ N(0, I_D): ||x - y|| = sqrt(2) chi_D, E[chi_D] = sqrt(2) Gamma((D+1)/2) / Gamma(D/2)
    D = 15
    pool = np.random.default_rng(3).normal(size=(20000, D)) * 7.0 + 2.0  # scale/offset removed by standardising
    mean, std, subset = diversity(pool, subset=2000, repeats=10)
    expected = math.sqrt(2) * math.sqrt(2) * math.exp(math.lgamma((D + 1) / 2) - math.lgamma(D / 2))
    assert subset == 2000 and abs(mean - expected) < 0.02 * expected and std < 0.05
    # a pool of one repeated motion has no diversity; two equally likely values standardise to +-1
    assert diversity(np.ones((100, 3)))[0] == 0.0
    two = np.repeat([[0.0], [1.0]], 1000, axis=0)
    assert abs(diversity(two, subset=500, repeats=20)[0] - 1.0) < 0.08
    assert diversity(two)[2] == 300  # default subset


def test_episode_metrics_equal_a_hand_rolled_rollout(tmp_path):
    runner = Runner.from_policy(SHIPPED, num_envs=8, out_dir=tmp_path / "a", log=lambda s: None, env__episode_length_s=1.0)
    ev = evaluate(runner, episodes=1)
    assert [e.clip for e in ev.episodes] == runner.motion.names and all(e.steps == 50 for e in ev.episodes)
    # the same thing by hand: every env on its clip from frame 0, mean action, 50 steps
    ref = Runner.from_policy(SHIPPED, num_envs=8, out_dir=tmp_path / "b", log=lambda s: None, env__episode_length_s=1.0)
    ref.start_episodes(torch.arange(8))
    obs, cpd, root = ref.observations(), [], []
    with torch.no_grad():
        for _ in range(50):
            obs, rewards, dones, info = ref.step(ref.policy.act_inference(obs))
            cpd.append(rewards["r_cpd"].clone())
            root.append(rewards["r_root"].clone())
    assert bool(dones.all() and info["time_outs"].all())  # the 1 s episode length ends them together
    np.testing.assert_allclose([e.acr for e in ev.episodes], torch.stack(cpd).mean(0).numpy(), rtol=1e-5)
    np.testing.assert_allclose([e.rtr for e in ev.episodes], torch.stack(root).mean(0).numpy(), rtol=1e-5)
    assert all(e.upright and e.completion == 1.0 for e in ev.episodes)
    # the factors of r_cpd over the stored (p_r, p_h) pairs, by NumPy; their product per step is the env's r_cpd
    p_r = torch.as_tensor(np.concatenate([p for p, _ in ev.poses]))
    p_h = torch.as_tensor(np.concatenate([h for _, h in ev.poses]))
    cross, _, e_r2h, e_cycle = numpy_reward(runner.mappers, p_h, p_r)
    assert ev.totals["r2h_factor"] == pytest.approx(np.exp(-e_r2h).mean(), rel=1e-5)
    assert ev.totals["cycle_factor"] == pytest.approx(np.exp(-e_cycle).mean(), rel=1e-5)
    assert cross.mean() == pytest.approx(torch.stack(cpd).mean().item(), rel=1e-5)


def test_cli_eval_and_compare(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out, extra in ((a, []), (b, ["--stochastic"])):
        r = CliRunner().invoke(cli, ["eval", str(SHIPPED), "--seconds", "0.5", "--out", str(out), *extra])
        assert r.exit_code == 0, r.output
        assert (out / "metrics.json").is_file() and (out / "metrics.md").is_file() and (out / "per_clip.csv").is_file()
    summary = json.loads((a / "metrics.json").read_text())["summary"]
    assert summary["episodes"] == 8 and 0 <= summary["ACR"] <= 1 and 0 <= summary["RTR"] <= 1
    assert summary["actions"] == "mean" and "deterministic policy" in (a / "metrics.md").read_text()
    sampled = json.loads((b / "metrics.json").read_text())["summary"]
    assert sampled["actions"] == "sampled, seed 0" and sampled["method"].endswith("(sampled actions)")
    assert "actions sampled, seed 0" in (b / "metrics.md").read_text()
    r = CliRunner().invoke(cli, ["eval", "--compare", str(a), str(b), "--name", "run A", "--name", "run B",
                                 "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    table = (tmp_path / "cmp" / "compare.md").read_text().splitlines()
    assert table[0].startswith("| method | ACR | DIV | RTR") and table[2].startswith("| run A |") and table[3].startswith("| run B |")
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    assert "correct rate" in table[0] and "stand-in" in "\n".join(table)
    # sources evaluated inside --compare keep their reports in the table's folder, one per method
    r = CliRunner().invoke(cli, ["eval", "--compare", str(SHIPPED), str(a), "--name", "shipped (fresh)", "--name", "run A",
                                 "--seconds", "0.5", "--out", str(tmp_path / "cmp2")])
    assert r.exit_code == 0, r.output
    fresh = json.loads((tmp_path / "cmp2" / "shipped-fresh" / "metrics.json").read_text())["summary"]
    assert fresh["ACR"] == pytest.approx(summary["ACR"], abs=1e-6)  # the same deterministic rollout as run A's
    r = CliRunner().invoke(cli, ["eval", str(tmp_path / "missing.pt")])
    assert r.exit_code != 0 and "missing.pt" in r.output
    r = CliRunner().invoke(cli, ["eval", str(a), str(b)])
    assert r.exit_code != 0 and "--compare" in r.output


def test_correct_rate_tells_a_faithful_method_from_an_unrelated_one():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(8, 23)), rng.normal(size=(8, 17))  # both poses are views of an 8-dim motion
    t = np.arange(60)[:, None]

    def episodes(faithful):
        poses, eps = [], []
        for k in range(24):  # 24 different human clips, smooth and distinct
            z = np.sin(0.05 * t * (1 + 0.3 * rng.normal(size=8)) + rng.uniform(0, 6, 8))
            p_h = z @ A
            p_r = np.tanh(z @ B / 3) if faithful else rng.normal(size=(60, 17))
            poses.append((p_r.astype(np.float32), p_h.astype(np.float32)))
            eps.append(EpisodeResult(f"clip{k}", 0.0, 60, 60, 0.5, 0.5, True, 1.0, 0.0))
        return Evaluation("test", "faithful" if faithful else "unrelated", eps, 0, 0, 0, 0, poses=poses)

    good, bad = correct_rate([episodes(True), episodes(False)], epochs=100)
    assert good > 0.9  # the robot motion identifies its human source
    assert bad < 0.6  # chance is 25%; 24 trials leave room for luck


def test_speeds_match_the_reference_trajectory_and_the_base_displacement(tmp_path):
    """ref_speed_mps is the clip's own root path (HumanClip.trajectory x the root scale, by NumPy); speed_mps
    agrees with the base's displacement per step; speed_ratio weighs the locomotion episodes by their steps."""
    from crossloco.evaluate import EpisodeResult, Evaluation

    runner = Runner.from_policy(SHIPPED, num_envs=8, out_dir=tmp_path / "a", log=lambda s: None, env__episode_length_s=1.0)
    ev = evaluate(runner, episodes=1)
    m = runner.motion
    for c, e in enumerate(ev.episodes):
        clip = m.clips[c]
        traj = clip.trajectory(m.cfg.root_smoothing_s)
        # steps 1..49 (the last step is the reset one); the step's target is one frame ahead of the step's start
        v = np.hypot(traj[2:50, 2], traj[2:50, 3]) * m.clip_scale_np[c]
        assert e.ref_speed_mps == pytest.approx(v.mean(), rel=0.02, abs=2e-3), e.clip
    # the base: mean speed against the mean displacement of a hand-rolled run of the same policy
    ref = Runner.from_policy(SHIPPED, num_envs=8, out_dir=tmp_path / "b", log=lambda s: None, env__episode_length_s=1.0)
    ref.start_episodes(torch.arange(8))
    obs, xy = ref.observations(), [ref.env.obs["root"][:, :2].clone()]
    with torch.no_grad():
        for _ in range(49):
            obs, *_ = ref.step(ref.policy.act_inference(obs))
            xy.append(ref.env.obs["root"][:, :2].clone())
    disp = (torch.stack(xy).diff(dim=0).norm(dim=2).mean(0) / runner.cfg.env.policy_dt).numpy()
    np.testing.assert_allclose([e.speed_mps for e in ev.episodes], disp, rtol=0.2, atol=0.03)
    fake = Evaluation("x", "y", [EpisodeResult("a", 0, 10, 10, 1, 1, True, 0, 0, speed_mps=0.1, ref_speed_mps=0.5),
                                 EpisodeResult("b", 0, 30, 30, 1, 1, True, 0, 0, speed_mps=0.4, ref_speed_mps=0.5),
                                 EpisodeResult("c", 0, 50, 50, 1, 1, True, 0, 0, speed_mps=0.3, ref_speed_mps=0.1)], 0, 0, 1, 1)
    assert fake.speed_ratio() == pytest.approx((0.1 * 10 + 0.4 * 30) / (0.5 * 40))  # "c" is not locomotion
    fake.episodes[0].rtr, fake.episodes[1].rtr, fake.episodes[2].rtr = 0.2, 0.6, 0.9
    assert fake.rtr_locomotion() == pytest.approx((0.2 * 10 + 0.6 * 30) / 40)  # step-weighted, "c" left out
    assert fake.summary()["RTR_locomotion"] == pytest.approx(0.5)
    fake.episodes = fake.episodes[2:]
    assert fake.summary()["RTR_locomotion"] is None and fake.summary()["speed_ratio_locomotion"] is None


def test_stochastic_evaluation_samples_pi_reproducibly_and_tends_to_the_mean_as_sigma_vanishes(tmp_path):
    """--stochastic plays a = mu + sigma eps (eps from a seeded generator): the same seed gives the same episodes,
    and with sigma -> 0 the episodes equal the deterministic ones (the analytic limit)."""
    def run(name, stochastic, seed=0, log_std=None):
        runner = Runner.from_policy(SHIPPED, num_envs=8, out_dir=tmp_path / name, log=lambda s: None,
                                    env__episode_length_s=0.5)
        if log_std is not None:
            with torch.no_grad():
                runner.policy.log_std.fill_(log_std)
        return evaluate(runner, episodes=1, stochastic=stochastic, seed=seed)

    mean, a, b, c = run("m", False), run("a", True), run("b", True), run("c", True, seed=1)
    rtr = lambda ev: np.array([e.rtr for e in ev.episodes])  # noqa: E731
    np.testing.assert_array_equal(rtr(a), rtr(b))
    assert np.abs(rtr(a) - rtr(mean)).max() > 1e-4 and np.abs(rtr(a) - rtr(c)).max() > 1e-4
    tiny = run("t", True, log_std=-30.0)  # sigma = 1e-13
    np.testing.assert_allclose(rtr(tiny), rtr(mean), rtol=1e-6)
    assert (a.actions, mean.actions) == ("sampled, seed 0", "mean") and a.summary()["actions"] == "sampled, seed 0"
