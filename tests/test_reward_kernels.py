# SPDX-License-Identifier: BSD-3-Clause
"""Warp reward kernels (crossloco.kernels.rewards and the unfused ones of tests/reference_kernels.py) against the NumPy
reference, plus edge cases."""

import math

import numpy as np
import pytest
import warp as wp

from crossloco.config import RewardConfig
from crossloco.kernels import rewards
from tests import reference_kernels as ref

wp.config.quiet = True

DEVICE = "cpu"
N_DOF = 12
SEEDS = (0, 1, 2)
SIZES = (1, 7, 1000, 4096)
RTOL, ATOL = 1e-5, 1e-6
SOFT_RATIO = 0.9


@pytest.fixture(scope="module", autouse=True)
def compiled():
    """Initialise Warp and build the reward kernels once for the whole file."""
    wp.init()
    wp.load_module(rewards, device=DEVICE)
    wp.load_module(ref, device=DEVICE)


def make_inputs(n, seed):
    rng = np.random.default_rng(seed)
    f = np.float32
    lower = rng.uniform(-2.0, -0.3, N_DOF).astype(f)
    upper = rng.uniform(0.3, 2.0, N_DOF).astype(f)
    root = rng.normal(0.0, 1.0, (n, 5)).astype(f)
    root_ref = (root + rng.normal(0.0, 0.5, (n, 5))).astype(f)
    # headings anywhere in [-pi, pi], so that many differences need wrapping
    root[:, 4] = rng.uniform(-math.pi, math.pi, n)
    root_ref[:, 4] = rng.uniform(-math.pi, math.pi, n)
    return {
        "root": root,
        "root_ref": root_ref,
        "tau": rng.normal(0.0, 30.0, (n, N_DOF)).astype(f),
        "q": rng.uniform(-2.5, 2.5, (n, N_DOF)).astype(f),  # plenty of violations
        "lower": lower,
        "upper": upper,
        "r_cpd": rng.normal(0.0, 1.0, n).astype(f),
    }


def to_wp(a):
    return wp.array(np.ascontiguousarray(a), dtype=wp.int32 if a.dtype == np.int32 else float, device=DEVICE)


def empty(n, dtype=float):
    return wp.empty(n, dtype=dtype, device=DEVICE)


def run_root(root, root_ref):
    out = empty(root.shape[0])
    wp.launch(ref.wp_root_tracking_reward, dim=root.shape[0], inputs=[to_wp(root), to_wp(root_ref)], outputs=[out], device=DEVICE)
    return out.numpy()


def run_torque(tau, squared):
    out = empty(tau.shape[0])
    wp.launch(ref.wp_torque_penalty, dim=tau.shape[0], inputs=[to_wp(tau), int(squared)], outputs=[out], device=DEVICE)
    return out.numpy()


def run_limit(q, lower, upper, soft_ratio, mode):
    out = empty(q.shape[0])
    wp.launch(
        ref.wp_joint_limit_penalty,
        dim=q.shape[0],
        inputs=[to_wp(q), to_wp(lower), to_wp(upper), float(soft_ratio), int(mode)],
        outputs=[out],
        device=DEVICE,
    )
    return out.numpy()


def run_weighted(r_cpd, r_root, r_tor, r_lim, weights):
    n = r_cpd.shape[0]
    total, nonfinite = empty(n), empty(n, wp.int32)
    wp.launch(
        ref.wp_weighted_reward,
        dim=n,
        inputs=[to_wp(r_cpd), to_wp(r_root), to_wp(r_tor), to_wp(r_lim), wp.vec4(*weights)],
        outputs=[total, nonfinite],
        device=DEVICE,
    )
    return total.numpy(), nonfinite.numpy()


def run_unfused(x, lim_mode, tor_squared, weights, soft_ratio=SOFT_RATIO):
    r_root = run_root(x["root"], x["root_ref"])
    r_tor = run_torque(x["tau"], tor_squared)
    r_lim = run_limit(x["q"], x["lower"], x["upper"], soft_ratio, lim_mode)
    total, nonfinite = run_weighted(x["r_cpd"], r_root, r_tor, r_lim, weights)
    return {"r_root": r_root, "r_tor": r_tor, "r_lim": r_lim, "total": total, "nonfinite": nonfinite}


