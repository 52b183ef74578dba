from pathlib import Path

import pytest
import torch

import smartmocap
from smartmocap.body.motion import flatten_features
from smartmocap.errors import InputError
from smartmocap.priors import MotionVAE, MotionVAEConfig, PoseVAE
from smartmocap.regressor.model import BodyRegressor
from smartmocap.train.checkpoint import (
    export_weights,
    load_checkpoint,
    load_model_checkpoint,
    make_checkpoint,
    save_checkpoint,
)


def _small(seed=0, D=16, L=8):
    with torch.random.fork_rng():  # seeded parameter init without touching the global RNG
        torch.manual_seed(seed)
        return MotionVAE(MotionVAEConfig(width=D, latent=L)).eval()


def _x(B=3, seed=0):
    return torch.randn((B, 25, 22, 9), generator=torch.Generator().manual_seed(seed))


def test_paper_configuration_has_exactly_the_documented_layers():
    m = MotionVAE(MotionVAEConfig(width=1024, latent=1024))
    D, L, F, T = 1024, 1024, 198, 25
    expected = [("enc.conv_in.weight", (D, F, 3)), ("enc.conv_in.bias", (D,))]
    for i in range(4):
        expected += [(f"enc.blocks.{i}.conv1.weight", (D, D, 3)), (f"enc.blocks.{i}.conv2.weight", (D, D, 1))]
    expected += [("enc.mu.weight", (L, D * T)), ("enc.mu.bias", (L,)),
                 ("enc.logvar.weight", (L, D * T)), ("enc.logvar.bias", (L,)),
                 ("dec.fc.weight", (D * T, L)), ("dec.fc.bias", (D * T,))]
    for i in range(4):
        expected += [(f"dec.blocks.{i}.conv1.weight", (D, D, 3)), (f"dec.blocks.{i}.conv2.weight", (D, D, 1))]
    expected += [("dec.deconv_out.weight", (D, F, 3)), ("dec.deconv_out.bias", (F,))]
    assert [(n, tuple(p.shape)) for n, p in m.named_parameters()] == expected
    assert [(n, tuple(b.shape)) for n, b in m.named_buffers()] == [("feat_mean", (F,)), ("feat_std", (F,))]
    # residual convs: kernel 3 with padding 1 and kernel 1, no bias, no striding
    c1, c2 = m.enc.blocks[0].conv1, m.enc.blocks[0].conv2
    assert (c1.padding, c1.stride, c1.bias) == ((1,), (1,), None)
    assert (c2.stride, c2.bias) == ((1,), None)
    assert m.dec.deconv_out.padding == (1,) and m.dec.deconv_out.stride == (1,)
    assert sum(p.numel() for p in m.parameters()) == 113_443_014


def test_encode_decode_shapes_and_normal():
    m = _small()
    x = _x(3)
    q = m.encode(x)
    assert isinstance(q, torch.distributions.Normal)
    mu, logvar = m.encode_normalized(m.normalize(x))
    assert q.loc.shape == (3, 8)
    assert torch.allclose(q.loc, mu) and torch.allclose(q.scale, torch.exp(0.5 * logvar))
    assert torch.allclose(m.mu(x), mu)
    assert m.decode(q.loc).shape == (3, 25, 22, 9)
    # any leading dims, same numbers as the flat batch
    x2 = _x(6, seed=1).reshape(2, 3, 25, 22, 9)
    assert m.mu(x2).shape == (2, 3, 8)
    assert torch.allclose(m.mu(x2).reshape(6, 8), m.mu(x2.reshape(6, 25, 22, 9)), atol=1e-6)
    assert m.decode(torch.zeros(2, 3, 8)).shape == (2, 3, 25, 22, 9)


def test_normalization_is_joint_major_and_invertible():
    m = _small()
    g = torch.Generator().manual_seed(3)
    mean, std = torch.randn(22, 9, generator=g), torch.rand(22, 9, generator=g) + 0.5
    m.set_stats(mean, std)
    x = _x(2)
    xn = m.normalize(x)
    assert torch.allclose(xn, (flatten_features(x) - mean.reshape(198)) / std.reshape(198))
    assert xn[0, 4, 9 * 5 + 7] == pytest.approx(float((x[0, 4, 5, 7] - mean[5, 7]) / std[5, 7]), rel=1e-5)
    assert torch.allclose(m.denormalize(xn), x, atol=1e-5)
    with pytest.raises(ValueError, match="198"):
        m.set_stats(torch.zeros(100), torch.ones(100))
    m.set_stats(torch.zeros(198), torch.zeros(198))
    assert float(m.feat_std.min()) > 0  # constant features cannot divide by zero


def test_sampling_is_deterministic_given_the_generator():
    m = _small()
    a = m.sample(4, torch.Generator().manual_seed(7))
    b = m.sample(4, torch.Generator().manual_seed(7))
    c = m.sample(4, torch.Generator().manual_seed(8))
    assert a.shape == (4, 25, 22, 9)
    assert torch.equal(a, b) and not torch.allclose(a, c)
    assert torch.allclose(m.sample(2, torch.Generator().manual_seed(1), temperature=0.0),
                          m.decode(torch.zeros(2, 8)))


def test_forward_reparametrizes_with_the_generator():
    m = _small()
    x = _x(2)
    r1 = m(x, torch.Generator().manual_seed(0))
    r2 = m(x, torch.Generator().manual_seed(0))
    r3 = m(x, torch.Generator().manual_seed(1))
    assert all(torch.equal(a, b) for a, b in zip(r1, r2))
    assert not torch.allclose(r1[0], r3[0])
    assert r1[0].shape == r1[1].shape == (2, 25, 198)


