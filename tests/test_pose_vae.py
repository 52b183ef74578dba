import math

import pytest
import torch

from smartmocap.geometry import rotations as rot
from smartmocap.priors import PoseVAE, PoseVAEConfig
from smartmocap.train.checkpoint import make_checkpoint, save_checkpoint


def _model(seed=0):
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return PoseVAE().eval()


def _poses(B=5, seed=0):
    return 0.4 * torch.randn((B, 21, 3), generator=torch.Generator().manual_seed(seed))


def test_vposer_v2_layout():
    sd = PoseVAE().state_dict()
    shapes = {k: tuple(v.shape) for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    assert shapes == {
        "encoder_net.1.weight": (63,), "encoder_net.1.bias": (63,),
        "encoder_net.1.running_mean": (63,), "encoder_net.1.running_var": (63,),
        "encoder_net.2.weight": (512, 63), "encoder_net.2.bias": (512,),
        "encoder_net.4.weight": (512,), "encoder_net.4.bias": (512,),
        "encoder_net.4.running_mean": (512,), "encoder_net.4.running_var": (512,),
        "encoder_net.6.weight": (512, 512), "encoder_net.6.bias": (512,),
        "encoder_net.7.weight": (512, 512), "encoder_net.7.bias": (512,),
        "encoder_net.8.mu.weight": (32, 512), "encoder_net.8.mu.bias": (32,),
        "encoder_net.8.logvar.weight": (32, 512), "encoder_net.8.logvar.bias": (32,),
        "decoder_net.0.weight": (512, 32), "decoder_net.0.bias": (512,),
        "decoder_net.3.weight": (512, 512), "decoder_net.3.bias": (512,),
        "decoder_net.5.weight": (126, 512), "decoder_net.5.bias": (126,),
    }
    m = PoseVAE()
    kinds = [type(x).__name__ for x in m.encoder_net] + ["|"] + [type(x).__name__ for x in m.decoder_net]
    assert kinds == ["Flatten", "BatchNorm1d", "Linear", "LeakyReLU", "BatchNorm1d", "Dropout", "Linear",
                     "Linear", "NormalHead", "|", "Linear", "LeakyReLU", "Dropout", "Linear", "LeakyReLU", "Linear"]
    assert m.encoder_net[5].p == 0.1 and m.decoder_net[2].p == 0.1


def test_decoder_reads_6d_as_first_two_columns():
    m = _model()
    R_true = rot.random_rotation((21,), generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        m.decoder_net[5].weight.zero_()
        m.decoder_net[5].bias.copy_(rot.matrix_to_rot6d(R_true).reshape(126))
    out = m.decode(torch.zeros(2, 32))
    assert torch.allclose(out.matrot, R_true.expand(2, 21, 3, 3), atol=1e-6)
    assert torch.allclose(rot.axis_angle_to_matrix(out.body_pose), out.matrot, atol=1e-5)


def test_encode_decode_shapes_and_valid_rotations():
    m = _model()
    bp = _poses(5)
    q = m.encode(bp)
    assert isinstance(q, torch.distributions.Normal) and q.loc.shape == (5, 32)
    assert bool((q.scale > 0).all())
    assert torch.allclose(m.encode(bp.reshape(5, 63)).loc, q.loc)
    assert m.mu(bp.reshape(1, 5, 21, 3)).shape == (1, 5, 32)
    dec = m.decode(q.loc)
    assert dec.matrot.shape == (5, 21, 3, 3) and dec.body_pose.shape == (5, 21, 3)
    eye = torch.eye(3).expand(5, 21, 3, 3)
    assert torch.allclose(dec.matrot.transpose(-1, -2) @ dec.matrot, eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(dec.matrot), torch.ones(5, 21), atol=1e-5)
    assert m.decode(torch.zeros(4, 6, 32)).matrot.shape == (4, 6, 21, 3, 3)


def test_sampling_is_deterministic_given_the_generator():
    m = _model()
    a = m.sample(3, torch.Generator().manual_seed(1))
    b = m.sample(3, torch.Generator().manual_seed(1))
    c = m.sample(3, torch.Generator().manual_seed(2))
    assert torch.equal(a.matrot, b.matrot) and not torch.allclose(a.matrot, c.matrot)


def test_maps_a_vposer_state_dict_by_name():
    src = _model(seed=3)
    vposer_sd = {"vp_model." + k: v for k, v in src.state_dict().items()}
    m = PoseVAE.from_vposer_state_dict(vposer_sd)
    bp = _poses(4)
    assert torch.equal(m.mu(bp), src.mu(bp))


def test_load_restores_model_and_batchnorm_stats(tmp_path):
    m = PoseVAE(PoseVAEConfig(hidden=64, latent=8))
    m.train()
    with torch.no_grad():
        m.encode(_poses(64, seed=4) + 1.0)  # moves the BatchNorm running stats
    m.eval()
    save_checkpoint(tmp_path / "p.pt", make_checkpoint(m, None, {"prior": "pose"}, 1, 10, 2.0))
    m2 = PoseVAE.load(tmp_path / "p.pt")
    assert m2.cfg == m.cfg and not m2.training and m2.train_config == {"prior": "pose"}
    assert torch.equal(m2.encoder_net[1].running_mean, m.encoder_net[1].running_mean)
    assert float(m2.encoder_net[1].running_mean.mean()) == pytest.approx(0.1, abs=0.05)
    bp = _poses(3)
    assert torch.allclose(m2.decode(m2.mu(bp)).matrot, m.decode(m.mu(bp)).matrot)


def test_geodesic_error_metric():
    from smartmocap.priors.losses import pose_errors_deg

    bp = torch.zeros(2, 21, 3)
    R = rot.axis_angle_to_matrix(torch.zeros(2, 21, 3))
    R[:, 3] = rot.axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(30.0)]))
    err = pose_errors_deg(R, bp)
    assert err[:, 3] == pytest.approx(torch.tensor([30.0, 30.0]), abs=1e-3)
    assert float(err.sum()) == pytest.approx(60.0, abs=1e-3)
