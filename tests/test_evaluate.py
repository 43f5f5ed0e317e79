"""Evaluation: DIV against analytic expectations, the per-episode metrics against a hand-rolled rollout, falls and
splits against NumPy arithmetic on the rollout's own reward stream, the CLI."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.evaluation.evaluate import EpisodeResult, Evaluation, diversity, evaluate
from crossloco.evaluation.report import load_evaluation, write_report
from crossloco.learn.trained import load_trained

from .test_mappers import numpy_reward

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"
# a labelling of the eight shipped clips for the split tests (the shipped policy trained on all of them)
SPLITS = ["train", "held-out", "train", "train", "held-out", "train", "train", "held-out"]


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The shipped policy on the eight synthetic clips for 1 s, with three clips labelled held-out: (runner, ev)."""
    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.0)
    runner.task.motion.splits = list(SPLITS)
    return runner, evaluate(runner.task, runner.policy, runner.mappers, episodes=1)


def test_diversity_is_the_mean_paired_distance_in_raw_units():
    # x, y ~ N(mu, s^2 I_D): ||x - y|| = s sqrt(2) chi_D, E[chi_D] = sqrt(2) Gamma((D+1)/2) / Gamma(D/2)
    D, s = 15, 7.0
    pool = np.random.default_rng(3).normal(size=(20000, D)) * s + 2.0  # the offset cancels, the scale stays
    mean, std, subset = diversity(pool, subset=2000, repeats=10)
    expected = s * math.sqrt(2) * math.sqrt(2) * math.exp(math.lgamma((D + 1) / 2) - math.lgamma(D / 2))
    assert subset == 2000 and abs(mean - expected) < 0.02 * expected and std < 0.05 * s
    # one value and another, equally often, 1 apart: a pair differs with probability 1/2
    two = np.repeat([[0.0], [1.0]], 1000, axis=0)
    assert abs(diversity(two, subset=500, repeats=20)[0] - 0.5) < 0.05
    assert diversity(two)[2] == 300  # default subset
    assert diversity(np.ones((1, 3)))[2] == 0 and math.isnan(diversity(np.ones((1, 3)))[0])


def test_diversity_of_identical_states_is_zero_and_scales_with_the_features():
    assert diversity(np.tile(np.arange(15.0), (400, 1)))[:2] == (0.0, 0.0)
    pool = np.random.default_rng(1).normal(size=(600, 15))
    for k in (0.01, 3.0):
        scaled, base = diversity(k * pool, subset=200, repeats=5, seed=4), diversity(pool, subset=200, repeats=5, seed=4)
        assert scaled[0] == pytest.approx(k * base[0], rel=1e-12) and scaled[1] == pytest.approx(k * base[1], rel=1e-9)


class _Stand:
    """A standing controller: joint targets pulled back to the spawn pose (a stiffer PD through the action),
    whatever the human does."""

    def act_inference(self, obs, noise=None):
        q0 = torch.tensor([0.0, 0.6, -1.25] * 4)  # the spawn (default) joint angles
        return 3.0 * (q0 - obs[:, 5:17]) / 0.25  # action_scale 0.25: target offset = 3 x the joint's error


def test_a_standing_policy_is_less_diverse_than_the_walking_one_on_the_same_clips(shipped, tmp_path):
    runner, walking = shipped
    stand = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.0)
    stand.policy = _Stand()
    standing = evaluate(stand.task, stand.policy, stand.mappers, episodes=1)
    assert all(e.upright for e in standing.episodes)  # it stands, it does not fall
    assert standing.div_mean < 0.5 * walking.div_mean
    # DIV is the raw-unit diversity of the pooled Psi(s_r) of every played step
    pool = np.concatenate(walking.features)
    assert pool.shape == (400, 15) and walking.div_mean == pytest.approx(diversity(pool)[0], rel=1e-12)
    assert walking.div_mean < 2.0  # standardised features gave ~5 for any policy; raw ones are ~0.6 m/s / rad


