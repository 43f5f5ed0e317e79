"""Domain randomisation on Warp's CPU backend: every quantity lands in the solver inside its range, pushes, latency and
noise act as specified, samples are reproducible for a seed and resume from a checkpoint, and off changes nothing."""

import numpy as np
import pytest
import torch
import warp as wp

from crossloco.config import EnvConfig, RandomizationConfig, make_config, override
from crossloco.sim.env import QuadrupedEnv
from crossloco.sim.randomization import NOMINAL, PERTURBATIONS, perturbation_overrides

N = 6
SEED = 7


def dr_cfg(**fields) -> EnvConfig:
    """Randomisation on with the given RandomizationConfig fields (the rest at their defaults)."""
    return override(EnvConfig(), randomization__enabled=True, **{f"randomization__{k}": v for k, v in fields.items()})


def only(**fields) -> EnvConfig:
    """Randomisation on, everything nominal but ``fields``."""
    return dr_cfg(**{**NOMINAL, **fields})


def _actions(steps, n=N, seed=0, scale=4.0):
    g = torch.Generator().manual_seed(seed)
    return [scale * (2 * torch.rand(n, 12, generator=g) - 1) for _ in range(steps)]


def _rollout(env, actions):
    """Bits of what a step gives the learner: s_r, the policy's s_r, rewards, termination bits."""
    out = []
    for a in actions:
        r = env.step(a)
        out.append(torch.cat([r.obs["s_r"], env.policy_s_r, r.final_obs["s_r"], r.rewards["total"][:, None],
                              r.rewards["r_root"][:, None], r.info["term_bits"][:, None].float()], 1).clone())
    return torch.stack(out)


def _bits_equal(a, b):
    return np.array_equal(a.numpy().view(np.uint32), b.numpy().view(np.uint32))


@pytest.fixture(scope="module")
def env():
    """Everything randomised at the default ranges."""
    return QuadrupedEnv(N, "cpu", cfg=dr_cfg(), seed=SEED)


@pytest.fixture(scope="module")
def off_run():
    env = QuadrupedEnv(N, "cpu")
    assert env.randomization is None and env.policy_s_r is env.obs["s_r"]
    return _rollout(env, _actions(40))


def _mj_index(env):
    """joint j -> its MuJoCo actuator and DOF index (MuJoCo's order is Newton's, not the URDF's)."""
    s = env.solver
    act = list(s.mjc_actuator_to_newton_idx.numpy())
    dof = list(s.mjc_dof_to_newton_dof.numpy()[0])
    return [act.index(d) for d in env._joint_dof], [dof.index(d) for d in env._joint_dof]


def _check_published(env):
    """Every env's episode samples, read back from MuJoCo Warp's per-world arrays, equal the sampled values."""
    cfg, S, m = env.cfg.randomization, env.randomization.samples(), env.solver.mjw_model
    act, dof = _mj_index(env)
    friction = m.geom_friction.numpy()[..., 0]  # (worlds, geoms): geom 0 is the ground plane
    np.testing.assert_array_equal(friction[:, 0], 0.0)
    np.testing.assert_array_equal(friction[:, 1:], np.repeat(S["friction"][:, None], friction.shape[1] - 1, 1))
    gain, bias = m.actuator_gainprm.numpy()[:, act], m.actuator_biasprm.numpy()[:, act]
    np.testing.assert_allclose(gain[..., 0], env.kp * S["kp_scale"], rtol=1e-6)
    np.testing.assert_allclose(bias[..., 1], -env.kp * S["kp_scale"], rtol=1e-6)
    np.testing.assert_allclose(bias[..., 2], -env.kd * S["kd_scale"], rtol=1e-6)
    jnt = [d - 5 for d in dof]  # hinge joint k + 1 owns DOF k + 6 (joint 0 is the free joint)
    np.testing.assert_allclose(m.jnt_actfrcrange.numpy()[:, jnt, 1], env.effort_limit * S["effort_scale"], rtol=1e-6)
    np.testing.assert_allclose(m.dof_damping.numpy()[:, dof], S["joint_damping"], rtol=1e-6)
    for name, (lo, hi) in [("friction", cfg.friction), ("kp_scale", cfg.kp_scale), ("kd_scale", cfg.kd_scale),
                           ("effort_scale", cfg.effort_scale), ("joint_damping", cfg.joint_damping)]:
        assert (S[name] >= lo).all() and (S[name] <= hi).all(), name
        assert S[name].std() > 0.02 * (hi - lo), f"{name} does not vary over envs and joints"
    assert set(S["latency"]) <= set(range(5))


