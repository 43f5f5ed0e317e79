"""Data-parallel training on the CPU (gloo): 2 processes x N/2 envs update exactly like 1 process x N envs."""

import socket
import time

import pytest
import torch
import torch.multiprocessing as mp

from crossloco.config import MapperConfig, NetworkConfig, PPOConfig
from crossloco.core import distributed as D
from crossloco.learn.cuda_graph import graphs_usable
from crossloco.learn.mappers import MapperTrainer, Mappers
from crossloco.learn.networks import ActorCritic
from crossloco.learn.ppo import PPO

NET = NetworkConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), mapper_hidden=(32, 32))
N, T, OBS, ACT = 8, 6, 5, 3


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _data():
    g = torch.Generator().manual_seed(1)
    r = lambda *shape: torch.randn(*shape, generator=g)  # noqa: E731
    return {"obs": 3 * r(T, N, OBS) + 1, "actions": r(T, N, ACT), "rewards": r(T, N), "dones": (r(T, N) > 1.2).float(),
            "last": r(N, OBS), "p_h": r(T * N, 23), "p_r": r(T * N, 17)}


def one_update(rank: int, world: int) -> dict:
    """Each rank takes its shard of one fixed rollout (envs rank*N/world ...) and runs one PPO and one mapper
    update: normalisers fed step by step, GAE, 2 epochs of full-batch PPO steps, 2 mapper epochs."""
    torch.manual_seed(0)  # identical initial networks on every rank
    ac = ActorCritic(OBS, OBS, ACT, NET)
    mappers = Mappers(NET)
    n = N // world
    shard = slice(rank * n, (rank + 1) * n)
    d = _data()
    ppo = PPO(ac, PPOConfig(num_steps_per_env=T, num_learning_epochs=2, num_mini_batches=1), n, OBS, OBS, ACT)
    with torch.no_grad():
        for t in range(T):
            obs_n = ac.normalize_obs(d["obs"][t, shard], update=True)
            critic_n = ac.normalize_critic_obs(d["obs"][t, shard], update=True)
            ac.update_distribution(obs_n, normalized=True)
            a = d["actions"][t, shard]
            ppo.storage.add(obs_n, critic_n, a, d["rewards"][t, shard], d["dones"][t, shard],
                            ac.evaluate(critic_n, normalized=True), ac.get_actions_log_prob(a), ac.action_mean, ac.action_std)
        ppo.compute_returns(d["last"][shard])
    losses = ppo.update()
    pairs = torch.arange(T * N).view(T, N)[:, shard].reshape(-1)
    trainer = MapperTrainer(mappers, MapperConfig(num_epochs=2, num_mini_batches=1))
    mloss = trainer.update(d["p_h"][pairs], d["p_r"][pairs])
    return {"policy": {k: v.clone() for k, v in ac.state_dict().items()}, "mappers": {k: v.clone() for k, v in mappers.state_dict().items()},
            "lr": ppo.learning_rate, "losses": losses, "mapper_losses": mloss,
            "graphs_on_cuda": graphs_usable(True, "cuda:0")}  # the rule only: no GPU needed


def _worker(rank, world, port, path):
    D.setup(rank, world, "gloo", port)
    try:
        torch.save(one_update(rank, world), f"{path}.{rank}")
    finally:
        D.teardown()


def test_two_processes_match_one(tmp_path):
    single = one_update(0, 1)
    port = _free_port()
    mp.spawn(_worker, args=(2, port, str(tmp_path / "res")), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"res.{r}") for r in range(2)]
    assert single["graphs_on_cuda"] and not any(res["graphs_on_cuda"] for res in ranks)  # ranks keep all-reduces eager
    for res in ranks:
        assert res["lr"] == pytest.approx(single["lr"])
        for part in ("policy", "mappers"):
            for k, v in single[part].items():
                torch.testing.assert_close(res[part][k].float(), v.float(), rtol=1e-5, atol=1e-6, msg=f"{part}.{k}")
    # and the update really changed the weights (a test that compares two untouched copies proves nothing)
    torch.manual_seed(0)
    fresh = ActorCritic(OBS, OBS, ACT, NET).state_dict()
    assert (single["policy"]["actor.0.weight"] - fresh["actor.0.weight"]).abs().max() > 1e-4
    assert single["policy"]["obs_normalizer.count"] == T * N  # the normaliser saw every rank's samples
    assert ranks[0]["policy"]["obs_normalizer.count"] == T * N


