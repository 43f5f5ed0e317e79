# SPDX-License-Identifier: BSD-3-Clause
"""CUDA-graph replay of the PPO and mapper mini-batch steps (crossloco/learn/cuda_graph.py).

The reference is the eager step: from the same weights, data and mini-batch order, the replayed updates must
give the same statistics and the same weights. The CUDA cases run where a GPU is (docs/gpu.md,
"What to expect per card"); here only the rule for when graphs are used is checked.
"""

import copy

import numpy as np
import pytest
import torch

from crossloco.config import MapperConfig, NetworkConfig, PPOConfig
from crossloco.learn.cuda_graph import GraphCaptureError, GraphedStep, graphs_usable
from crossloco.learn.optimizer import adam, load_adam_state
from crossloco.learn.mappers import Mappers, MapperTrainer
from crossloco.learn.networks import ActorCritic
from crossloco.learn.ppo import PPO
from crossloco.sim import reward_terms

from .test_mappers import poses
from .test_ppo import fill

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (docs/gpu.md)")
SMALL = NetworkConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), mapper_hidden=(64, 64))


def test_graphs_only_where_asked_on_one_cuda_device():
    assert not graphs_usable(True, "cpu")
    assert not graphs_usable(False, "cuda:0")
    assert graphs_usable(True, "cuda:0")  # one process: no process group
    calls = []

    def fn(x):
        calls.append(x)
        return x * 2

    step = GraphedStep(fn, enabled=False)
    x = torch.arange(3.0)
    torch.testing.assert_close(step(x), x * 2)
    assert len(calls) == 1 and calls[0] is x and not step.captured


def test_adam_state_of_older_checkpoints_loads_and_continues_like_torchs_adam():
    """Checkpoints before the CUDA graphs saved a foreach, non-capturable Adam (step counters on the host). Loaded
    into :func:`adam`, it takes the same next steps as that Adam continuing (torch's own, the reference)."""
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ELU(), torch.nn.Linear(8, 2))
    x, y = torch.randn(32, 4), torch.randn(32, 2)

    def step(model, opt):
        opt.zero_grad()
        torch.nn.functional.mse_loss(model(x), y).backward()
        opt.step()

    old = torch.optim.Adam(net.parameters(), lr=1e-2, foreach=True)
    for _ in range(3):
        step(net, old)
    twin = copy.deepcopy(net)
    new = adam(twin.parameters(), 1e-2)
    load_adam_state(new, copy.deepcopy(old.state_dict()))
    assert all(g["fused"] and g["capturable"] and not g["foreach"] for g in new.param_groups)
    assert all(s["step"].dtype == torch.float32 and float(s["step"]) == 3.0 for s in new.state.values())
    for _ in range(4):
        step(net, old)
        step(twin, new)
    for p_old, p_new in zip(net.parameters(), twin.parameters()):
        torch.testing.assert_close(p_new, p_old, rtol=1e-5, atol=1e-7)


def make_ppo(graph: bool, seed=0):
    torch.manual_seed(seed)
    cfg = PPOConfig(num_steps_per_env=8, num_mini_batches=4, num_learning_epochs=3, amp="none", use_cuda_graph=graph)
    return PPO(ActorCritic(10, 10, 3, SMALL), cfg, num_envs=64, obs_dim=10, critic_obs_dim=10, action_dim=3, device="cuda:0")