def test_episode_samples_are_in_range_and_reach_the_solver(env):
    env.reset()
    _check_published(env)
    before = env.randomization.samples()
    env.reset(torch.tensor([1, 4]))  # new episodes there: fresh samples, published; the others keep theirs
    after = env.randomization.samples()
    _check_published(env)
    for name in ("friction", "kp_scale", "effort_scale"):
        assert not np.any(after[name][[1, 4]] == before[name][[1, 4]]), name
        np.testing.assert_array_equal(after[name][[0, 2, 3, 5]], before[name][[0, 2, 3, 5]])


def test_body_params_are_in_range_and_mujoco_constants_follow(env):
    S, m, nominal = env.randomization.samples(), env.solver.mjw_model, env.scene
    assert (S["mass_delta"] >= -1.0).all() and (S["mass_delta"] <= 3.0).all() and S["mass_delta"].std() > 0.2
    assert (np.abs(S["com_delta"]) <= 0.03).all() and S["com_delta"].std() > 0.005
    assert (S["armature"] >= 0.0).all() and (S["armature"] <= 0.02).all() and S["armature"].std() > 0.002
    np.testing.assert_allclose(m.body_mass.numpy()[:, 1], nominal.trunk_mass + S["mass_delta"], rtol=1e-6)
    np.testing.assert_allclose(m.body_ipos.numpy()[:, 1], nominal.trunk_com + S["com_delta"], atol=1e-6)
    leg_mass = float(m.body_mass.numpy()[0, 2:].sum())
    np.testing.assert_allclose(m.body_subtreemass.numpy()[:, 1], nominal.trunk_mass + S["mass_delta"] + leg_mass,
                               rtol=1e-5)  # recomputed by MuJoCo (set_const_fixed)
    _, dof = _mj_index(env)
    np.testing.assert_allclose(m.dof_armature.numpy()[:, dof], S["armature"], rtol=1e-6)
    invweight = m.body_invweight0.numpy()[:, 1, 0]  # the trunk's: recomputed per env (set_const_0)
    heavier = np.argmax(S["mass_delta"]), np.argmin(S["mass_delta"])
    assert invweight[heavier[0]] < invweight[heavier[1]]


def test_torques_stay_inside_the_sampled_effort_limits(env):
    env.reset()
    tau = wp.to_torch(env.tau)
    limit = torch.from_numpy(env.effort_limit * env.randomization.samples()["effort_scale"])
    peak = torch.zeros_like(tau)
    for a in _actions(8, scale=20.0):
        env.step(a)
        assert (tau.abs() <= limit * (1 + 1e-5)).all()
        peak = torch.maximum(peak, tau.abs() / limit)
    assert (peak > 0.99).any()  # some joints ran at their (scaled) limit


def test_off_and_nominal_are_bit_identical(off_run):
    """Randomisation on with every range at its nominal point runs the same physics, bit for bit, as off: the
    published friction (ground 0, robot 1), gains x 1, latency 0 and no pushes change nothing."""
    nominal = QuadrupedEnv(N, "cpu", cfg=only(), seed=SEED)
    assert _bits_equal(_rollout(nominal, _actions(40)), off_run)


def test_observation_noise_only_touches_the_policy_copy(off_run):
    env = QuadrupedEnv(N, "cpu", cfg=only(noise_level=1.0), seed=SEED)
    run = _rollout(env, _actions(40))
    clean, policy = run[..., :47], run[..., 47:94]
    keep = torch.ones(run.shape[-1], dtype=torch.bool)
    keep[47:94] = False
    assert _bits_equal(run[..., keep], off_run[..., keep])  # s_r, p_r, final obs, rewards, terminations: untouched
    noise = (policy - clean).reshape(-1, 47).numpy()
    assert (noise[:, [0, *range(35, 47)]] == 0).all()  # base height and previous action
    c = RandomizationConfig()
    for cols, scale in [(slice(5, 17), c.noise_dof_pos), (slice(17, 20), c.noise_lin_vel),
                        (slice(20, 23), c.noise_ang_vel), (slice(23, 35), c.noise_dof_vel)]:
        x = noise[:, cols].ravel()
        assert np.abs(x).max() <= scale * (1 + 1e-4)  # uniform in [-scale, scale]: legged_gym's noise
        assert abs(x.mean()) < 0.1 * scale
        assert abs(x.std() / (scale / np.sqrt(3)) - 1) < 0.1
    q = policy[..., 1:5].reshape(-1, 4).numpy()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    assert (q[:, 3] >= 0).all()
    angle = 2 * np.arccos(np.clip(np.abs((q * clean[..., 1:5].reshape(-1, 4).numpy()).sum(1)), 0, 1))
    assert angle.max() <= np.sqrt(3) * c.noise_orientation * 1.01 and angle.mean() > 0.3 * c.noise_orientation