def test_episode_metrics_equal_a_hand_rolled_rollout(shipped, tmp_path):
    runner, ev = shipped
    assert [e.clip for e in ev.episodes] == runner.task.motion.names and all(e.steps == 50 for e in ev.episodes)
    # the same thing by hand: every env on its clip from frame 0, mean action, 50 steps
    ref = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.0)
    ref.task.start_episodes(torch.arange(8))
    obs, cpd, root, psi = ref.task.observations(), [], [], []
    with torch.no_grad():
        for _ in range(50):
            s_r = ref.task.env.obs["s_r"]  # Psi(s_r) of the state the step starts from: v_root (heading frame), q
            psi.append(torch.cat([s_r[:, 17:20], s_r[:, 5:17]], 1).clone())
            obs, rewards, dones, info = ref.task.step(ref.policy.act_inference(obs))
            cpd.append(ref.mappers.correspondence_reward(info["p_h"], info["p_r"]))
            root.append(info["terms"]["r_root"].clone())
    assert bool(dones.all() and info["time_outs"].all())  # the 1 s episode length ends them together
    np.testing.assert_allclose([e.acr_played for e in ev.episodes], torch.stack(cpd).mean(0).numpy(), rtol=1e-5)
    np.testing.assert_allclose([e.rtr_played for e in ev.episodes], torch.stack(root).mean(0).numpy(), rtol=1e-5)
    assert all(e.upright and e.completion == 1.0 and e.acr == e.acr_played for e in ev.episodes)  # nothing unplayed
    np.testing.assert_allclose(np.stack(ev.features, 1), torch.stack(psi).numpy(), rtol=1e-5, atol=1e-6)
    # the factors of r_cpd over the stored (p_r, p_h) pairs, by NumPy; their product per step is the env's r_cpd
    p_r = torch.as_tensor(np.concatenate([p for p, _ in ev.poses]))
    p_h = torch.as_tensor(np.concatenate([h for _, h in ev.poses]))
    cross, _, e_r2h, e_cycle = numpy_reward(runner.mappers, p_h, p_r)
    assert ev.totals["r2h_factor"] == pytest.approx(np.exp(-e_r2h).mean(), rel=1e-5)
    assert ev.totals["cycle_factor"] == pytest.approx(np.exp(-e_cycle).mean(), rel=1e-5)
    assert cross.mean() == pytest.approx(torch.stack(cpd).mean().item(), rel=1e-5)


def test_falls_count_the_unplayed_steps_as_zero(tmp_path):
    """A base-height limit the gait dips below makes most episodes fall: per episode and in total, ACR and RTR are
    the sums of the rewards up to the fall over the planned steps (NumPy on the reward stream the rollout itself
    produced), ACR_played and RTR_played the means over the played steps; a library without splits is "train"."""
    runner = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.0, env__min_base_height=0.4)
    runner.task.motion.splits = None
    stream, step = [], runner.task.step

    def spy(actions):
        out = step(actions)
        extras = out[3]
        stream.append((runner.mappers.correspondence_reward(extras["p_h"], extras["p_r"]), extras["terms"]["r_root"].clone(),
                       out[2].clone(), extras["time_outs"].clone()))
        return out

    runner.task.step = spy
    ev = evaluate(runner.task, runner.policy, runner.mappers, episodes=1)
    cpd, root, done, timeout = (torch.stack(x).numpy() for x in zip(*stream))
    first = done.argmax(0)  # the step each episode ended on (every one ends within the second)
    assert done.any(0).all()
    fell = ~timeout[first, np.arange(8)]
    assert 2 <= fell.sum() <= 7  # some fall, some do not
    played, planned = first + 1, np.full(8, 50)  # 1 s at 50 Hz: every clip is longer
    acr = np.array([cpd[: played[i], i].sum() for i in range(8)])
    rtr = np.array([root[: played[i], i].sum() for i in range(8)])
    assert [e.steps for e in ev.episodes] == played.tolist() and [e.planned_steps for e in ev.episodes] == planned.tolist()
    assert [e.upright for e in ev.episodes] == (~fell).tolist()
    np.testing.assert_allclose([e.acr for e in ev.episodes], acr / planned, rtol=1e-5)
    np.testing.assert_allclose([e.rtr for e in ev.episodes], rtr / planned, rtol=1e-5)
    np.testing.assert_allclose([e.acr_played for e in ev.episodes], acr / played, rtol=1e-5)
    s = ev.summary()
    assert s["ACR"] == pytest.approx(acr.sum() / planned.sum(), rel=1e-5)
    assert s["RTR"] == pytest.approx(rtr.sum() / planned.sum(), rel=1e-5)
    assert s["ACR_played"] == pytest.approx(acr.sum() / played.sum(), rel=1e-5)
    assert s["RTR_played"] == pytest.approx(rtr.sum() / played.sum(), rel=1e-5)
    assert s["ACR"] == pytest.approx(s["ACR_played"] * s["steps"] / s["planned_steps"], rel=1e-9)
    assert s["ACR"] < s["ACR_played"] and s["RTR"] < s["RTR_played"]
    assert s["upright"] == pytest.approx(1 - fell.mean()) and s["completion"] == pytest.approx((played / planned).mean())
    assert {e.split for e in ev.episodes} == {"train"} and list(s["splits"]) == ["train"]
    assert s["splits"]["train"]["ACR"] == s["ACR"] and s["splits"]["train"]["DIV"] == s["DIV"]


