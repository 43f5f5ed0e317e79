"""Property test of the config rules (issue 58): configs drawn from each field's rule (crossloco/config.py RULES)
are either refused in one line naming a key they set, or accepted; a value just outside a field's range is always
refused; and accepted draws train one iteration on 4 CPU envs with finite parameters."""

import dataclasses
import math
import tempfile
import typing

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crossloco import config as C
from crossloco.config import ConfigError, OneOf, Range, make_config

# where each config class sits in a TrainConfig, as a --set key prefix
PREFIX = {"SolverConfig": "env.solver.", "RewardConfig": "env.reward.", "ImitationConfig": "env.imitation.",
          "RandomizationConfig": "env.randomization.", "EnvConfig": "env.", "MotionConfig": "motion.",
          "NetworkConfig": "network.", "PPOConfig": "ppo.", "MapperConfig": "mapper.", "TrainConfig": ""}
CLASSES = {c.__name__: c for c in (C.SolverConfig, C.RewardConfig, C.ImitationConfig, C.RandomizationConfig,
                                   C.EnvConfig, C.MotionConfig, C.NetworkConfig, C.PPOConfig, C.MapperConfig,
                                   C.TrainConfig)}


def _scalar_kind(tp) -> tuple[type, bool]:
    """(int or float, whether the field is a tuple of them) for a numeric field's annotation."""
    args = [a for a in typing.get_args(tp) if a is not type(None)] if typing.get_origin(tp) is not tuple else [tp]
    tp = args[0] if args else tp
    if typing.get_origin(tp) is tuple:
        return typing.get_args(tp)[0], True
    return tp, False


def _values(rule: Range, kind: type) -> list[tuple[float, bool]]:
    """(value, inside) pairs: the edges, a point inside and the nearest numbers outside each end."""
    out = []
    step = (lambda x, d: x + d) if kind is int else (lambda x, d: x + d * max(abs(x), 1.0) * 1e-6)
    for end, is_open, d in ((rule.lo, rule.open_lo, -1), (rule.hi, rule.open_hi, 1)):
        if end is None:
            continue
        if not is_open:
            out.append((end, True))
        out.append((step(end, d), False) if not is_open else (end, False))
        out.append((step(end, -d), True))  # just inside
    if rule.lo is not None and rule.hi is not None:
        out.append(((rule.lo + rule.hi) / 2 if kind is float else (int(rule.lo) + int(rule.hi)) // 2, True))
    elif rule.lo is not None:
        out.append((rule.lo + 1, True))
    else:
        out.append((0, True))
    return [(kind(v) if kind is int else float(v), inside) for v, inside in out]


def _cases() -> list[tuple[str, object, bool]]:
    """(override keyword, value, expected to pass its field's rule) for every field with a Range or OneOf rule."""
    cases = []
    for owner, rules in C.RULES.items():
        hints = typing.get_type_hints(CLASSES[owner])
        for name, rule in rules.items():
            key = (PREFIX[owner] + name).replace(".", "__")
            if key == "preset":  # make_config's own argument, not an override
                continue
            if isinstance(rule, OneOf):
                cases += [(key, c, True) for c in rule.choices] + [(key, "not-a-member", False)]
            elif isinstance(rule, Range):
                kind, is_tuple = _scalar_kind(hints[name])
                for v, inside in _values(rule, kind):
                    value = ((v, v) if rule.pair else (v,)) if is_tuple else v
                    cases.append((key, value, inside))
                if rule.max_len is not None:  # one number too many
                    v = _values(rule, kind)[0][0]
                    cases.append((key, (v,) * (rule.max_len + 1), False))
    return cases


# The fields whose rule has no upper end, each reviewed: weights, gains, coefficients, randomisation ranges and
# counts a huge value of which is a poor run or a long one, not one that cannot be built. Every other numeric field
# must refuse a huge value (1e300, 10**9): a bound removed from crossloco/config.py fails this test.
UNBOUNDED = {f"env__reward__{n}" for n in ("w_cpd", "w_root", "w_tor", "w_lim", "w_imitation")} | \
    {f"env__imitation__{f.name}" for f in dataclasses.fields(C.ImitationConfig)} | \
    {f"env__randomization__{n}" for n in (
        "friction", "kp_scale", "kd_scale", "effort_scale", "joint_damping", "push_velocity", "push_interval_s",
        "base_mass_kg", "base_com_m", "joint_armature", "noise_level", "noise_lin_vel", "noise_ang_vel",
        "noise_dof_pos", "noise_dof_vel", "noise_orientation", "curriculum_iterations")} | \
    {"env__action_clip", "env__stiffness", "env__damping", "env__max_root_distance", "motion__fast_turn_boost",
     "motion__fast_turn_dps", "ppo__clip_param", "ppo__value_loss_coef", "ppo__entropy_coef", "ppo__desired_kl",
     "ppo__max_grad_norm", "mapper__max_grad_norm", "mapper__cycle_weight", "num_iterations", "save_interval"}
# issue 58's reproductions: accepted before, a traceback or a hang after
HOSTILE = [("network__actor_hidden", (10**9,)), ("ppo__num_steps_per_env", 10**9), ("motion__rate_hz", 1e7),
           ("motion__speed_scales", (1e-9,)), ("env__episode_length_s", 1e300), ("env__sim_dt", 1e-300),
           ("env__num_envs", 10**8), ("env__decimation", 10**8), ("ppo__num_learning_epochs", 10**8),
           ("motion__future_offsets_s", (1e300,)), ("env__spawn_height", 1e308), ("env__action_scale", 1e300)]


def _huge_cases() -> list[tuple[str, object, bool]]:
    out = []
    for key, value, _ in _cases():
        if key in UNBOUNDED or isinstance(value, str):
            continue
        items = value if isinstance(value, tuple) else (value,)
        huge = 10**12 if isinstance(items[0], int) else 1e300  # 10**12: past the seed's 2**32 too
        out.append((key, tuple(huge for _ in items) if isinstance(value, tuple) else huge, False))
    return list(dict.fromkeys(out))


CASES = _cases() + _huge_cases() + [(k, v, False) for k, v in HOSTILE]


def _dotted(key: str) -> str:
    return key.replace("__", ".")


def test_the_cases_cover_the_bounds():
    keys = {k for k, _, _ in CASES}
    for key in ("env__num_envs", "network__actor_hidden", "motion__future_offsets_s", "env__episode_length_s",
                "ppo__num_mini_batches", "mapper__num_epochs", "ppo__learning_rate", "env__sim_dt"):
        assert key in keys and any(k == key and not ok for k, _, ok in CASES), key
    # every unbounded field is named here, and every name here is a field
    assert UNBOUNDED <= keys, UNBOUNDED - keys


@pytest.mark.parametrize("key,value", [(k, v) for k, v, ok in CASES if not ok])
def test_each_value_outside_its_range_is_refused_in_one_line(key, value):
    with pytest.raises(ConfigError) as exc:
        make_config(**{key: value})
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{_dotted(key)}="), msg


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(CASES), min_size=1, max_size=3, unique_by=lambda c: c[0]))
def test_a_drawn_config_is_accepted_or_refused_in_one_line_naming_its_key(draw):
    overrides = {k: v for k, v, _ in draw}
    must_refuse = [k for k, _, ok in draw if not ok]
    try:
        cfg = make_config(**overrides)
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.strip(), msg
        assert any(_dotted(k) in msg for k in overrides), (overrides, msg)
        return
    assert not must_refuse, f"accepted {must_refuse}: {overrides}"
    C.check_config(cfg)