@cuda
def test_ppo_update_replayed_matches_eager():
    eager, graphed = make_ppo(False), make_ppo(True)
    graphed.load_state_dict(copy.deepcopy(eager.state_dict()))  # the same weights and Adam state
    # 12 steps per update: warm-up, capture and replays in the first; replays only in the second; a checkpoint
    # load before the third replaces Adam's state, so the graph is dropped and captured again
    for update in range(3):
        if update == 2:
            graphed.load_state_dict(copy.deepcopy(eager.state_dict()))
            assert not graphed._step.captured
        for ppo in (eager, graphed):
            fill(ppo.storage, np.random.default_rng(update))
            ppo.storage.compute_returns(torch.zeros(64, 1, device="cuda:0"), 0.99, 0.95)
        torch.manual_seed(100 + update)
        stats_e = eager.update()
        torch.manual_seed(100 + update)
        stats_g = graphed.update()
        assert graphed._step.captured and not eager._step.enabled
        for k in stats_e:
            assert stats_g[k] == pytest.approx(stats_e[k], rel=1e-4, abs=1e-6), k
        for (name, p_e), p_g in zip(eager.actor_critic.named_parameters(), graphed.actor_critic.parameters()):
            torch.testing.assert_close(p_g, p_e, rtol=1e-4, atol=1e-6, msg=name)


@cuda
def test_mapper_update_replayed_matches_eager():
    def make(graph):
        torch.manual_seed(0)
        return MapperTrainer(Mappers(SMALL).to("cuda:0"), MapperConfig(num_epochs=3, amp="none", use_cuda_graph=graph))

    eager, graphed = make(False), make(True)
    rng = np.random.default_rng(0)
    for update in range(3):
        p_h, p_r = (x.cuda() for x in poses(rng, 512))
        torch.manual_seed(update)
        loss_e = eager.update(p_h, p_r)
        torch.manual_seed(update)
        loss_g = graphed.update(p_h, p_r)
        assert graphed._step.captured
        for k in loss_e:
            assert loss_g[k] == pytest.approx(loss_e[k], rel=1e-4), k
    for p_e, p_g in zip(eager.mappers.parameters(), graphed.mappers.parameters()):
        torch.testing.assert_close(p_g, p_e, rtol=1e-4, atol=1e-6)


def _rollout_runner(tmp_path, name, graph, preset="crossloco", **extra):
    from crossloco.learn.runner import Runner, make_config

    cfg = make_config(preset, seed=3, env__num_envs=64, env__device="cuda:0", ppo__rollout_cuda_graph=graph,
                      network__actor_hidden=(64, 64), network__critic_hidden=(64, 64), network__mapper_hidden=(64, 64),
                      **extra)
    return Runner(cfg, tmp_path / name, log=lambda s: None)


@cuda
@pytest.mark.parametrize("preset,extra", [("crossloco", {}), ("deepmimic", {}), ("crossloco-dr", {}),
                                          ("crossloco-dr", {"env__s_r_history": 3})])
