import pytest
import torch

from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors import MotionVAE, MotionVAEConfig, PoseVAE, PoseVAEConfig
from smartmocap.priors.energy import (
    DEFAULT_ENERGY,
    ENERGY_KINDS,
    POSE_ENERGY_KINDS,
    motion_energies,
    motion_energy,
    pose_energy,
)


def _model(seed=0, D=8, L=4):
    with torch.random.fork_rng():  # seeded init, global RNG untouched
        torch.manual_seed(seed)
        m = MotionVAE(MotionVAEConfig(width=D, latent=L)).double().eval()
    g = torch.Generator().manual_seed(seed + 1)
    m.set_stats(torch.randn(198, generator=g, dtype=torch.float64) * 0.3,
                torch.rand(198, generator=g, dtype=torch.float64) + 0.5)
    m.train_config = {"rec_weight": 5.0, "kl_max": 0.25}
    return m


def _x(shape=(3,), seed=0):
    return torch.randn(shape + (25, 22, 9), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def _by_hand(m, x):
    """mu, logvar, normalized features and reconstruction of x (B, 25, 22, 9), step by step."""
    xn = (x.reshape(x.shape[0], 25, 198) - m.feat_mean) / m.feat_std
    mu, logvar = m.enc(xn.transpose(1, 2))
    xr = m.dec(mu).transpose(1, 2)
    return xn, mu, logvar, xr


def test_default_is_a_known_kind():
    assert DEFAULT_ENERGY in ENERGY_KINDS


@pytest.mark.parametrize("kind", ENERGY_KINDS)
def test_shapes_leading_dims_flat_input_and_reductions(kind):
    m = _model()
    x = _x((2, 3))
    e = motion_energy(x, m, kind)
    assert e.shape == (2, 3)
    flat = motion_energy(x.reshape(6, 25, 22, 9), m, kind)
    assert torch.allclose(e.reshape(6), flat, rtol=1e-10, atol=1e-12)
    assert torch.allclose(motion_energy(x.reshape(2, 3, 25, 198), m, kind), e, rtol=1e-12, atol=1e-14)
    single = motion_energy(x[1, 2], m, kind)
    assert single.shape == () and torch.allclose(single, e[1, 2], rtol=1e-10)
    assert torch.allclose(motion_energy(x, m, kind, reduction="mean"), e.mean())
    assert torch.allclose(motion_energy(x, m, kind, reduction="sum"), e.sum())
    assert (e > 0).all()


def test_bad_arguments_raise():
    m = _model()
    with pytest.raises(ValueError, match="kind"):
        motion_energy(_x(), m, "nope")
    with pytest.raises(ValueError, match="reduction"):
        motion_energy(_x(), m, "mu2", reduction="max")
    with pytest.raises(ValueError, match="frames"):
        motion_energy(torch.zeros(2, 24, 22, 9, dtype=torch.float64), m, "mu2")
    with pytest.raises(ValueError):
        motion_energy(torch.zeros(2, 25, 21, 9, dtype=torch.float64), m, "mu2")


def test_mu2_is_the_squared_norm_of_the_encoder_mean():
    m = _model()
    x = _x((4,), seed=3)
    _, mu, _, _ = _by_hand(m, x)
    assert torch.allclose(motion_energy(x, m, "mu2", normalize=False), (mu ** 2).sum(-1), rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "mu2"), (mu ** 2).sum(-1) / 4, rtol=1e-12)


def test_elbo_rec_and_kl_by_hand():
    m = _model()
    x = _x((4,), seed=4)
    xn, mu, logvar, xr = _by_hand(m, x)
    kl = (-0.5 * (1 + logvar - logvar.exp() - mu ** 2)).sum(-1)  # (B,) sum over latent dims
    sq = ((xr - xn) ** 2).sum((-1, -2))  # (B,) sum over 25 x 198
    mse = sq / (25 * 198)
    # training loss at z = mu: rec_weight * MSE + kl_max * mean-over-latent KL (the config's 5, 0.25)
    assert torch.allclose(motion_energy(x, m, "elbo"), 5.0 * mse + 0.25 * kl / 4, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "elbo", normalize=False), 5.0 * sq + 0.25 * kl, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "elbo", rec_weight=1.0, kl_weight=1.0, normalize=False),
                          sq + kl, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "kl"), kl / 4, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "rec"), mse, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "rec_mu2"), mse + (mu ** 2).mean(-1), rtol=1e-12)
    pos = ((xr - xn) ** 2).reshape(4, 25, 22, 9)[..., 6:].sum((-1, -2, -3))
    assert torch.allclose(motion_energy(x, m, "rec_pos", normalize=False), pos, rtol=1e-12)
    assert torch.allclose(motion_energy(x, m, "rec_pos"), pos / (25 * 22 * 3), rtol=1e-12)
    # the elbo's default weights come from the checkpoint config, or 5 and 1 without one
    m.train_config = None
    assert torch.allclose(motion_energy(x, m, "elbo"), 5.0 * mse + kl / 4, rtol=1e-12)