def test_single_process_helpers_are_identity():
    x = torch.randn(100)
    m, s = D.global_mean_std(x)
    assert torch.allclose(m, x.mean()) and torch.allclose(s, x.std())
    assert D.world_size() == 1 and D.rank() == 0 and not D.active()


def test_cli_two_process_run_resumes_with_any_process_count(tmp_path):
    from click.testing import CliRunner

    from crossloco.cli.main import cli
    from crossloco.learn.checkpoint import load

    out = tmp_path / "run"
    small = ["--set", "network.actor_hidden=[32,32]", "--set", "network.critic_hidden=[32,32]", "--set", "network.mapper_hidden=[32,32]"]
    r = CliRunner().invoke(cli, ["train", "--gpus", "2", "--num-envs", "4", "--iterations", "1", "--out", str(out), *small])
    assert r.exit_code == 0, r.output
    assert (out / "checkpoints" / "env_rank1.pt").is_file()
    state = load(out)
    assert state["world_size"] == 2 and state["env_steps"] == 4 * 24  # both processes' envs counted
    r = CliRunner().invoke(cli, ["train", "--resume", "--iterations", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert load(out)["iteration"] == 2
    # a new two-process run from that one's weights, keeping the newest checkpoint only
    new = tmp_path / "new"
    r = CliRunner().invoke(cli, ["train", "--gpus", "2", "--num-envs", "4", "--iterations", "2", "--save-interval", "1",
                                 "--keep-last", "1", "--init-from", str(out), "--out", str(new), *small])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (new / "checkpoints").iterdir()) == ["ckpt_000002.pt", "env_rank1.pt", "last.pt"]
    assert load(new)["iteration"] == 2 and load(new)["init_from"] == str(out)
    r = CliRunner().invoke(cli, ["train", "--gpus", "3", "--num-envs", "4", "--out", str(tmp_path / "x")])
    assert r.exit_code != 0 and "split evenly" in r.output


def _any_worker(rank, world, port, path):
    D.setup(rank, world, "gloo", port)
    try:
        torch.save([D.any_rank(rank == 1, "cpu"), D.any_rank(False, "cpu"), D.any_rank(True, "cpu")], f"{path}.{rank}")
    finally:
        D.teardown()


def test_any_rank_gives_every_rank_the_same_answer(tmp_path):
    mp.spawn(_any_worker, args=(2, _free_port(), str(tmp_path / "any")), nprocs=2, join=True)
    assert [torch.load(tmp_path / f"any.{r}") for r in range(2)] == [[True, False, True]] * 2
    assert D.any_rank(True, "cpu") and not D.any_rank(False, "cpu")  # one process: the flag itself


def _deadline_worker(rank, world, port, out):
    from crossloco.learn.runner import Runner, make_config

    D.setup(rank, world, "gloo", port)
    try:
        cfg = make_config("crossloco", env__num_envs=2, env__device="cpu", num_iterations=4, network=NET,
                          ppo__num_steps_per_env=4)
        runner = Runner(cfg, out, log=lambda s: None)
        # rank 1 is out of time after its first iteration, rank 0 has minutes left: both must stop there
        runner.learn(4, 10, 1e-3 if rank == 1 else 600.0, lock=False)
        torch.save(runner.iteration, f"{out}/iteration.{rank}")
    finally:
        D.teardown()


def test_ranks_stop_at_the_same_iteration_when_one_runs_out_of_time(tmp_path):
    """A time limit that one rank passes before the others ends the run on every rank at that iteration (a rank that
    went on would wait for the others at its next all-reduce for ever)."""
    ctx = mp.spawn(_deadline_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=False)
    deadline = time.monotonic() + 240
    while not ctx.join(timeout=5):
        if time.monotonic() > deadline:
            for p in ctx.processes:
                p.kill()
            pytest.fail("the ranks did not stop together: one waited for the other")
    assert [torch.load(tmp_path / f"iteration.{r}") for r in range(2)] == [1, 1]
