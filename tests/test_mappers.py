# SPDX-License-Identifier: BSD-3-Clause
"""R2H / H2R mappers: the correspondence reward against a NumPy float64 evaluation of the paper's
formula, the normalised-space scaling, training on a learnable batch, and exact checkpoint resume."""

import copy

import numpy as np
import pytest
import torch
from torch import nn

from crossloco.config import MapperConfig, NetworkConfig
from crossloco.mappers import Mappers, MapperTrainer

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


def test_r2h_only_loss_gives_the_h2r_mapper_no_gradient_and_r2h_only_its_own():
    """The paper's R2H-only ablation drops the cycle from the mapper loss: the loss is mean(e_r2h) alone (its value and
    its gradient), and mu_h2r, reached only through the cycle term, gets no gradient."""
    p_h, p_r = poses(np.random.default_rng(4), 256)
    m = make(2)
    m.update_normalizers(p_h, p_r)
    loss, parts = m.loss(p_h, p_r, "r2h-only")
    torch.testing.assert_close(loss, parts["loss_r2h"])
    loss.backward()
    assert all(p.grad is None for p in m.h2r.parameters())
    got = [p.grad.clone() for p in m.r2h.parameters()]
    m.zero_grad(set_to_none=True)
    e_r2h, _ = m.errors(p_h, p_r, cycle=False)
    e_r2h.mean().backward()
    for g, want in zip(got, (p.grad for p in m.r2h.parameters())):
        torch.testing.assert_close(g, want)
    # crossloco's loss does reach mu_h2r, and the cycle adds to mu_r2h's gradient
    m.zero_grad(set_to_none=True)
    m.loss(p_h, p_r, "crossloco")[0].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in m.h2r.parameters())
    assert any(not torch.allclose(g, p.grad) for g, p in zip(got, m.r2h.parameters()))


def test_r2h_only_trainer_leaves_h2r_untouched():
    p_h, p_r = poses(np.random.default_rng(5), 512)
    m = make(3)
    h2r_before = copy.deepcopy(m.h2r.state_dict())
    MapperTrainer(m, MapperConfig(cpd_mode="r2h-only", num_epochs=2)).update(p_h, p_r)
    for k, v in m.h2r.state_dict().items():
        torch.testing.assert_close(v, h2r_before[k], rtol=0, atol=0)
