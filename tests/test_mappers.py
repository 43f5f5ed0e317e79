# SPDX-License-Identifier: BSD-3-Clause
"""R2H / H2R mappers: the correspondence reward against a NumPy float64 evaluation of the paper's
formula, the normalised-space scaling, training on a learnable batch, and exact checkpoint resume."""

import copy

import numpy as np
import pytest
import torch
from torch import nn

from crossloco.config import MapperConfig, NetworkConfig
from crossloco.learn.mappers import Mappers, MapperTrainer

CFG = NetworkConfig(mapper_hidden=(64, 64, 64))
H, R = 23, 17


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def poses(rng, n):
    """p_r (n, 17) with mixed units and offsets, and p_h (n, 23) a smooth function of it."""
    scale_r = np.geomspace(0.2, 5.0, R)
    offset_r = np.linspace(-1.0, 2.0, R)
    z = rng.normal(size=(n, R))
    p_r = offset_r + scale_r * z
    w = np.random.default_rng(99).normal(size=(R, H)) / np.sqrt(R)
    p_h = np.tanh(z @ w) * np.geomspace(0.3, 3.0, H) + np.linspace(0.0, 1.0, H)
    f = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    return f(p_h), f(p_r)


def numpy_mlp(net, x):
    """The Sequential of Linear + ReLU layers, evaluated in float64 from its weights."""
    for m in net:
        if isinstance(m, nn.Linear):
            x = x @ m.weight.detach().double().numpy().T + m.bias.detach().double().numpy()
        elif isinstance(m, nn.ReLU):
            x = np.maximum(x, 0.0)
        else:
            raise AssertionError(f"unexpected layer {m}")
    return x


def numpy_reward(mappers, p_h, p_r):
    """Paper Eq. 7 in the normalised space z = (p - mean) / (std + eps) / sqrt(D), ||.||^2 a plain sum."""

    def stats(norm):
        return norm.mean.double().numpy()[0], norm.std.double().numpy()[0] + norm.eps

    (m_h, s_h), (m_r, s_r) = stats(mappers.norm_h), stats(mappers.norm_r)
    z_h = (p_h.double().numpy() - m_h) / s_h / np.sqrt(H)
    z_r = (p_r.double().numpy() - m_r) / s_r / np.sqrt(R)
    z_h_hat = numpy_mlp(mappers.r2h, z_r * np.sqrt(R)) / np.sqrt(H)  # the nets work on standardised poses
    z_r_cyc = numpy_mlp(mappers.h2r, z_h_hat * np.sqrt(H)) / np.sqrt(R)
    e_r2h = ((z_h - z_h_hat) ** 2).sum(-1)
    e_cycle = ((z_r - z_r_cyc) ** 2).sum(-1)
    return np.exp(-e_r2h - e_cycle), np.exp(-e_r2h), e_r2h, e_cycle


def make(seed=0, cfg=CFG):
    torch.manual_seed(seed)
    return Mappers(cfg)


def test_shapes_and_config():
    m = Mappers()  # paper defaults: 3 x 512 ReLU
    linears = [x for x in m.r2h if isinstance(x, nn.Linear)]
    assert [(x.in_features, x.out_features) for x in linears] == [(17, 512), (512, 512), (512, 512), (512, 23)]
    assert sum(isinstance(x, nn.ReLU) for x in m.h2r) == 3
    assert m.h2r[-1].out_features == 17


