"""Training end to end on the CPU: the CLI run, exact resume, presets and non-finite handling."""

import csv
import math

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.learn.logger import progress_line
from crossloco.learn.runner import PRESETS, Runner, TrainingError, config_from_checkpoint, load_checkpoint, make_config
from crossloco.sim.reward_terms import NAMES as LOGGED_TERMS

SMALL = dict(network__actor_hidden=(64, 64), network__critic_hidden=(64, 64), network__mapper_hidden=(64, 64))


def _params(runner):
    sd = {**{f"policy.{k}": v for k, v in runner.policy.state_dict().items()},
          **{f"mappers.{k}": v for k, v in runner.mappers.state_dict().items()}}
    return {k: v.detach().clone() for k, v in sd.items()}


def test_cli_train_16_envs_3_iterations(tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", "--num-envs", "16", "--iterations", "3", "--out", str(out), "--save-interval", "2"])
    assert r.exit_code == 0, r.output
    assert "it     3/3" in r.output and "ACR" in r.output and "steps/s" in r.output
    for f in ("config.json", "metrics.csv", "training.png", "checkpoints/last.pt", "checkpoints/ckpt_000002.pt",
              "checkpoints/ckpt_000003.pt"):
        assert (out / f).is_file(), f
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert all(0.0 <= float(r["acr"]) <= 1.0 and 0.0 <= float(r["rtr"]) <= 1.0 for r in rows)
    state = load_checkpoint(out)
    assert state["iteration"] == 3 and state["env_steps"] == 3 * 16 * 24
    # the same folder again without --resume refuses to overwrite the run
    r = CliRunner().invoke(cli, ["train", "--num-envs", "16", "--iterations", "3", "--out", str(out)])
    assert r.exit_code != 0 and "--resume" in r.output
    # --resume continues it; --set there changes the named fields of the checkpoint's config, and says so
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--iterations", "4", "--set", "ppo.entropy_coef=0.005"])
    assert r.exit_code == 0, r.output
    assert "resumed at iteration 3" in r.output and "ppo.entropy_coef=0.005 changed" in r.output
    state = load_checkpoint(out)
    assert state["iteration"] == 4 and config_from_checkpoint(state).ppo.entropy_coef == 0.005


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    cfg = make_config("crossloco", env__num_envs=8, **SMALL)
    straight = Runner(cfg, tmp_path / "a", log=lambda s: None)
    straight.learn(3, save_interval=10)
    first = Runner(cfg, tmp_path / "b", log=lambda s: None)
    first.learn(2, save_interval=2)
    del first
    resumed = Runner(make_config("crossloco", env__num_envs=8, **SMALL), tmp_path / "b", log=lambda s: None)
    assert resumed.resume() and resumed.iteration == 2
    resumed.learn(3, save_interval=10)
    a, b = _params(straight), _params(resumed)
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    with open(tmp_path / "b" / "metrics.csv") as f:
        assert [int(r["iteration"]) for r in csv.DictReader(f)] == [1, 2, 3]


def test_presets():
    assert set(PRESETS) == {"crossloco", "crossloco-joint", "crossloco-paper", "task-only", "r2h-only", "deepmimic",
                            "crossloco-dr", "crossloco-robust"}
    from crossloco.cli.train import train

    preset_option = next(o for o in train.params if o.name == "preset")
    assert set(preset_option.type.choices) == set(PRESETS)  # the CLI offers every preset
    ours, paper = make_config("crossloco"), make_config("crossloco-paper")
    assert (ours.env.observe_root_error, ours.env.max_root_distance, ours.ppo.reward_scale) == (True, 1.0, 0.02)
    assert (paper.env.observe_root_error, paper.env.max_root_distance, paper.ppo.reward_scale) == (False, 0.0, 1.0)
    assert paper.env.reward.weights == ours.env.reward.weights and paper.network == ours.network
    assert make_config("task-only").env.reward.w_cpd == 0.0
    assert make_config("r2h-only").mapper.cpd_mode == "r2h-only"
    # the cycle's gradient: the authors' stop-gradient by default, the joint one as a one-flag ablation and as the
    # paper's text (with Eqs. 6-8 in raw units)
    assert (ours.mapper.cycle_gradient, ours.mapper.pose_distance) == ("stop", "standardized")
    assert make_config("crossloco-joint").mapper.cycle_gradient == "joint"
    assert (paper.mapper.cycle_gradient, paper.mapper.pose_distance) == ("joint", "raw")
    assert make_config("crossloco").env.reward.weights == (1.0, 1.0, 1e-4, 5.0)
    with pytest.raises(ValueError, match="preset=.* must be one of"):
        make_config("deepmimic-typo")


def test_nonfinite_loss_stops_with_a_clear_message(tmp_path):
    runner = Runner(make_config("crossloco", env__num_envs=4, **SMALL), tmp_path, log=lambda s: None)
    runner.learn(1, save_interval=1)
    with torch.no_grad():
        runner.policy.critic[0].weight.fill_(float("nan"))
    with pytest.raises(TrainingError, match=r"iteration 2: non-finite .*last good checkpoint: .*last.pt"):
        runner.learn(2)
    assert load_checkpoint(tmp_path)["iteration"] == 1


def _fake_run(folder, scale):
    folder.mkdir()
    keys = ["iteration", "env_steps", "wall_s", "reward", "acr", "rtr", "episode_length_s", "upright_rate", "loss_r2h", "loss_cycle"]
    with open(folder / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for i in range(1, 6):
            w.writerow([i, i * 1000, i * 2.0] + [scale * i / 10] * (len(keys) - 3))
    return folder


def test_plot_overlays_several_runs(tmp_path):
    import matplotlib.image

    a, b = _fake_run(tmp_path / "a", 1.0), _fake_run(tmp_path / "b", 0.5)
    png = tmp_path / "cmp.png"
    r = CliRunner().invoke(cli, ["plot", str(a), str(b), "--out", str(png), "--label", "CrossLoco", "--label", "Task-only"])
    assert r.exit_code == 0, r.output
    h, w = matplotlib.image.imread(png).shape[:2]
    assert (w, h) == (1320, 715)  # 12 x 6.5 in at 110 dpi
    r = CliRunner().invoke(cli, ["plot", str(a), str(b)])
    assert r.exit_code != 0 and "--out" in r.output
    r = CliRunner().invoke(cli, ["plot", str(a), str(b), "--out", str(png), "--label", "one"])
    assert r.exit_code != 0 and "1 label for 2 runs" in r.output
    r = CliRunner().invoke(cli, ["plot", str(a)])  # one run: its own training.png
    assert r.exit_code == 0 and (a / "training.png").is_file()


def test_locomotion_distance_metric_equals_a_hand_rolled_rollout(tmp_path):
    """metrics' locomotion_distance: base over s̄_root planar speed summed over the steps whose s̄_root moves at
    >= 0.2 m/s, leaving out the steps that ended an episode; the same seed replayed by hand gives the same number."""
    cfg = make_config("crossloco", env__num_envs=8, env__episode_length_s=0.3, **SMALL)  # 15-step episodes: resets
    runner = Runner(cfg, tmp_path / "a", log=lambda s: None)
    row = runner.learn(1)
    with open(tmp_path / "a" / "metrics.csv") as f:
        logged = float(next(csv.DictReader(f))["locomotion_distance"])
    ref = Runner(cfg, tmp_path / "b", log=lambda s: None)
    obs, base, target = ref.task.observations(), 0.0, 0.0
    ep_len, ended, ended_steps = np.zeros(8), 0, 0.0  # the episode count and lengths, step by step
    with torch.no_grad():
        for t in range(cfg.ppo.num_steps_per_env):
            obs, rewards, dones, info = ref.task.step(ref.ppo.act(obs, obs))
            ref.ppo.process_env_step(rewards, dones, info["time_outs"])
            ep_len += 1
            ended += int(dones.sum())
            ended_steps += float(ep_len[dones.numpy()].sum())
            ep_len[dones.numpy()] = 0
            v_ref = np.linalg.norm(ref.task.env.root_reference[:, 2:4].numpy(), axis=1)
            v_base = np.linalg.norm(ref.task.env.obs["root"][:, 2:4].numpy(), axis=1)
            keep = (v_ref >= 0.2) & ~dones.numpy()
            base += v_base[keep].sum()
            target += v_ref[keep].sum()
    assert target > 0 and logged == pytest.approx(base / target, rel=1e-5)
    assert row["locomotion_distance"] == logged or math.isclose(row["locomotion_distance"], logged, rel_tol=1e-6)
    assert ended >= 8 and row["episodes"] == ended  # every 15-step episode ends within the 24 steps
    assert row["episode_length_s"] == pytest.approx(ended_steps / ended * cfg.env.policy_dt, rel=1e-6)


def _tensorboard_steps(run):
    """Every (tag, step) of the run's TensorBoard event files, read with tensorboardX's own protobuf."""
    from tensorboardX.proto.event_pb2 import Event

    seen = []
    for path in sorted((run / "tensorboard").glob("events.out.tfevents.*")):
        data, pos = path.read_bytes(), 0
        while pos + 12 <= len(data):
            n = int.from_bytes(data[pos : pos + 8], "little")
            event = Event.FromString(data[pos + 12 : pos + 12 + n])
            seen += [(v.tag, event.step) for v in event.summary.value]
            pos += 16 + n
    return seen


def test_resume_from_a_damaged_last_checkpoint_and_tensorboard_once(tmp_path):
    """A damaged last.pt is named and passed over for the newest intact ckpt_*.pt; the iterations replayed after it
    appear once in metrics.csv and in TensorBoard."""
    out = tmp_path / "run"
    args = ["train", "--num-envs", "4", "--out", str(out), "--set", "network.actor_hidden=[32,32]",
            "--set", "network.critic_hidden=[32,32]", "--set", "network.mapper_hidden=[32,32]"]
    r = CliRunner().invoke(cli, [*args, "--iterations", "3", "--save-interval", "2"])
    assert r.exit_code == 0, r.output
    for name in ("last.pt", "ckpt_000003.pt"):  # iteration 3 lost; ckpt_000002 intact
        (out / "checkpoints" / name).write_bytes(b"PK\x03\x04 damaged")
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--iterations", "4"])
    assert r.exit_code == 0, r.output
    assert "skipped a damaged checkpoint: " in r.output and "last.pt" in r.output
    assert "ckpt_000002.pt" in r.output and "resumed at iteration 2" in r.output
    with open(out / "metrics.csv") as f:
        assert [int(row["iteration"]) for row in csv.DictReader(f)] == [1, 2, 3, 4]
    steps = [s for tag, s in _tensorboard_steps(out) if tag == "Reward/reward"]
    assert sorted(steps) == [1, 2, 3, 4]
    # nothing intact at all: a one-line error naming the folder
    for f in (out / "checkpoints").glob("*.pt"):
        f.write_bytes(b"junk")
    r = CliRunner().invoke(cli, ["train", "--resume", "--out", str(out), "--iterations", "5"])
    assert r.exit_code != 0 and "no intact checkpoint" in r.output and "Traceback" not in r.output


@pytest.mark.parametrize("flag", ["--num-envs", "--iterations", "--save-interval", "--gpus"])
def test_cli_train_refuses_zero(flag, tmp_path):
    r = CliRunner().invoke(cli, ["train", flag, "0", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and flag in r.output and not (tmp_path / "x").exists()


def test_progress_line_terms_add_up_to_the_reward():
    """The console shows the weighted reward terms, which add up to the printed total, and '-' before any episode ended."""
    import re

    cfg = make_config("deepmimic")
    row = {"iteration": 1, "steps_per_s": 10.0, "reward": 0.0, "r_cpd": 0.4, "r_root": 0.6, "r_tor": -30.0, "r_lim": -0.01,
           "r_imit": 0.5, "episodes": 0, "episode_length_s": float("nan"), "upright_rate": float("nan"), "acr": 0.4,
           "rtr": 0.6, "locomotion_distance": float("nan"), "loss_r2h": 0.1, "loss_cycle": 0.2, "approx_kl": 0.01,
           "learning_rate": 1e-3}
    rc = cfg.env.reward
    row["reward"] = rc.w_cpd * 0.4 + rc.w_root * 0.6 + rc.w_tor * -30.0 + rc.w_lim * -0.01 + rc.w_imitation * 0.5
    line = progress_line(row, 10, 5.0, dict(zip(LOGGED_TERMS, (*rc.weights, rc.w_imitation))))
    total, terms = line.split("r ", 1)[1].split(" = ", 1)
    shown = [float(v) for v in re.findall(r"[a-z]+ ([+-]\d+\.\d+)", terms.split("  ")[0])]
    assert "imit +0.500" in line and "cpd" not in terms.split("  ")[0]  # deepmimic weighs r_cpd and r_root 0
    assert abs(sum(shown) - float(total)) < 2e-3
    assert "nan" not in line and "ep - up -" in line and "loco -" in line


def test_r_cpd_scored_after_the_rollout_gives_the_returns_of_scoring_every_step(tmp_path):
    """With the mappers fixed, r_cpd scored once after the rollout from the stored pairs gives, bit for bit, the
    returns of scoring each step as it happens with the step's pair (p_h one step ahead, p_r before any reset).
    Scoring the post-reset p_r instead gives other returns (the episodes are short, so envs reset mid-rollout)."""
    cfg = make_config("crossloco", env__num_envs=8, env__episode_length_s=0.3, **SMALL)
    a = Runner(cfg, tmp_path / "a", log=lambda s: None)
    obs, sums, _ = a.rollout(a.task.observations())
    assert int(a.score_rollout(sums)) == 0
    a.ppo.compute_returns(obs)

    def per_step(final_p_r: bool):
        b = Runner(cfg, tmp_path / "b", log=lambda s: None)  # same seed: the same actions
        obs, resets = b.task.observations(), 0
        with torch.no_grad():
            for t in range(cfg.ppo.num_steps_per_env):
                obs, rewards, dones, extras = b.task.step(b.ppo.act(obs, obs))
                p_r = extras["p_r"] if final_p_r else b.task.env.obs["p_r"]
                r_cpd = b.mappers.correspondence_reward(extras["p_h"], p_r)
                b.ppo.process_env_step(rewards, dones, extras["time_outs"])
                b.ppo.storage.rewards[t] += cfg.ppo.reward_scale * (cfg.env.reward.w_cpd * r_cpd).view(-1, 1)
                resets += int(dones.sum())
            b.ppo.compute_returns(obs)
        return b.ppo.storage.returns, resets

    returns, resets = per_step(final_p_r=True)
    assert resets > 0 and torch.equal(a.ppo.storage.returns, returns)
    assert not torch.equal(a.ppo.storage.returns, per_step(final_p_r=False)[0])


def test_a_nonfinite_r_cpd_scores_zero_and_is_counted(tmp_path):
    """A pair the mappers score NaN (here a NaN robot pose) adds nothing to the stored rewards and is counted;
    every other reward is the same as without it."""
    cfg = make_config("crossloco", env__num_envs=4, **SMALL)
    runs = []
    for poison in (False, True):
        r = Runner(cfg, tmp_path / str(poison), log=lambda s: None)
        obs, sums, _ = r.rollout(r.task.observations())
        before = r.ppo.storage.rewards.clone()
        if poison:
            r.pairs_r[3, 1, 0] = float("nan")
        runs.append((int(r.score_rollout(sums)), r.ppo.storage.rewards.clone(), before))
    (n_clean, clean, _), (n_bad, bad, bad_before) = runs
    assert n_clean == 0 and n_bad == 1 and torch.isfinite(bad).all()
    assert bad[3, 1] == bad_before[3, 1]  # scored 0: only the env's reward
    keep = torch.ones_like(bad, dtype=torch.bool)
    keep[3, 1] = False
    assert torch.equal(bad[keep], clean[keep])


def test_the_steps_pair_holds_the_ending_episodes_human_pose(tmp_path):
    """extras["p_h"] is p_h one step ahead of the frame the step started from, also for the envs the step ended and
    restarted on another clip (their next observation already shows the new episode)."""
    cfg = make_config("crossloco", env__num_envs=8, env__episode_length_s=0.1, **SMALL)  # 5-step episodes
    task = Runner(cfg, tmp_path, log=lambda s: None).task
    resets = 0
    for _ in range(12):
        expected = task.motion.reference(1)[1].clone()
        _, _, dones, extras = task.step(torch.zeros(8, 12))
        resets += int(dones.sum())
        assert torch.equal(extras["p_h"], expected)
    assert resets > 0
