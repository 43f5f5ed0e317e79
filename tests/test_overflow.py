"""Solver overflow and non-finite worlds on the CPU: the buffers sized from the robot's worst case, the worlds that
overflow a small budget detected and reset with the others untouched, and their steps kept out of PPO and the mappers."""

import math

import numpy as np
import torch
import warp as wp

from crossloco.config import EnvConfig, override
from crossloco.kernels import terminations as term_k
from crossloco.learn.runner import Runner, make_config
from crossloco.learn.storage import stand_ins
from crossloco.sim.env import QuadrupedEnv

SMALL = dict(network__actor_hidden=(64, 64), network__critic_hidden=(64, 64), network__mapper_hidden=(64, 64))
SIDE = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # rolled 90 degrees about x (xyzw)
LOST_BITS = int(term_k.TERM_OVERFLOW) | int(term_k.TERM_NONFINITE)


def _lay_on_side(env, worlds, height=0.155):
    """Put ``worlds`` on their side at rest in the standing pose, its lowest shape 1 cm into the ground (that needs
    64 constraint rows: 16 contacts)."""
    q = wp.to_torch(env.state_0.joint_q).view(env.num_envs, -1)
    qd = wp.to_torch(env.state_0.joint_qd).view(env.num_envs, -1)
    q[worlds, 2] = height
    q[worlds, 3:7] = torch.tensor(SIDE)
    qd[worlds] = 0.0


def test_the_worst_case_budget_holds_the_robot_sunk_under_the_ground():
    """The default sizes are the robot's worst case, and MuJoCo Warp itself needs exactly that many contacts and
    contact rows for the Aliengo with every collision shape under the ground (every box corner, cylinder rim point
    and foot sphere), with no overflow; a standing world needs a fraction of it."""
    env = QuadrupedEnv(cfg=EnvConfig(num_envs=2))
    assert (env.nconmax, env.njmax) == (92, 380)  # 4 x (box 8 + box 8 + cylinder 4 + sphere 1) + trunk box 8; 4 rows each + 12 limits
    assert (env.solver.mjw_data.naconmax, env.solver.mjw_data.njmax) == (2 * 92, 380)
    q = wp.to_torch(env.state_0.joint_q).view(2, -1)
    q[0, 2] = -1.0  # world 0 a metre under the ground; world 1 stands
    obs = env.solver.observables({env.solver.ObservableKind.OVERFLOW})
    env.solver.step(env.state_0, env.state_1, env.control, None, env.cfg.sim_dt, observables=obs)
    d = env.solver.mjw_data
    nacon = int(d.nacon.numpy()[0])
    world, dist = d.contact.worldid.numpy()[:nacon], d.contact.dist.numpy()[:nacon]
    contact_rows = d.nefc.numpy() - d.nl.numpy() - d.ne.numpy() - d.nf.numpy()
    assert (world == 0).sum() == (dist[world == 0] < 0).sum() == 92
    assert contact_rows[0] == 4 * 92 == env.njmax - 12  # pyramidal cone, condim 3; 12 limited joints
    assert contact_rows[1] <= 16 and (world == 1).sum() < 92
    assert not obs.overflow.numpy().any()


def test_overflowing_worlds_are_reset_and_the_others_are_bit_identical():
    """A budget of 32 rows holds a standing Aliengo (4 feet, 16 rows) but not one on its side (64 rows): those worlds
    are flagged TERM_OVERFLOW and lost, counted and put back at their spawn state, while every other world steps
    bit for bit as with the default budget. Episodes end by nothing else here (no watched bodies, no height limit)."""
    n, lying, others = 6, [1, 4], [0, 2, 3, 5]
    cfg = override(EnvConfig(num_envs=n), termination_bodies=(), min_base_height=0.0)
    small, full = QuadrupedEnv(cfg=override(cfg, solver__njmax=32)), QuadrupedEnv(cfg=cfg)
    spawn = small.obs["s_r"].clone()
    for env in (small, full):
        _lay_on_side(env, lying)
    gen = torch.Generator().manual_seed(0)
    for t in range(12):
        a = 0.3 * torch.randn(n, 12, generator=gen)
        out = {k: env.step(a) for k, env in (("small", small), ("full", full))}
        s, f = out["small"], out["full"]
        bits = s.info["term_bits"]
        if t == 0:
            assert ((bits[lying] & int(term_k.TERM_OVERFLOW)) != 0).all() and s.info["lost"][lying].all()
            assert torch.equal(s.obs["s_r"][lying], spawn[lying])  # reset before anyone reads the step's state
            assert small.counts()["overflow"] == small.counts()["resets"] == 2
        assert not s.info["lost"][others].any() and bits[others].eq(0).all()
        assert not f.dones.any() and small.counts()["overflow"] == 2 and full.counts()["overflow"] == 0
        for key in ("s_r", "root"):
            assert torch.equal(s.obs[key][others], f.obs[key][others]), (t, key)
            assert torch.isfinite(s.obs[key]).all()
        assert torch.equal(s.rewards["total"][others], f.rewards["total"][others]), t
    assert f.obs["p_r"][lying, 0].max() < 0.25  # the full budget's worlds still lie there, simulated