def test_all_kinds_at_once_equal_one_at_a_time():
    m = _model()
    x = _x((3,), seed=5)
    all_e = motion_energies(x, m)
    assert set(all_e) == set(ENERGY_KINDS)
    for k in ENERGY_KINDS:
        assert torch.allclose(all_e[k], motion_energy(x, m, k), rtol=1e-12)


@pytest.mark.parametrize("kind", ENERGY_KINDS)
def test_gradient_matches_finite_differences(kind):
    m = _model(seed=2)
    x = _x((2,), seed=6).requires_grad_(True)
    x_before = x.detach().clone()
    e = motion_energy(x, m, kind, reduction="sum")
    (grad,) = torch.autograd.grad(e, x)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    assert torch.equal(x.detach(), x_before)  # nothing in place
    g = torch.Generator().manual_seed(7)
    h = 1e-5
    for _ in range(3):
        v = torch.randn(x.shape, generator=g, dtype=torch.float64)
        with torch.no_grad():
            fd = (motion_energy(x + h * v, m, kind, reduction="sum")
                  - motion_energy(x - h * v, m, kind, reduction="sum")) / (2 * h)
        assert float(fd) == pytest.approx(float((grad * v).sum()), rel=1e-5, abs=1e-9)


def test_energy_leaves_the_model_mode_and_parameters_alone():
    m = _model()
    before = {k: v.clone() for k, v in m.state_dict().items()}
    motion_energy(_x(), m, "elbo", reduction="sum").backward()
    assert not m.training
    assert all(torch.equal(before[k], v) for k, v in m.state_dict().items())


# ---- pose prior -----------------------------------------------------------------------------


def _pose_model(seed=0):
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        m = PoseVAE(PoseVAEConfig(hidden=16, latent=4)).double()
        # give the BatchNorms non-trivial running statistics, then evaluate
        m.train()
        with torch.no_grad():
            m.encode(torch.randn(64, 21, 3, dtype=torch.float64) * 0.3)
    m.train_config = {"pose_w_rot": 0.5, "pose_w_kl": 0.005}
    return m.eval()


def _poses(shape=(5,), seed=0):
    return 0.4 * torch.randn(shape + (21, 3), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


@pytest.mark.parametrize("kind", POSE_ENERGY_KINDS)
def test_pose_energy_shapes_and_gradient(kind):
    m = _pose_model()
    p = _poses((2, 3)).requires_grad_(True)
    e = pose_energy(p, m, kind)
    assert e.shape == (2, 3)
    assert torch.allclose(e.reshape(6), pose_energy(p.reshape(6, 21, 3), m, kind), rtol=1e-10)
    assert torch.allclose(pose_energy(p.reshape(2, 3, 63), m, kind), e, rtol=1e-10)
    (grad,) = torch.autograd.grad(e.sum(), p)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    v = torch.randn(p.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    h = 1e-6
    with torch.no_grad():
        fd = (pose_energy(p + h * v, m, kind).sum() - pose_energy(p - h * v, m, kind).sum()) / (2 * h)
    assert float(fd) == pytest.approx(float((grad * v).sum()), rel=1e-5, abs=1e-9)


def test_pose_energy_by_hand():
    m = _pose_model()
    p = _poses((5,), seed=2)
    q = m.encoder_net(p.reshape(5, 63))
    mu, scale = q.loc, q.scale
    kl = (-0.5 * (1 + 2 * torch.log(scale) - scale ** 2 - mu ** 2)).sum(-1)
    rec = ((m.decode_matrot(mu) - axis_angle_to_matrix(p)) ** 2).sum((-1, -2, -3))
    assert torch.allclose(pose_energy(p, m, "mu2", normalize=False), (mu ** 2).sum(-1), rtol=1e-12)
    assert torch.allclose(pose_energy(p, m, "mu2"), (mu ** 2).mean(-1), rtol=1e-12)
    assert torch.allclose(pose_energy(p, m, "kl", normalize=False), kl, rtol=1e-12)
    assert torch.allclose(pose_energy(p, m, "rec", normalize=False), rec, rtol=1e-12)
    assert torch.allclose(pose_energy(p, m, "elbo", normalize=False), 0.5 * rec + 0.005 * kl, rtol=1e-12)
    assert torch.allclose(pose_energy(p, m, "elbo"), 0.5 * rec / 189 + 0.005 * kl / 4, rtol=1e-12)