def test_correspondence_reward_matches_numpy():
    rng = np.random.default_rng(0)
    m = make()
    p_h, p_r = poses(rng, 500)
    m.update_normalizers(p_h, p_r)  # non-trivial statistics
    p_h, p_r = poses(rng, 64)
    p_h = p_h + 0.3 * torch.randn(p_h.shape)  # not exactly the learnable map
    ref_cross, ref_r2h, ref_e1, ref_e2 = numpy_reward(m, p_h, p_r)
    assert 1e-3 < ref_cross.mean() < 0.9 and ref_cross.std() > 1e-3  # a test that can tell values apart

    r_cpd, terms = m.correspondence_reward(p_h, p_r, mode="crossloco", return_terms=True)
    assert r_cpd.shape == (64,) and not r_cpd.requires_grad
    np.testing.assert_allclose(r_cpd.numpy(), ref_cross, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(terms["err_r2h"].numpy(), ref_e1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(terms["err_cycle"].numpy(), ref_e2, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m.correspondence_reward(p_h, p_r).numpy(), ref_cross, rtol=1e-5, atol=1e-7)

    r_r2h = m.correspondence_reward(p_h, p_r, mode="r2h-only")
    np.testing.assert_allclose(r_r2h.numpy(), ref_r2h, rtol=1e-5, atol=1e-7)
    r_r2h, terms = m.correspondence_reward(p_h, p_r, mode="r2h-only", return_terms=True)
    np.testing.assert_allclose(terms["err_cycle"].numpy(), ref_e2, rtol=1e-5, atol=1e-6)
    assert (r_r2h > r_cpd).all()
    with pytest.raises(ValueError):
        m.correspondence_reward(p_h, p_r, mode="cycle")


def test_cycle_weight_scales_the_cycle_term_in_the_reward_alone():
    from crossloco.learn.mappers import score_pairs

    rng = np.random.default_rng(1)
    m = make()
    m.update_normalizers(*poses(rng, 500))
    p_h, p_r = poses(rng, 64)
    p_h = p_h + 0.3 * torch.randn(p_h.shape)
    _, ref_r2h, e_r2h, e_cycle = numpy_reward(m, p_h, p_r)
    for lam in (0.0, 0.25, 1.0, 2.0):  # exp(-e_r2h - lambda e_cycle); lambda = 0 is R2H-only's reward
        r, _ = score_pairs(m, p_h, p_r, "crossloco", cycle_weight=lam)
        np.testing.assert_allclose(r.numpy(), np.exp(-e_r2h - lam * e_cycle), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(score_pairs(m, p_h, p_r, "crossloco", cycle_weight=0.0)[0].numpy(), ref_r2h, rtol=1e-5)
    # the mapper loss (Eq. 7) does not change with the knob
    loss, _ = m.loss(p_h, p_r)
    assert np.isclose(float(loss.detach()), e_r2h.mean() + e_cycle.mean(), rtol=1e-4)
    with pytest.raises(ValueError, match="cycle_weight"):
        from crossloco.config import make_config

        make_config("crossloco", mapper__cycle_weight=-0.5)


def test_loss_is_the_batch_mean_of_the_reward_exponent():
    rng = np.random.default_rng(1)
    m = make()
    p_h, p_r = poses(rng, 128)
    m.update_normalizers(p_h, p_r)
    loss, parts = m.loss(p_h, p_r)
    _, _, e1, e2 = numpy_reward(m, p_h, p_r)
    assert loss.requires_grad
    assert loss.item() == pytest.approx((e1 + e2).mean(), rel=1e-5)
    assert parts["loss_r2h"].item() == pytest.approx(e1.mean(), rel=1e-5)
    assert parts["loss_cycle"].item() == pytest.approx(e2.mean(), rel=1e-5)


def test_mean_predictor_scores_one_per_term():
    """Zeroed output layers predict the mean pose: each error is the mean squared standardised
    deviation, ~1 on the data the statistics came from, so r_cpd ~ exp(-2) (not exp(-40))."""
    rng = np.random.default_rng(2)
    m = make()
    for net in (m.r2h, m.h2r):
        nn.init.zeros_(net[-1].weight)
        nn.init.zeros_(net[-1].bias)
    p_h, p_r = poses(rng, 4000)
    m.update_normalizers(p_h, p_r)
    r_cpd, terms = m.correspondence_reward(p_h, p_r, return_terms=True)
    for key, norm in (("err_r2h", m.norm_h), ("err_cycle", m.norm_r)):
        # exactly mean_d var_d / (std_d + eps)^2: 1 up to eps = 1e-2 against the smallest stds
        expected = (norm.var / (norm.std + norm.eps) ** 2).mean().item()
        assert terms[key].mean().item() == pytest.approx(expected, rel=1e-4), key
        assert terms[key].mean().item() == pytest.approx(1.0, abs=0.1), key
    assert r_cpd.log().mean().item() == pytest.approx(-2.0, abs=0.2)


def test_reward_and_loss_do_not_touch_the_statistics():
    rng = np.random.default_rng(3)
    m = make()
    p_h, p_r = poses(rng, 32)
    before = copy.deepcopy(m.state_dict())
    m.correspondence_reward(p_h, p_r)
    m.loss(p_h, p_r)[0].backward()
    m.map_r2h(p_r), m.map_h2r(p_h)
    for k, v in m.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_trainer_reduces_the_loss_on_a_learnable_batch():
    rng = np.random.default_rng(4)
    m = make(cfg=NetworkConfig(mapper_hidden=(128, 128, 128)))
    trainer = MapperTrainer(m, MapperConfig())
    p_h, p_r = poses(rng, 2048)
    # merging the same batch again leaves mean and var as they are, so the losses below compare in
    # one normalised space
    m.update_normalizers(p_h, p_r)
    with torch.no_grad():
        loss0, parts0 = m.loss(p_h, p_r)
    infos = [trainer.update(p_h, p_r) for _ in range(12)]
    assert int(m.norm_h.count) == 13 * 2048
    with torch.no_grad():
        loss1, parts1 = m.loss(p_h, p_r)
    assert set(infos[0]) == {"loss_r2h", "loss_cycle"}
    assert infos[-1]["loss_r2h"] < infos[0]["loss_r2h"]
    assert loss1.item() < 0.15 * loss0.item(), (loss0.item(), loss1.item())
    assert parts1["loss_r2h"] < 0.15 * parts0["loss_r2h"] and parts1["loss_cycle"] < 0.2 * parts0["loss_cycle"]
    # raw-unit view: the trained r2h reproduces p_h better than predicting its mean
    err = (m.map_r2h(p_r) - p_h).square().mean(0)
    assert (err < 0.25 * p_h.var(0)).all()


def test_state_dict_round_trip_and_exact_resume():
    rng = np.random.default_rng(5)
    m = make(seed=0)
    trainer = MapperTrainer(m, MapperConfig(num_epochs=2))
    p_h, p_r = poses(rng, 256)
    trainer.update(p_h, p_r)
    saved = copy.deepcopy(trainer.state_dict())
    assert "norm_h.mean" in saved["mappers"] and "norm_r.count" in saved["mappers"]

    m2 = make(seed=7)
    trainer2 = MapperTrainer(m2, MapperConfig(num_epochs=2))
    trainer2.load_state_dict(saved)
    q_h, q_r = poses(rng, 50)
    torch.testing.assert_close(m2.correspondence_reward(q_h, q_r), m.correspondence_reward(q_h, q_r), rtol=0, atol=0)
    torch.testing.assert_close(m2.map_r2h(q_r), m.map_r2h(q_r), rtol=0, atol=0)

    torch.manual_seed(11)
    info = trainer.update(q_h, q_r)
    torch.manual_seed(11)
    info2 = trainer2.update(q_h, q_r)
    assert info == info2
    for (k, v), v2 in zip(m.state_dict().items(), m2.state_dict().values()):
        assert torch.equal(v, v2), k


def grads(net: nn.Module) -> list[torch.Tensor]:
    return [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in net.parameters()]


def test_stop_gradient_cycle_gives_r2h_zero_gradient():
    """The authors' version: the cycle loss reaches H2R only, so R2H's gradient is exactly L_r2h's; with the joint
    gradient the cycle adds to R2H's gradient."""
    p_h, p_r = poses(np.random.default_rng(4), 256)
    m = make(2)
    m.update_normalizers(p_h, p_r)
    e_r2h, e_cycle = m.errors(p_h, p_r, stop_cycle_gradient=True)
    e_cycle.mean().backward()
    assert all(g.abs().max() == 0 for g in grads(m.r2h))
    assert all(g.abs().sum() > 0 for g in grads(m.h2r))

    m.zero_grad(set_to_none=True)
    e_r2h, _ = m.errors(p_h, p_r, cycle=False)
    e_r2h.mean().backward()
    want_r2h = grads(m.r2h)
    for cycle_gradient, same in (("stop", True), ("joint", False)):
        m.zero_grad(set_to_none=True)
        loss, parts = m.loss(p_h, p_r, "crossloco", cycle_gradient)
        torch.testing.assert_close(loss, parts["loss_r2h"] + parts["loss_cycle"])
        loss.backward()
        match = all(torch.allclose(g, w, rtol=1e-5, atol=1e-8) for g, w in zip(grads(m.r2h), want_r2h))
        assert match == same, cycle_gradient
        assert all(g.abs().sum() > 0 for g in grads(m.h2r)), cycle_gradient
    with pytest.raises(ValueError):
        m.loss(p_h, p_r, "crossloco", "both")


def test_r2h_only_trains_h2r_as_a_measurement_that_never_shapes_r2h():
    """R2H-only: R2H's gradient is L_r2h's alone whatever ``cycle_gradient`` says, and H2R is still trained (on the
    stop-gradient cycle) so that ACR can be scored with Eq. 8 in full for every method."""
    p_h, p_r = poses(np.random.default_rng(4), 256)
    m = make(2)
    m.update_normalizers(p_h, p_r)
    e_r2h, _ = m.errors(p_h, p_r, cycle=False)
    e_r2h.mean().backward()
    want_r2h = grads(m.r2h)
    for cycle_gradient in ("stop", "joint"):
        m.zero_grad(set_to_none=True)
        m.loss(p_h, p_r, "r2h-only", cycle_gradient)[0].backward()
        for g, w in zip(grads(m.r2h), want_r2h):
            torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-8)
        assert all(g.abs().sum() > 0 for g in grads(m.h2r))

    p_h, p_r = poses(np.random.default_rng(5), 512)
    m = make(3)
    h2r_before = copy.deepcopy(m.h2r.state_dict())
    MapperTrainer(m, MapperConfig(cpd_mode="r2h-only", num_epochs=2)).update(p_h, p_r)
    assert any(not torch.equal(v, h2r_before[k]) for k, v in m.h2r.state_dict().items())

def test_raw_pose_distance_is_the_plain_sum_of_eqs_6_to_8():
    """``pose_distance="raw"`` (preset crossloco-paper): ||p - p_hat||^2 summed in raw units, p_hat the networks'
    standardised prediction mapped back (NumPy float64 reference)."""
    rng = np.random.default_rng(6)
    torch.manual_seed(0)
    m = Mappers(CFG, pose_distance="raw")
    p_h, p_r = poses(rng, 500)
    m.update_normalizers(p_h, p_r)
    p_h, p_r = poses(rng, 64)

    def stats(norm):
        return norm.mean.double().numpy()[0], norm.std.double().numpy()[0] + norm.eps

    (m_h, s_h), (m_r, s_r) = stats(m.norm_h), stats(m.norm_r)
    y_h_hat = numpy_mlp(m.r2h, (p_r.double().numpy() - m_r) / s_r)
    p_h_hat = y_h_hat * s_h + m_h
    p_r_cycle = numpy_mlp(m.h2r, y_h_hat) * s_r + m_r
    e_r2h = ((p_h.double().numpy() - p_h_hat) ** 2).sum(-1)
    e_cycle = ((p_r.double().numpy() - p_r_cycle) ** 2).sum(-1)
    r_cpd, terms = m.correspondence_reward(p_h, p_r, return_terms=True)
    np.testing.assert_allclose(terms["err_r2h"].numpy(), e_r2h, rtol=1e-4)
    np.testing.assert_allclose(terms["err_cycle"].numpy(), e_cycle, rtol=1e-4)
    np.testing.assert_allclose(r_cpd.numpy(), np.exp(-e_r2h - e_cycle), rtol=1e-4, atol=1e-30)
    assert e_r2h.mean() > 23 * 0.05  # a sum in raw units, not a mean over the dimensions
    with pytest.raises(ValueError):
        Mappers(CFG, pose_distance="l1")


def many_to_one_pairs(rng, n, moving):
    """(p_h, p_r) of a synthetic policy: a 6-d human motion z drives p_h (23) and 10 robot pose dims; the other 7
    robot dims are still (0) or ``moving`` with no human cause. Both policies give R2H the same signal."""
    w_h, w_r = np.random.default_rng(1).normal(size=(6, 23)), np.random.default_rng(2).normal(size=(6, 10))
    z = rng.normal(size=(n, 6))
    p_r = np.zeros((n, 17))
    p_r[:, :10] = np.tanh(z @ w_r / 2)
    if moving:
        p_r[:, 10:] = 0.3 * rng.normal(size=(n, 7))
    return torch.tensor(np.tanh(z @ w_h / 2), dtype=torch.float32), torch.tensor(p_r, dtype=torch.float32)


def test_cycle_term_lowers_the_reward_of_robot_motion_the_human_does_not_cause():
    """The paper's reason for H2R: R2H alone cannot tell a policy whose 7 extra joints move at random from one whose
    joints are still. With the stop-gradient cycle the moving policy scores r_cpd clearly lower; with the joint
    gradient R2H hides the extra joints in its output and the cycle cannot tell them apart either.
    Measured (128 x 3 mappers, 80 updates of 1024 pairs, 2026-12-16): stop cuts r_cpd by 31%, joint by 5%;
    exp(-e_r2h) 0.97 for both policies."""
    net = NetworkConfig(mapper_hidden=(128, 128, 128))
    r_cpd, r2h_factor = {}, {}
    for cycle_gradient in ("stop", "joint"):
        for moving in (False, True):
            rng = np.random.default_rng(3)
            torch.manual_seed(0)
            m = Mappers(net)
            trainer = MapperTrainer(m, MapperConfig(cycle_gradient=cycle_gradient))
            for _ in range(80):
                trainer.update(*many_to_one_pairs(rng, 1024, moving))
            p_h, p_r = many_to_one_pairs(rng, 4096, moving)
            r_cpd[cycle_gradient, moving] = m.correspondence_reward(p_h, p_r).mean().item()
            r2h_factor[cycle_gradient, moving] = m.correspondence_reward(p_h, p_r, mode="r2h-only").mean().item()
    for cycle_gradient in ("stop", "joint"):  # R2H's signal is the same for both policies
        assert r2h_factor[cycle_gradient, True] == pytest.approx(r2h_factor[cycle_gradient, False], abs=0.05)
        assert r_cpd[cycle_gradient, False] > 0.9  # the still policy's pose is explained by the human's
    cut = {g: 1 - r_cpd[g, True] / r_cpd[g, False] for g in ("stop", "joint")}
    assert cut["stop"] > 0.2, cut
    assert cut["joint"] < 0.12, cut