def test_the_graphed_rollout_draws_the_eager_rollouts_numbers_and_stores_the_same_steps(tmp_path, preset, extra):
    """One seed, three iterations, the rollout eager in one runner and a CUDA graph in the other (eager in the
    first iteration, captured in the second, replayed in the third). The reference is the eager runner: the action
    noise eps = (a - mu) / sigma and the motion library's generator come from the random streams alone, so they
    must agree to rounding; the stored observations and rewards follow the physics, which a second eager runner of
    the same seed shows the run-to-run spread of. Rounding grows chaotically, so now and then one env's episode
    ends a step earlier in one runner than in another (seen on the H200, the graphed env's state as far from the
    eager one's before it as the twin's): each env is compared up to its first end that the runners do not share,
    and the graphed rollout may flip no more ends than the twins do (3 times theirs, or 10% of the envs)."""
    eager, twin, graphed = (_rollout_runner(tmp_path, n, g, preset, **extra)
                            for n, g in (("e", False), ("t", False), ("g", True)))
    assert graphed._rollout_graph.enabled and not eager._rollout_graph.enabled
    obs = {r: r.task.observations() for r in (eager, twin, graphed)}
    # torch's generators are global: each runner draws from its own copy of the seeded state, as if it ran alone
    rng = {r: (torch.get_rng_state(), torch.cuda.get_rng_state()) for r in (eager, twin, graphed)}
    diverged = torch.zeros(eager.task.num_envs, dtype=torch.bool, device=eager.device)  # ends disagreed: not compared
    flipped = {r: torch.zeros_like(diverged) for r in (twin, graphed)}
    for it in range(3):
        rows = {}
        for r in (eager, twin, graphed):
            torch.set_rng_state(rng[r][0])
            torch.cuda.set_rng_state(rng[r][1])
            rows[r], obs[r] = r.run_iteration(obs[r])
            rng[r] = (torch.get_rng_state(), torch.cuda.get_rng_state())
            # alone on the card too: a runner's mapper update goes on after run_iteration returns (on its own
            # stream), while the next runner steps, whose graphs may have been captured on the same pooled stream
            r._join_mapper_update()
            torch.cuda.synchronize()
        st = {r: r.ppo.storage for r in (eager, twin, graphed)}
        noise = {r: (st[r].actions - st[r].mu) / st[r].sigma for r in st}
        torch.testing.assert_close(noise[graphed], noise[eager], rtol=0, atol=1e-4, msg=f"iteration {it + 1}: noise")
        assert torch.equal(graphed.task.motion.generator.get_state(), eager.task.motion.generator.get_state())
        # the physics after a flipped episode end plays another episode: compare the states and rewards only up to
        # each env's first end that the twin or the graphed rollout does not share with the eager one
        ends = {r: st[r].dones.view(st[r].dones.shape[:2]) > 0 for r in st}
        message = (f"{_first_flip(st, ends, eager, twin, graphed)}; resets by reason (eager / twin / graphed): "
                   f"{_resets(rows, eager, twin, graphed)}")
        same = _until_ends_disagree(ends[eager], (ends[twin], ends[graphed]), diverged)
        for r in (twin, graphed):
            flipped[r] |= (ends[r] != ends[eager]).any(dim=0)
        # chaos flips the twins' ends as often as the graphed rollout's; a graph that reads a stale buffer flips many
        n_g, n_t = int(flipped[graphed].sum()), int(flipped[twin].sum())
        assert n_g <= max(3 * n_t, len(diverged) // 10), \
            f"iteration {it + 1}: episode ends differ in {n_g} envs (eager twins: {n_t}); {message}"
        assert same.any(), f"iteration {it + 1}: no env left to compare; {message}"
        spread = float((st[twin].obs - st[eager].obs).abs().amax(dim=-1)[same].max())
        diff = float((st[graphed].obs - st[eager].obs).abs().amax(dim=-1)[same].max())
        assert diff <= max(10 * spread, 1e-3), \
            f"iteration {it + 1}: obs differ by {diff} (eager twins: {spread}) before the ends differ; {message}"
        # the stored (scaled) rewards follow the physics too: within the twins' spread over the same steps
        reward = {r: st[r].rewards.view(same.shape) for r in st}
        gap = (reward[graphed] - reward[eager]).abs() * same
        r_diff, r_spread = float(gap.sum()), float(((reward[twin] - reward[eager]).abs() * same).sum())
        scale = float((reward[eager].abs() * same).sum())
        terms = {k: (abs(rows[graphed][k] - rows[eager][k]), abs(rows[twin][k] - rows[eager][k])) for k in reward_terms.NAMES}
        worst = max(terms, key=lambda k: terms[k][0] - 10 * terms[k][1])  # where the difference is, should it fail
        t, n = divmod(int(gap.argmax()), gap.shape[1])
        assert r_diff <= max(10 * r_spread, 1e-3 * scale, 1e-4), \
            (f"iteration {it + 1}: stored rewards differ by {r_diff} in all (eager twins: {r_spread}, of {scale}) over "
             f"the {int(same.sum())} of {same.numel()} steps before the ends differ; the iteration's sums most in {worst}: "
             f"{terms[worst][0]} (twins: {terms[worst][1]}); the largest difference {float(gap[t, n]):.4g} at step {t}, "
             f"env {n}; {message}")
    assert graphed._rollout_graph.captured
    graphed.rollout(obs[graphed])  # a replay runs no Python: the rollout itself says the storage is full
    assert graphed.ppo.storage.step == graphed.cfg.ppo.num_steps_per_env


def _until_ends_disagree(ends: torch.Tensor, others, diverged: torch.Tensor) -> torch.Tensor:
    """(T, N) bool: the steps of each env before the first one where an episode end of ``others`` ((T, N) bool
    each) differs from ``ends``' (that step left out: its reward holds the termination), in envs that agreed
    in every earlier iteration. ``diverged`` (N,) bool marks those that did not; updated in place."""
    flip = diverged[None].expand_as(ends).clone()
    for other in others:
        flip |= other != ends
    diverged |= flip.any(dim=0)
    return flip.cumsum(dim=0) == 0


def test_the_rollout_check_compares_each_env_up_to_its_first_disagreeing_end():
    ends = torch.zeros(4, 3, dtype=torch.bool)
    ends[1, 0] = True  # env 0 ends at step 1 in every runner: nothing disagrees
    graphed = ends.clone()
    graphed[2, 1] = True  # env 1: the graphed rollout ends at step 2, the eager one does not
    diverged = torch.tensor([False, False, True])  # env 2 disagreed in an earlier iteration
    same = _until_ends_disagree(ends, (ends.clone(), graphed), diverged)
    expect = torch.tensor([[1, 1, 0], [1, 1, 0], [1, 0, 0], [1, 0, 0]], dtype=torch.bool)
    assert torch.equal(same, expect)
    assert diverged.tolist() == [False, True, True]
    twin = ends.clone()
    twin[0, 0] = True  # a flip at the first step leaves nothing of the env to compare
    assert not _until_ends_disagree(ends, (twin,), torch.zeros(3, dtype=torch.bool))[:, 0].any()


def _first_flip(st, ends, eager, twin, graphed) -> str:
    """Where the graphed and the eager rollout first disagree on an episode's end, and how far apart the env's
    state was on the steps before (its stored observations, against the eager twins' for the same env): chaos after
    a rounding difference shows a state difference that grows up to the flip, as large as the twins' can be; a buffer
    read out of order in the graph shows identical states and an end all the same. ``ends``: each runner's (T, N)
    episode ends."""
    flips = (ends[graphed] != ends[eager]).nonzero()  # (k, 2), in step order
    if flips.numel() == 0:
        return "the episode ends agree at every step"
    t, n = flips[0].tolist()

    def gap(runner):  # the env's largest observation difference from the eager runner's, steps 0..t
        return [round(v, 6) for v in (st[runner].obs[: t + 1, n] - st[eager].obs[: t + 1, n]).abs().amax(dim=-1).tolist()]

    return (f"the first disagreeing end: step {t}, env {n} (graphed ended: {bool(ends[graphed][t, n])}), "
            f"{len(flips)} cells in all; that env's largest observation difference over steps 0..{t}: "
            f"{gap(graphed)} (eager twins: {gap(twin)})")


def _resets(rows, *runners) -> dict:
    """The iteration's resets by termination reason per runner (metrics.csv's ``resets_*``): which rule ended the
    episodes that one path ended and the other did not (time-outs are not among them: a flip that no count shows
    is a time-out)."""
    keys = sorted(k for k in rows[runners[0]] if k.startswith("resets_"))
    return {k.removeprefix("resets_"): tuple(rows[r][k] for r in runners) for k in keys}


@cuda
def test_a_step_that_cannot_be_captured_raises_naming_the_setting():
    # last in the file: a failed capture leaves torch's CUDA generator unusable for the rest of the process
    w = torch.zeros(3, device="cuda:0")

    def fn(x):
        w.add_(x)
        return w * float(w.sum())  # a host sync: not allowed while capturing

    step = GraphedStep(fn, enabled=True, warmup=1, name="toy step", config_key="ppo.use_cuda_graph")
    step(torch.ones(3, device="cuda:0"))  # warm-up: eager
    with pytest.raises(GraphCaptureError, match="toy step.*--set ppo.use_cuda_graph=false"):
        step(torch.ones(3, device="cuda:0"))
    assert not step.captured
