"""benchmarks/bench_update.py on the CPU: it runs from a fresh config and from a checkpoint of another input size
(the paper's 235), and prints its table and the profile (its columns, not its speed)."""

import torch

from benchmarks import bench_update
from crossloco.learn.runner import Runner, make_config


def test_runs_from_a_checkpoint_of_its_own_config_and_profiles(tmp_path, capsys):
    small = dict(network__actor_hidden=(32, 32), network__critic_hidden=(32, 32), network__mapper_hidden=(32, 32))
    run = Runner(make_config("crossloco-paper", env__num_envs=2, **small), tmp_path / "run", log=lambda s: None)
    run.learn(1)
    assert run.policy.actor[0].in_features == 235  # not the default's 238: the checkpoint's config must be used
    bench_update.main(["--device", "cpu", "--num-envs", "3", "--repeats", "1", "--profile", "--breakdown",
                       "--checkpoint", str(tmp_path / "run" / "checkpoints" / "last.pt"), "--out", str(tmp_path / "b")])
    out = capsys.readouterr().out
    assert "3 envs x 24 steps = 72 samples" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.split()[:1] in (["fp32"], ["tf32"], ["bf16"])}
    assert set(rows) == {"fp32", "tf32", "bf16"}
    assert all(float(r[1]) > 0 and float(r[2]) > 0 for r in rows.values())  # PPO ms, mapper ms
    assert "ops with the most self_cpu_time_total" in out and "aten::addmm" in out
    assert torch.isfinite(torch.tensor([float(v) for v in rows["bf16"][4:]])).all()
    # the breakdown: every part of the update, each run once per mini-batch step (or once per update)
    steps = run.cfg.ppo.num_learning_epochs * run.cfg.ppo.num_mini_batches
    parts = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("ppo.")}
    assert list(parts) == list(bench_update.PPO_PARTS)
    assert [int(parts[p][1]) for p in bench_update.PPO_PARTS] == [steps] * 4 + [1, 1]
    assert all(float(parts[p][2]) > 0 for p in ("ppo.forward_loss", "ppo.backward", "ppo.clip_adam"))