def eager(cfg: EnvConfig) -> EnvConfig:
    """``cfg`` with the step launched from Python every time: a graph replay runs no Python, so no hook in it."""
    return override(cfg, cpu_graph=False, use_cuda_graph=False)


def _record_substeps(env, what):
    """Wrap the solver's step so every physics substep records ``what()`` (a host copy) just before it runs (an
    env built with :func:`eager`)."""
    assert not env.cfg.cpu_graph and not env.cfg.use_cuda_graph, "a replayed graph would skip the recording"
    log, step = [], env.solver.step

    def recording(*args, **kwargs):
        log.append(what().copy())
        return step(*args, **kwargs)

    env.solver.step = recording
    return log


def test_latency_holds_the_previous_targets_for_k_substeps():
    n = 8
    env = QuadrupedEnv(n, "cpu", cfg=eager(only(latency_s=(0.0, 0.02))), seed=SEED)
    k = env.randomization.samples()["latency"]
    assert set(k) <= set(range(5)) and len(set(k)) >= 3  # 0..20 ms in 5 ms substeps
    coords = env._joint_coord
    log = _record_substeps(env, lambda: env.control.joint_target_q.numpy().reshape(n, -1)[:, coords])
    actions = _actions(3, n=n, scale=1.0)
    targets = [env.pd_targets(a).numpy() for a in actions]
    for a in actions:
        env.step(a)
    dec = env.cfg.decimation
    for step in (1, 2):
        for s in range(dec):
            seen = log[step * dec + s]
            for i in range(n):
                want = targets[step - 1] if s < k[i] else targets[step]
                np.testing.assert_allclose(seen[i], want[i], atol=1e-6, err_msg=f"env {i} latency {k[i]} substep {s}")


def test_pushes_kick_the_base_by_the_sampled_velocity():
    n = 6
    env = QuadrupedEnv(n, "cpu", cfg=eager(only(push_velocity=(0.5, 1.0), push_interval_s=(0.1, 0.1))), seed=SEED)
    dr = env.randomization
    qd = lambda: env.state_0.joint_qd.numpy().reshape(n, -1)  # noqa: E731
    log = _record_substeps(env, qd)
    pushed_at = []
    for t, a in enumerate(_actions(12, n=n, scale=0.5)):
        before = qd().copy()
        env.step(a)
        kick = dr.kick.numpy()
        delta = log[t * env.cfg.decimation] - before  # the base velocity the physics starts from, minus the last step's
        np.testing.assert_allclose(delta[:, :2], kick, atol=1e-6)
        np.testing.assert_array_equal(delta[:, 2:], 0.0)
        speed = np.linalg.norm(kick, axis=1)
        if speed.any():
            assert ((speed >= 0.5 - 1e-6) & (speed <= 1.0 + 1e-6)).all()  # every env is due at once: same interval
            pushed_at.append(t)
    assert pushed_at == [5, 10]  # every 0.1 s = 5 policy steps, first one interval after the reset


def test_same_seed_same_samples_other_seed_others():
    a, again, b = (QuadrupedEnv(N, "cpu", cfg=dr_cfg(), seed=s).randomization.samples() for s in (SEED, SEED, SEED + 1))
    for name in ("friction", "kp_scale", "effort_scale", "joint_damping", "latency", "mass_delta", "com_delta",
                 "armature"):
        np.testing.assert_array_equal(a[name], again[name], err_msg=name)
        if name != "latency":  # 5 values: some envs share one by chance
            assert not np.any(a[name] == b[name]), name
    assert not np.array_equal(a["latency"], b["latency"])


def test_a_checkpoint_resumes_bit_exactly():
    """The counters and samples are in state_dict: a fresh env loaded from it steps (resets, pushes, latency, noise
    included) exactly as the original goes on."""
    cfg = dr_cfg(push_interval_s=(0.1, 0.3))
    first = QuadrupedEnv(N, "cpu", cfg=cfg, seed=SEED)
    actions = _actions(50)
    _rollout(first, actions[:25])
    state = first.state_dict()
    assert {"dr_episode", "dr_gains", "dr_push_next", "dr_held_targets"} <= set(state)
    going_on = _rollout(first, actions[25:])
    resumed = QuadrupedEnv(N, "cpu", cfg=cfg, seed=SEED)
    resumed.load_state_dict(state)
    assert _bits_equal(_rollout(resumed, actions[25:]), going_on)
    assert (first.randomization.samples()["latency"] > 0).any() and first.counts()["resets"] > 0