FAST = dict(env__num_envs=4, ppo__num_steps_per_env=8, network__actor_hidden=(16,), network__critic_hidden=(16,),
            network__mapper_hidden=(16,))
# what the fast run fixes, and keys whose accepted edges are a long run on 2 CPU cores (not a failure)
NOT_DRAWN = set(FAST) | {"env__device", "num_iterations", "env__solver__iterations", "env__solver__ls_iterations",
                         "ppo__num_learning_epochs", "mapper__num_epochs", "env__decimation", "env__robot"}
ACCEPTED = [(k, v) for k, v, ok in CASES if ok and k not in NOT_DRAWN]


@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.sampled_from(ACCEPTED))
def test_an_accepted_config_trains_one_iteration_on_4_envs(case):
    from crossloco.learn.runner import Runner

    key, value = case
    try:
        cfg = make_config(**{**FAST, key: value})
    except ConfigError as exc:  # refused with the fast run's sizes (more mini-batches than its 32 samples): fine
        assert "\n" not in str(exc) and _dotted(key) in str(exc)
        return
    with tempfile.TemporaryDirectory() as out:
        runner = Runner(cfg, out, log=lambda s: None)
        runner.learn(1, save_interval=10)
        assert runner.iteration == 1
        for module in (runner.policy, runner.mappers):
            for name, t in module.state_dict().items():
                if torch.is_floating_point(t):
                    assert torch.isfinite(t).all(), (case, name)


@pytest.mark.parametrize("out", ["", "  "])
def test_train_refuses_an_empty_out_in_one_line(out, tmp_path, monkeypatch):
    from click.testing import CliRunner

    from crossloco.cli.main import cli

    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["train", "--num-envs", "4", "--iterations", "1", "--device", "cpu", "--out", out])
    assert r.exit_code == 2, r.output
    errors = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "--out" in errors[0] and "empty path" in errors[0], r.output
    assert not list(tmp_path.iterdir())  # nothing written into the current directory