def run_fused(x, lim_mode, tor_squared, weights, soft_ratio=SOFT_RATIO):
    out = ref.wp_compute_rewards(
        *(to_wp(x[k]) for k in ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd")),
        weights=weights,
        soft_ratio=soft_ratio,
        lim_mode=lim_mode,
        tor_squared=tor_squared,
    )
    return {k: v.numpy() for k, v in out.items()}


def assert_total_close(got, want, terms, weights):
    # a float32 sum of terms of magnitude S is accurate to a few ulp of S, not of the (possibly
    # cancelled) result, so the absolute tolerance scales with S
    scale = sum(abs(w) * np.abs(np.nan_to_num(t.astype(np.float64), posinf=0, neginf=0)) for w, t in zip(weights, terms))
    np.testing.assert_array_less(np.abs(got.astype(np.float64) - want), RTOL * np.abs(want) + ATOL + 1e-6 * scale + 1e-30)


# ---------------------------------------------------------------------------
# random inputs vs the NumPy reference
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("seed", SEEDS)
def test_root_tracking_matches_reference(seed, n):
    x = make_inputs(n, seed)
    np.testing.assert_allclose(run_root(x["root"], x["root_ref"]), ref.root_tracking_reward(x["root"], x["root_ref"]), rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("squared", (0, 1))
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("seed", SEEDS)
def test_torque_matches_reference(seed, n, squared):
    x = make_inputs(n, seed)
    np.testing.assert_allclose(run_torque(x["tau"], squared), ref.torque_penalty(x["tau"], squared), rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("mode", (0, 1))
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("seed", SEEDS)
def test_joint_limit_matches_reference(seed, n, mode):
    x = make_inputs(n, seed)
    got = run_limit(x["q"], x["lower"], x["upper"], SOFT_RATIO, mode)
    want = ref.joint_limit_penalty(x["q"], x["lower"], x["upper"], SOFT_RATIO, mode)
    if mode == 0:
        np.testing.assert_array_equal(got, want)
        assert n < 7 or (want < 0).any()
    else:
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("seed", SEEDS)
def test_weighted_matches_reference(seed, n):
    rng = np.random.default_rng(100 + seed)
    terms = [rng.normal(0.0, s, n).astype(np.float32) for s in (1.0, 1.0, 100.0, 5.0)]
    weights = (1.0, 0.7, 1e-4, 5.0)
    total, nonfinite = run_weighted(*terms, weights)
    want_total, want_nf = ref.weighted_reward(*terms, weights)
    assert_total_close(total, want_total, terms, weights)
    np.testing.assert_array_equal(nonfinite, want_nf)
    assert not nonfinite.any()


@pytest.mark.parametrize("lim_mode,tor_squared", [(0, False), (0, True), (1, False), (1, True)])
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("seed", SEEDS)
def test_fused_matches_reference(seed, n, lim_mode, tor_squared):
    x = make_inputs(n, seed)
    weights = ref.PAPER_WEIGHTS
    got = run_fused(x, lim_mode, tor_squared, weights)
    want = ref.fused_reward(
        x["root"], x["root_ref"], x["tau"], x["q"], x["lower"], x["upper"], SOFT_RATIO, lim_mode, int(tor_squared), x["r_cpd"], weights
    )
    for k in ("r_root", "r_tor", "r_lim"):
        np.testing.assert_allclose(got[k], want[k], rtol=RTOL, atol=ATOL, err_msg=k)
    assert_total_close(got["total"], want["total"], [x["r_cpd"], want["r_root"], want["r_tor"], want["r_lim"]], weights)
    np.testing.assert_array_equal(got["nonfinite"], want["nonfinite"])


# ---------------------------------------------------------------------------
# fused == unfused (same helpers, same order: bit-identical)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("lim_mode,tor_squared", [(0, False), (0, True), (1, False), (1, True)])
@pytest.mark.parametrize("seed", SEEDS)
def test_fused_equals_unfused(seed, lim_mode, tor_squared):
    x = make_inputs(1000, seed)
    # sprinkle non-finite values so the sanitising path is compared as well
    x["root"][3, 0] = np.nan
    x["tau"][5, 2] = np.inf
    x["q"][7, 1] = np.nan
    x["r_cpd"][9] = -np.inf
    weights = (1.0, 0.5, 2e-4, 3.0)
    fused = run_fused(x, lim_mode, tor_squared, weights)
    unfused = run_unfused(x, lim_mode, tor_squared, weights)
    for k in ("r_root", "r_tor", "r_lim", "total", "nonfinite"):
        np.testing.assert_array_equal(fused[k], unfused[k], err_msg=k)
    assert fused["nonfinite"][[3, 5, 9]].all()
    assert fused["nonfinite"][7] == lim_mode  # NaN q: a violation in mode 0, NaN in mode 1


# ---------------------------------------------------------------------------
# root tracking: analytic cases and heading wrap
# ---------------------------------------------------------------------------


def test_root_equal_to_reference_gives_exactly_one():
    x = make_inputs(64, 7)
    x["root"][:, 4] = np.linspace(-3.2, 3.2, 64)  # includes headings just past +-pi
    r = run_root(x["root"], x["root"].copy())
    assert (r == 1.0).all()


@pytest.mark.parametrize(
    "h,h_ref,want_err",
    [
        (3.1, -3.1, 2 * math.pi - 6.2),  # ~0.0832, not 6.2
        (-3.1, 3.1, 2 * math.pi - 6.2),
        (0.1, -0.1, 0.2),
        (math.pi - 0.01, -math.pi + 0.01, 0.02),
        (0.25, 0.25 + 4 * math.pi, 0.0),  # unwrapped headings several turns apart
        (math.pi, -math.pi, 0.0),
        (math.pi / 2, -math.pi / 2, math.pi),  # largest possible error
    ],
)
def test_heading_wrap(h, h_ref, want_err):
    root = np.zeros((1, 5), np.float32)
    root_ref = np.zeros((1, 5), np.float32)
    root[0, 4], root_ref[0, 4] = h, h_ref
    got = run_root(root, root_ref)[0]
    assert got == pytest.approx(math.exp(-want_err), abs=3e-6)
    assert got == pytest.approx(ref.root_tracking_reward(root, root_ref)[0], abs=3e-6)


def test_root_euclidean_not_squared():
    root = np.zeros((2, 5), np.float32)
    root_ref = np.array([[3.0, 4.0, 0, 0, 0], [0, 0, 1.0, 0, 0.5]], np.float32)  # ||.|| = 5 and sqrt(1.25)
    got = run_root(root, root_ref)
    np.testing.assert_allclose(got, [math.exp(-5.0), math.exp(-math.sqrt(1.25))], rtol=1e-6)


# ---------------------------------------------------------------------------
# torque: analytic cases
# ---------------------------------------------------------------------------


def test_torque_known_norm():
    tau = np.zeros((3, N_DOF), np.float32)
    tau[0, :2] = (3.0, 4.0)
    tau[1, :] = 1.0
    # tau[2] == 0
    np.testing.assert_allclose(run_torque(tau, 0), [-5.0, -math.sqrt(12.0), 0.0], rtol=1e-6)
    np.testing.assert_allclose(run_torque(tau, 1), [-25.0, -12.0, 0.0], rtol=1e-6)


@pytest.mark.parametrize("squared", (False, True))
def test_inf_torque_is_flagged(squared):
    x = make_inputs(5, 3)
    x["tau"][2, 4] = np.inf
    x["tau"][3, 0] = -np.inf
    out = run_fused(x, 0, squared, ref.PAPER_WEIGHTS)
    assert np.isneginf(out["r_tor"][[2, 3]]).all()
    np.testing.assert_array_equal(out["nonfinite"], [0, 0, 1, 1, 0])
    assert (out["total"][[2, 3]] == 0.0).all()
    assert np.isfinite(out["total"]).all()


# ---------------------------------------------------------------------------
# joint limits
# ---------------------------------------------------------------------------


LOWER = np.array([-1.0, -0.5, -2.0], np.float32)
UPPER = np.array([1.0, 0.5, 0.25], np.float32)


def test_at_limit_is_inside():
    q = np.stack([LOWER, UPPER, 0.5 * (LOWER + UPPER)])
    np.testing.assert_array_equal(run_limit(q, LOWER, UPPER, 1.0, 0), [0.0, 0.0, 0.0])
    # soft mode with soft_ratio == 1 uses the hard limits exactly: zero at the limit too
    np.testing.assert_array_equal(run_limit(q, LOWER, UPPER, 1.0, 1), [0.0, 0.0, 0.0])


def test_just_outside_limit_counts():
    below = np.nextafter(LOWER, np.float32(-np.inf))
    above = np.nextafter(UPPER, np.float32(np.inf))
    q = np.stack([below, above, np.array([below[0], 0.0, above[2]], np.float32)])
    np.testing.assert_array_equal(run_limit(q, LOWER, UPPER, 1.0, 0), [-3.0, -3.0, -2.0])


def test_nan_q_hard_mode_counts_as_violation():
    q = np.zeros((3, 3), np.float32)
    q[0, 1] = np.nan
    q[1, :] = np.nan
    q[2, 0] = 5.0  # one real violation
    want = [-1.0, -3.0, -1.0]
    np.testing.assert_array_equal(run_limit(q, LOWER, UPPER, 1.0, 0), want)
    np.testing.assert_array_equal(ref.joint_limit_penalty(q, LOWER, UPPER, 1.0, 0), want)


def test_nan_q_soft_mode_is_nan_and_flagged():
    q = np.zeros((3, 3), np.float32)
    q[1, 2] = np.nan
    q[2, 0] = 3.0  # a violation before a NaN must not mask it
    q[2, 1] = np.nan
    r = run_limit(q, LOWER, UPPER, 0.8, 1)
    assert r[0] == 0.0 and np.isnan(r[1]) and np.isnan(r[2])
    assert np.isnan(ref.joint_limit_penalty(q, LOWER, UPPER, 0.8, 1)[1:]).all()
    t, nf = run_weighted(np.zeros(3, np.float32), np.ones(3, np.float32), np.zeros(3, np.float32), r, ref.PAPER_WEIGHTS)
    np.testing.assert_array_equal(nf, [0, 1, 1])
    np.testing.assert_array_equal(t, [1.0, 0.0, 0.0])


def test_soft_limit_analytic():
    lower = np.array([-1.0, 0.0], np.float32)
    upper = np.array([1.0, 2.0], np.float32)
    # soft_ratio 0.5: soft limits [-0.5, 0.5] and [0.5, 1.5]
    q = np.array([[0.75, 1.0], [-2.0, 0.0], [0.5, 1.5], [0.0, 1.75]], np.float32)
    want = [-0.25, -(1.5 + 0.5), 0.0, -0.25]
    np.testing.assert_allclose(run_limit(q, lower, upper, 0.5, 1), want, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ref.joint_limit_penalty(q, lower, upper, 0.5, 1), want, rtol=1e-6, atol=1e-7)
    # the hard count of the same q for comparison: only the 2nd row is outside [lower, upper]
    np.testing.assert_array_equal(run_limit(q, lower, upper, 0.5, 0), [0.0, -1.0, 0.0, 0.0])


# ---------------------------------------------------------------------------
# weighted sum / non-finite handling
# ---------------------------------------------------------------------------


def test_weighted_known_values():
    terms = [np.array([v], np.float32) for v in (0.5, 0.25, -100.0, -2.0)]
    t, nf = run_weighted(*terms, ref.PAPER_WEIGHTS)
    assert t[0] == pytest.approx(0.5 + 0.25 - 1e-2 - 10.0, rel=1e-6)
    assert nf[0] == 0


def test_nan_root_gives_zero_total_and_flag():
    x = make_inputs(4, 5)
    x["root"][1, 2] = np.nan
    x["root_ref"][3, 4] = np.nan  # NaN heading in the reference
    out = run_fused(x, 0, False, ref.PAPER_WEIGHTS)
    assert np.isnan(out["r_root"][[1, 3]]).all()
    np.testing.assert_array_equal(out["nonfinite"], [0, 1, 0, 1])
    np.testing.assert_array_equal(out["total"][[1, 3]], [0.0, 0.0])
    # neighbours are untouched
    want = ref.fused_reward(x["root"], x["root_ref"], x["tau"], x["q"], x["lower"], x["upper"], SOFT_RATIO, 0, 0, x["r_cpd"])
    np.testing.assert_allclose(out["total"][[0, 2]], want["total"][[0, 2]], rtol=RTOL, atol=1e-5)


def test_nonfinite_term_with_zero_weight_is_still_flagged():
    nan, inf = np.float32(np.nan), np.float32(np.inf)
    r_cpd = np.array([nan, 0.0, 0.0, 1.0], np.float32)
    r_tor = np.array([0.0, inf, -inf, 0.0], np.float32)
    zeros = np.zeros(4, np.float32)
    t, nf = run_weighted(r_cpd, zeros, r_tor, zeros, (0.0, 1.0, 0.0, 1.0))
    np.testing.assert_array_equal(nf, [1, 1, 1, 0])
    np.testing.assert_array_equal(t, [0.0, 0.0, 0.0, 0.0])
    t_ref, nf_ref = ref.weighted_reward(r_cpd, zeros, r_tor, zeros, (0.0, 1.0, 0.0, 1.0))
    np.testing.assert_array_equal(nf, nf_ref)
    np.testing.assert_array_equal(t, t_ref)


def test_overflowing_total_is_flagged():
    big = np.full(2, 3e38, np.float32)
    zeros = np.zeros(2, np.float32)
    t, nf = run_weighted(big, big, zeros, zeros, (1.0, 1.0, 0.0, 0.0))
    np.testing.assert_array_equal(nf, [1, 1])
    np.testing.assert_array_equal(t, [0.0, 0.0])


# ---------------------------------------------------------------------------
# empty batch
# ---------------------------------------------------------------------------


def test_zero_envs():
    x = make_inputs(0, 0)
    assert run_root(x["root"], x["root_ref"]).shape == (0,)
    assert run_torque(x["tau"], 0).shape == (0,)
    assert run_limit(x["q"], x["lower"], x["upper"], 1.0, 0).shape == (0,)
    t, nf = run_weighted(x["r_cpd"], x["r_cpd"], x["r_cpd"], x["r_cpd"], ref.PAPER_WEIGHTS)
    assert t.shape == (0,) and nf.shape == (0,)
    out = run_fused(x, 1, True, ref.PAPER_WEIGHTS)
    assert set(out) == {"r_root", "r_tor", "r_lim", "total", "nonfinite"}
    assert all(v.shape == (0,) for v in out.values())
    want = ref.fused_reward(x["root"], x["root_ref"], x["tau"], x["q"], x["lower"], x["upper"], 1.0, 1, 1, x["r_cpd"])
    assert all(v.shape == (0,) for v in want.values())


# ---------------------------------------------------------------------------
# compute_rewards host helper
# ---------------------------------------------------------------------------


def test_compute_rewards_defaults_and_out_reuse():
    x = make_inputs(33, 11)
    args = [to_wp(x[k]) for k in ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd")]
    out = ref.wp_compute_rewards(*args)
    assert out["total"].dtype == wp.float32 and out["nonfinite"].dtype == wp.int32
    assert all(v.shape == (33,) and v.device == wp.get_device(DEVICE) for v in out.values())
    want = ref.compute_rewards(*(x[k] for k in ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd")))
    assert RewardConfig().weights == ref.PAPER_WEIGHTS == (1.0, 1.0, 1e-4, 5.0)
    np.testing.assert_allclose(out["total"].numpy(), want["total"], rtol=RTOL, atol=1e-5)
    np.testing.assert_array_equal(out["r_lim"].numpy(), want["r_lim"])  # default: hard mode

    again = ref.wp_compute_rewards(*args, weights=wp.vec4(*ref.PAPER_WEIGHTS), out=out)
    assert again is out and all(again[k] is out[k] for k in out)
    np.testing.assert_array_equal(again["total"].numpy(), out["total"].numpy())


def test_compute_rewards_accepts_torch():
    torch = pytest.importorskip("torch")
    x = make_inputs(17, 12)
    keys = ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd")
    got = ref.wp_compute_rewards(*(torch.from_numpy(x[k]) for k in keys), lim_mode=1, soft_ratio=0.8, tor_squared=True)
    want = ref.wp_compute_rewards(*(to_wp(x[k]) for k in keys), lim_mode=1, soft_ratio=0.8, tor_squared=True)
    for k in want:
        np.testing.assert_array_equal(got[k].numpy(), want[k].numpy(), err_msg=k)


def test_compute_rewards_rejects_bad_inputs():
    x = make_inputs(4, 0)
    keys = ("root", "root_ref", "tau", "q", "lower", "upper", "r_cpd")
    args = {k: to_wp(x[k]) for k in keys}
    with pytest.raises(ValueError, match="lim_mode"):
        ref.wp_compute_rewards(*args.values(), lim_mode=2)
    with pytest.raises(ValueError):
        ref.wp_compute_rewards(*{**args, "root": to_wp(x["root"][:, :4])}.values())
    with pytest.raises(ValueError):
        ref.wp_compute_rewards(*{**args, "r_cpd": to_wp(x["r_cpd"][:3])}.values())
    with pytest.raises(ValueError):
        ref.wp_compute_rewards(*{**args, "lower": to_wp(x["lower"][:5])}.values())
    with pytest.raises(TypeError):
        ref.wp_compute_rewards(*{**args, "tau": x["tau"]}.values())  # plain numpy
    with pytest.raises(TypeError):
        ref.wp_compute_rewards(*{**args, "tau": wp.array(x["tau"], dtype=wp.float64, device=DEVICE)}.values())
    with pytest.raises(ValueError, match="weights"):
        ref.wp_compute_rewards(*args.values(), weights=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="out"):
        ref.wp_compute_rewards(*args.values(), out={"total": empty(4)})