def test_stand_ins_replace_every_dropped_sample_by_a_kept_one():
    kept = torch.tensor([True, False, True, True, False, False, True])
    idx = stand_ins(kept)
    assert idx[kept].tolist() == [0, 2, 3, 6] and kept[idx].all()
    assert idx[~kept].tolist() == [2, 0, 2]  # the (k mod 4)-th kept sample for k = 1, 4, 5: 1, 0, 1
    assert torch.equal(stand_ins(torch.zeros(3, dtype=torch.bool)), torch.arange(3))


def test_lost_steps_never_reach_ppo_or_the_mappers(tmp_path):
    """In a rollout where two worlds land on their side under a 32-row budget (overflow) and one goes NaN, the lost
    steps the runner drops are exactly those whose termination bits say overflow or non-finite (read from the task's
    own output as it ran); their transitions get advantage 0 and no mini-batch, their pairs are replaced by kept
    ones, nothing non-finite reaches the storage, the mappers or the metrics, and training goes on."""
    cfg = make_config("crossloco", env__num_envs=8, env__solver__njmax=32, **SMALL)
    runner = Runner(cfg, tmp_path, log=lambda s: None)
    task, step, seen = runner.task, runner.task.step, []

    def step_with_failures(actions):
        t = len(seen)
        if t == 5:
            _lay_on_side(task.env, [2, 6])
        if t == 11:
            wp.to_torch(task.env.state_0.joint_qd).view(8, -1)[3, 8] = float("nan")
        out = step(actions)
        seen.append(((out[3]["term_bits"] & LOST_BITS) != 0).clone())
        return out

    task.step = step_with_failures
    obs, sums, ep = runner.rollout(task.observations())
    expected = torch.stack(seen)
    assert expected[5, [2, 6]].all() and expected[11, 3] and 3 <= int(expected.sum()) < 8 * 24 // 4
    st = runner.ppo.storage
    assert torch.equal(st.lost, expected) and int(ep["lost"]) == int(expected.sum())
    kept = ~expected.flatten()
    for pairs in (runner.pairs_h, runner.pairs_r):
        flat = pairs.flatten(0, 1)
        assert torch.isfinite(flat).all()
        assert all((flat[kept] == flat[i]).all(dim=1).any() for i in torch.nonzero(~kept).flatten())  # a kept pair
    runner.score_rollout(sums)
    runner.ppo.compute_returns(task.critic_observations(obs))
    for name in ("obs", "actions", "rewards", "values", "returns", "advantages", "mu", "sigma"):
        assert torch.isfinite(getattr(st, name)).all(), name
    assert torch.equal(st.advantages[expected], torch.zeros_like(st.advantages[expected]))
    assert torch.equal(st.returns[expected], st.values[expected])
    drawn = torch.cat(list(st.mini_batch_indices(cfg.ppo.num_mini_batches, cfg.ppo.num_learning_epochs)))
    assert kept[drawn].all() and len(drawn) == cfg.ppo.num_learning_epochs * (8 * 24 // cfg.ppo.num_mini_batches) \
        * cfg.ppo.num_mini_batches
    runner.ppo.update()
    runner._start_mapper_update()
    assert runner._finite(runner.mappers) and runner._finite(runner.policy)
    assert all(torch.isfinite(v).all() for v in sums.buffer)
    row = runner.learn(2, save_interval=10)  # two more iterations: training goes on
    assert row["iteration"] == 2 and math.isfinite(row["loss_r2h"]) and math.isfinite(row["value_loss"])


def test_a_run_with_lost_steps_says_so_at_the_end(tmp_path):
    """The console line counts the iteration's resets, overflows and non-finite states; metrics.csv has them, and a
    run that had any ends with one line that says so."""
    import csv

    cfg = make_config("crossloco", env__num_envs=4, **SMALL)
    lines = []
    runner = Runner(cfg, tmp_path, log=lines.append)
    task, step, calls = runner.task, runner.task.step, [0]

    def step_with_nan(actions):
        calls[0] += 1
        if calls[0] == 30:  # the second iteration's 6th step
            wp.to_torch(task.env.state_0.joint_q).view(4, -1)[1, 9] = float("inf")
        return step(actions)

    task.step = step_with_nan
    runner.learn(2, save_interval=10)
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["resets_nonfinite"], r["resets_overflow"], r["lost_steps"]) for r in rows] == [("0", "0", "0"), ("1", "0", "1")]
    assert "overflow 0, non-finite 0)" in lines[0] and "overflow 0, non-finite 1)" in lines[1]
    assert lines[-1].startswith("physics failures: 0 world resets after a solver overflow, 1 after a non-finite state")
    quiet = []
    Runner(cfg, tmp_path / "clean", log=quiet.append).learn(1, save_interval=10)
    assert not any(line.startswith("physics failures") for line in quiet)
    assert np.isfinite([float(rows[1][k]) for k in ("reward", "r_cpd", "r_root", "loss_r2h")]).all()