def test_bad_ranges_are_refused():
    with pytest.raises(ValueError, match="randomization.friction"):
        QuadrupedEnv(2, "cpu", cfg=dr_cfg(friction=(1.0, 0.5)))
    with pytest.raises(ValueError, match="randomization.base_mass_kg"):
        QuadrupedEnv(2, "cpu", cfg=dr_cfg(base_mass_kg=(-20.0, 0.0)))
    with pytest.raises(ValueError, match="randomization.noise_level"):
        QuadrupedEnv(2, "cpu", cfg=dr_cfg(noise_level=-1.0))


def test_preset_and_perturbations():
    assert make_config("crossloco-dr").env.randomization.enabled and not make_config("crossloco").env.randomization.enabled
    assert make_config("crossloco-dr").env.randomization == RandomizationConfig(enabled=True)
    assert perturbation_overrides("nominal") == {"env__randomization__enabled": False}
    push = make_config("crossloco", **perturbation_overrides("push-1.0", push_interval_s=2.0)).env.randomization
    assert push.push_velocity == (1.0, 1.0) and push.push_interval_s == (2.0, 2.0) and push.friction == (1.0, 1.0)
    assert push.noise_level == 0.0 and push.latency_s == (0.0, 0.0)
    for name in PERTURBATIONS:
        make_config("crossloco", **perturbation_overrides(name))  # every condition is a valid config
    with pytest.raises(ValueError, match="unknown condition"):
        perturbation_overrides("push-2.0")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (docs/gpu.md)")
def test_the_captured_cuda_graph_randomises_inside_it():
    """On CUDA the step with randomisation is one captured graph: resets inside it draw and publish new samples
    (notify_model_changed recorded in the graph), pushes kick, and eager and graph steps agree at the start."""
    n = 32
    cfg = dr_cfg(push_interval_s=(0.1, 0.2))
    actions = [a.cuda() for a in _actions(60, n=n)]
    runs = {}
    for graph in (False, True):
        env = QuadrupedEnv(n, "cuda:0", cfg=override(cfg, use_cuda_graph=graph), seed=SEED)
        runs[graph] = _rollout(env, actions).cpu()
        assert (env._graph is not None) == graph
        dr = env.randomization
        assert (dr.episode_wp.numpy() > 1).any()  # resets happened in the steps, with fresh samples
        _check_published(env)
    np.testing.assert_allclose(runs[True][:5].numpy(), runs[False][:5].numpy(), atol=1e-4)


def test_the_curriculum_scales_pushes_and_friction_from_the_same_samples():
    """Two envs of one seed, one at half the curriculum: its frictions are halfway from 1 to the other's samples and
    its pushes half as fast, in the same directions (the same random streams); at 0 nothing is pushed or changed."""
    cfg = only(friction=(0.3, 1.25), push_velocity=(0.5, 1.0), push_interval_s=(0.04, 0.04))
    full, half, none = (QuadrupedEnv(N, "cpu", cfg=cfg, seed=SEED) for _ in range(3))
    half.randomization.set_difficulty(0.5)
    none.randomization.set_difficulty(0.0)
    for env in (full, half, none):
        env.reset()  # episodes drawn at the curriculum's share
    f = {id(e): e.randomization.samples()["friction"] for e in (full, half, none)}
    np.testing.assert_allclose(f[id(half)], 1 + 0.5 * (f[id(full)] - 1), rtol=1e-6)
    np.testing.assert_array_equal(f[id(none)], np.ones(N, dtype=np.float32))
    assert np.ptp(f[id(full)]) > 0.1
    zero = torch.zeros(N, 12)
    kicks = {id(e): [] for e in (full, half, none)}
    for _ in range(4):
        for env in (full, half, none):
            env.step(zero)
            kicks[id(env)].append(env.randomization.samples()["kick"])
    k_full, k_half, k_none = (np.stack(kicks[id(e)]) for e in (full, half, none))
    assert np.abs(k_full).max() > 0.4  # pushes every 2 steps at 0.5-1 m/s
    np.testing.assert_allclose(k_half, 0.5 * k_full, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(k_none, 0.0)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        full.randomization.set_difficulty(1.5)


def test_training_sets_the_curriculum_share_from_the_iteration(tmp_path):
    from crossloco.learn.runner import Runner

    cfg = make_config("crossloco", env__num_envs=4, env__randomization__enabled=True,
                      env__randomization__curriculum_iterations=2, network__actor_hidden=(16,),
                      network__critic_hidden=(16,), network__mapper_hidden=(16,))
    runner = Runner(cfg, tmp_path / "run", log=lambda s: None)
    share = lambda: float(wp.to_torch(runner.task.env.randomization.difficulty_wp))  # noqa: E731
    seen, rollout = [], runner.rollout

    def spy(obs):  # the share each iteration's rollout runs with
        seen.append(share())
        return rollout(obs)

    runner.rollout = spy
    runner.learn(4, save_interval=100)
    assert seen == [0.0, 0.5, 1.0, 1.0]