def test_load_restores_model_stats_and_config(tmp_path):
    m = _small(seed=5)
    g = torch.Generator().manual_seed(4)
    m.set_stats(torch.randn(198, generator=g), torch.rand(198, generator=g) + 0.1)
    cfg = {"prior": "motion", "width": 16, "latent": 8}
    save_checkpoint(tmp_path / "m.pt", make_checkpoint(m, None, cfg, epoch=3, step=30, best_val=1.5))
    m2 = MotionVAE.load(tmp_path / "m.pt")
    assert not m2.training and m2.cfg == m.cfg and m2.train_config == cfg
    assert torch.equal(m2.feat_mean, m.feat_mean) and torch.equal(m2.feat_std, m.feat_std)
    x = _x(2)
    assert torch.allclose(m2.decode(m2.mu(x)), m.decode(m.mu(x)))
    # shipped (float16) weights load back as float32 and decode nearly the same
    export_weights(tmp_path / "m.pt", tmp_path / "w.pt", torch.float16)
    m3 = MotionVAE.load(tmp_path / "w.pt")
    assert m3.enc.mu.weight.dtype == torch.float32
    assert torch.allclose(m3.decode(m3.mu(x)), m.decode(m.mu(x)), atol=5e-2, rtol=1e-2)


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        MotionVAE.load(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="junk.pt"):
        MotionVAE.load(tmp_path / "junk.pt")
    save_checkpoint(tmp_path / "p.pt", make_checkpoint(PoseVAE(), None, {}, 0, 0, 0.0))
    with pytest.raises(InputError, match="pose_vae"):
        MotionVAE.load(tmp_path / "p.pt")


def test_checkpoints_are_class_based(tmp_path):
    # the kind strings are the stored format (shipped weights, users' checkpoints)
    assert (MotionVAE.kind, PoseVAE.kind, BodyRegressor.kind) == ("motion_vae", "pose_vae", "keypoint_regressor")
    m = _small(seed=3)
    m.save(tmp_path / "m.pt", {"prior": "motion"})
    ck = load_checkpoint(tmp_path / "m.pt")
    assert ck["kind"] == "motion_vae" and ck["optimizer_state"] is None and ck["stats"]["mean"].shape == (198,)
    m2 = load_model_checkpoint(tmp_path / "m.pt", MotionVAE)
    assert isinstance(m2, MotionVAE) and not m2.training and m2.train_config == {"prior": "motion"}
    assert torch.equal(m2.enc.mu.weight, m.enc.mu.weight)
    with pytest.raises(InputError, match="checkpoint holds a motion_vae, not a pose_vae"):
        PoseVAE.load(tmp_path / "m.pt")
    assert make_checkpoint(PoseVAE(), None, {}, 0, 0, 0.0)["stats"] is None


def test_dropout_keeps_the_checkpoint_layout_and_is_off_in_eval():
    plain = MotionVAE(MotionVAEConfig(width=16, latent=8))
    drop = MotionVAE(MotionVAEConfig(width=16, latent=8, dropout=0.5))
    assert {k: v.shape for k, v in plain.state_dict().items()} == {k: v.shape for k, v in drop.state_dict().items()}
    drop.load_state_dict(plain.state_dict())
    z = torch.randn(4, 8, generator=torch.Generator().manual_seed(0))
    drop.eval()
    assert torch.equal(drop.decode(z), plain.eval().decode(z))
    drop.train()
    assert not torch.equal(drop.dec(z), plain.dec(z))  # active while training


def test_shipped_priors_load_and_state_their_training_split():
    """The shipped weights ship with the package (a missing file fails) and carry the config
    they were trained with: dataset-2's test takes excluded, windows re-floored."""
    from smartmocap.priors import load_default_motion_prior, load_default_pose_prior
    from smartmocap.priors.energy import DEFAULT_ENERGY, motion_energy

    motion, pose = load_default_motion_prior(), load_default_pose_prior()
    assert (motion.cfg.width, motion.cfg.latent) == (256, 256)
    assert pose(torch.zeros(2, 21, 3))[0].shape == (2, 21, 3, 3)
    cfg = load_checkpoint(Path(smartmocap.__file__).parent / "assets" / "motion_prior_cpu.pt")["config"]
    assert cfg["test_clips"] == ["dataset-2_*_00[123]"] and cfg["val_pool"] == ["dataset-1_*"]
    assert cfg.get("refloor", True) is True
    x = motion.decode(torch.zeros(3, 256))  # (3, 25, 22, 9): a standing motion
    e = motion_energy(x, motion, DEFAULT_ENERGY)
    assert e.shape == (3,) and torch.isfinite(e).all()


def test_encoder_logvar_is_clamped_so_one_odd_window_cannot_explode_training():
    from smartmocap.priors.motion_vae import LOGVAR_MAX, LOGVAR_MIN

    torch.manual_seed(0)
    vae = MotionVAE(MotionVAEConfig(width=8, latent=4))
    with torch.no_grad():
        vae.enc.logvar.bias.copy_(torch.tensor([40.0, -40.0, 0.5, -0.5]))
        vae.enc.logvar.weight.zero_()
    _, logvar = vae.encode_normalized(torch.randn(3, 25, 198))
    assert torch.allclose(logvar[:, 0], torch.full((3,), LOGVAR_MAX))
    assert torch.allclose(logvar[:, 1], torch.full((3,), LOGVAR_MIN))
    assert torch.allclose(logvar[:, 2:], torch.tensor([0.5, -0.5]).expand(3, 2))  # unchanged inside the range
    xn_rec, xn, mu, lv = vae(torch.randn(3, 25, 22, 9), torch.Generator().manual_seed(0))
    assert torch.isfinite(xn_rec).all() and float(xn_rec.detach().abs().max()) < 1e4