def test_splits_are_reported_apart_in_the_summary_and_the_files(shipped, tmp_path):
    runner, ev = shipped
    assert [e.split for e in ev.episodes] == SPLITS
    s = write_report(ev, tmp_path)
    assert list(s["splits"]) == ["train", "held-out"]
    for name in ("train", "held-out"):
        eps = [e for e in ev.episodes if e.split == name]
        part = s["splits"][name]
        w = np.array([e.steps for e in eps], dtype=float)
        assert part["episodes"] == len(eps) == SPLITS.count(name)
        assert part["ACR"] == pytest.approx(np.sum(w * [e.acr_played for e in eps]) / sum(e.planned_steps for e in eps))
        assert part["RTR_played"] == pytest.approx(np.average([e.rtr_played for e in eps], weights=w))
        feats = np.concatenate([f for f, e in zip(ev.features, ev.episodes) if e.split == name])
        assert (part["DIV"], part["DIV_std"], part["div_subset"]) == pytest.approx(diversity(feats))
        lo, hi = part["ACR_bootstrap95"]
        assert lo <= part["ACR"] <= hi
    rows = list(csv.DictReader((tmp_path / "per_clip.csv").open()))
    assert [r["split"] for r in rows] == SPLITS and float(rows[0]["acr"]) == pytest.approx(ev.episodes[0].acr, abs=1e-5)
    md = (tmp_path / "metrics.md").read_text()
    assert "| | all clips | train | held-out |" in md and "| ACR, played steps |" in md
    # the files read back give the same summary
    back = load_evaluation(tmp_path).summary()
    assert back["splits"] == s["splits"] and back["ACR"] == s["ACR"] and back["DIV"] == s["DIV"]


def test_cli_eval_and_compare(tmp_path, one_torch_thread):
    a, b = tmp_path / "a", tmp_path / "b"
    for out, extra in ((a, []), (b, ["--stochastic"])):
        r = CliRunner().invoke(cli, ["eval", str(SHIPPED), "--seconds", "0.5", "--out", str(out), *extra])
        assert r.exit_code == 0, r.output
        assert (out / "metrics.json").is_file() and (out / "metrics.md").is_file() and (out / "per_clip.csv").is_file()
    sampled_output = r.output
    summary = json.loads((a / "metrics.json").read_text())["summary"]
    assert summary["episodes"] == 8 and 0 <= summary["ACR"] <= 1 and 0 <= summary["RTR"] <= 1
    assert summary["actions"] == "mean" and "deterministic policy" in (a / "metrics.md").read_text()
    sampled = json.loads((b / "metrics.json").read_text())["summary"]
    assert sampled["actions"] == "sampled, seed 0" and sampled["method"].endswith("(sampled actions)")
    assert "actions sampled, seed 0" in (b / "metrics.md").read_text()
    assert f"ACR {sampled['ACR']:.3f}  RTR {sampled['RTR']:.3f} (falls counted" in sampled_output  # the console line
    assert all(f"{name} ({part['episodes']} episodes): ACR {part['ACR']:.3f}" in sampled_output
               for name, part in sampled["splits"].items())
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", str(a), str(b), "--name", "run A", "--name", "run B",
                                 "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    table = (tmp_path / "cmp" / "compare.md").read_text().splitlines()
    assert table[0].startswith("| method | clips | seeds | own ACR | judge-ACR‡ | DIV | RTR | MF§ | correct rate* |")
    assert table[2].startswith("| run A | ") and table[2].split(" | ")[2] == "1"  # one seed
    assert any(line.startswith("| run B | ") for line in table[3:5])
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    assert "stand-in" in "\n".join(table) and "leave one method out" in "\n".join(table)
    rows = json.loads((tmp_path / "cmp" / "compare.json").read_text())["methods"]
    assert rows[0]["splits"]["all"]["ACR"]["mean"] == pytest.approx(summary["ACR"])
    assert 0 <= rows[0]["splits"]["all"]["correct_rate"]["mean"] <= 1
    # sources evaluated inside --compare keep their reports in the table's folder, one per method
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", str(SHIPPED), str(a), "--name", "shipped (fresh)", "--name", "run A",
                                 "--seconds", "0.5", "--out", str(tmp_path / "cmp2")])
    assert r.exit_code == 0, r.output
    fresh = json.loads((tmp_path / "cmp2" / "shipped-fresh" / "metrics.json").read_text())["summary"]
    assert fresh["ACR"] == pytest.approx(summary["ACR"], abs=1e-6)  # the same deterministic rollout as run A's
    r = CliRunner().invoke(cli, ["eval", str(tmp_path / "missing.pt")])
    assert r.exit_code != 0 and "missing.pt" in r.output
    r = CliRunner().invoke(cli, ["eval", str(a), str(b)])
    assert r.exit_code != 0 and "--compare" in r.output


def test_speeds_match_the_reference_trajectory_and_the_base_displacement(shipped, tmp_path):
    """ref_speed_mps is the clip's own root path (HumanClip.trajectory x the root scale, by NumPy); speed_mps
    agrees with the base's displacement per step; speed_ratio weighs the locomotion episodes by their steps."""
    runner, ev = shipped
    m = runner.task.motion
    for c, e in enumerate(ev.episodes):
        clip = m.clips[c]
        traj = clip.trajectory(m.cfg.root_smoothing_s)
        # steps 1..49 (the last step is the reset one); the step's target is one frame ahead of the step's start
        v = np.hypot(traj[2:50, 2], traj[2:50, 3]) * m.clip_scale_np[c]
        assert e.ref_speed_mps == pytest.approx(v.mean(), rel=0.02, abs=2e-3), e.clip
    # the base: mean speed against the mean displacement of a hand-rolled run of the same policy
    ref = load_trained(SHIPPED, num_envs=8, env__episode_length_s=1.0)
    ref.task.start_episodes(torch.arange(8))
    obs, xy = ref.task.observations(), [ref.task.env.obs["root"][:, :2].clone()]
    with torch.no_grad():
        for _ in range(49):
            obs, *_ = ref.task.step(ref.policy.act_inference(obs))
            xy.append(ref.task.env.obs["root"][:, :2].clone())
    disp = (torch.stack(xy).diff(dim=0).norm(dim=2).mean(0) / runner.cfg.env.policy_dt).numpy()
    np.testing.assert_allclose([e.speed_mps for e in ev.episodes], disp, rtol=0.2, atol=0.03)
    fake = Evaluation("x", "y", [EpisodeResult("a", 0, 10, 10, 1, 1, True, 0, 0, speed_mps=0.1, ref_speed_mps=0.5),
                                 EpisodeResult("b", 0, 30, 40, 1, 1, False, 0, 0, speed_mps=0.4, ref_speed_mps=0.5),
                                 EpisodeResult("c", 0, 50, 50, 1, 1, True, 0, 0, speed_mps=0.3, ref_speed_mps=0.1)], 0, 0, 1, 1)
    assert fake.speed_ratio() == pytest.approx((0.1 * 10 + 0.4 * 30) / (0.5 * 40))  # "c" is not locomotion
    fake.episodes[0].rtr_played, fake.episodes[1].rtr_played, fake.episodes[2].rtr_played = 0.2, 0.6, 0.9
    # over the planned steps ("b" fell after 30 of 40), "c" left out
    assert fake.rtr_locomotion() == pytest.approx((0.2 * 10 + 0.6 * 30) / 50)
    assert fake.summary()["RTR_locomotion"] == pytest.approx(0.4)
    fake.episodes = fake.episodes[2:]
    assert fake.summary()["RTR_locomotion"] is None and fake.summary()["speed_ratio_locomotion"] is None


def test_stochastic_evaluation_samples_pi_reproducibly_and_tends_to_the_mean_as_sigma_vanishes(tmp_path):
    """--stochastic plays a = mu + sigma eps (eps from a seeded generator): the same seed gives the same episodes,
    and with sigma -> 0 the episodes equal the deterministic ones (the analytic limit)."""
    def run(name, stochastic, seed=0, log_std=None):
        runner = load_trained(SHIPPED, num_envs=8,
                                    env__episode_length_s=0.5)
        if log_std is not None:
            with torch.no_grad():
                runner.policy.log_std.fill_(log_std)
        return evaluate(runner.task, runner.policy, runner.mappers, episodes=1, stochastic=stochastic, seed=seed)

    mean, a, b, c = run("m", False), run("a", True), run("b", True), run("c", True, seed=1)
    rtr = lambda ev: np.array([e.rtr for e in ev.episodes])  # noqa: E731
    np.testing.assert_array_equal(rtr(a), rtr(b))
    assert np.abs(rtr(a) - rtr(mean)).max() > 1e-4 and np.abs(rtr(a) - rtr(c)).max() > 1e-4
    tiny = run("t", True, log_std=-30.0)  # sigma = 1e-13
    np.testing.assert_allclose(rtr(tiny), rtr(mean), rtol=1e-6)
    assert (a.actions, mean.actions) == ("sampled, seed 0", "mean") and a.summary()["actions"] == "sampled, seed 0"
