"""The smooth stage's rotations after the decoded pose (``pose_res``): energy, decoding, reach, state."""

import math

import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.errors import InputError
from smartmocap.fitting import energies as E
from smartmocap.fitting.config import FitConfig, PhaseConfig, StageConfig
from smartmocap.fitting.problem import BodyParams
from smartmocap.fitting.state import State
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors import load_default_pose_prior

LEFT_KNEE = 3  # body_pose row of SMPL joint 4 (the left knee; row = joint - 1)


def test_pose_residual_energy_known_value_and_shape():
    r = torch.zeros(2, 4, 21, 3)
    r[0, 1, 5] = torch.tensor([0.3, 0.0, 0.4])  # |r|^2 = 0.25 in one of 4 * 21 samples
    e = E.pose_residual(r)
    assert e.shape == (2,)
    assert float(e[0]) == pytest.approx(0.25 / 84) and float(e[1]) == 0.0
    with pytest.raises(ValueError, match="pose_res must be"):
        E.pose_residual(torch.zeros(4, 21))
    assert E.TERM_WEIGHTS["pose_res"] == "w_pose_res" and E.EnergyWeights().w_pose_res == 0.0


def _body(residual: bool, T: int = 3) -> BodyParams:
    g = torch.Generator().manual_seed(0)
    go = axis_angle_to_matrix(0.3 * torch.randn(1, T, 3, generator=g))
    return BodyParams(torch.zeros(1, T, 3), go, 0.5 * torch.randn(1, T, 32, generator=g), torch.zeros(1, 10),
                      residual=residual)


def test_residual_rotates_each_joint_after_the_decoded_pose():
    vae = load_default_pose_prior()
    plain, res = _body(False), _body(True)
    assert plain.pose_res is None and plain.groups()["pose_res"] == []
    assert res.groups()["pose_res"] == [res.pose_res] and res.pose_res.shape == (1, 3, 21, 3)
    with torch.no_grad():
        assert torch.allclose(res.decode(vae)["body_pose"], plain.decode(vae)["body_pose"], atol=1e-6)  # zero at the start
        res.pose_res[0, 1, LEFT_KNEE] = torch.tensor([0.4, 0.0, 0.0])
        got = res.decode(vae)["body_pose"]
    want = plain.decode(vae)["body_pose"].detach().clone()
    want[0, 1, LEFT_KNEE] = want[0, 1, LEFT_KNEE] @ axis_angle_to_matrix(torch.tensor([0.4, 0.0, 0.0]))
    assert torch.allclose(got, want, atol=1e-6)


def test_residual_reaches_a_pose_the_latent_is_held_from():
    """Joints of the decoded pose with the left knee bent 0.5 rad more: with the latent held, the
    residual finds the bend (its regularizer leaves the rest near zero)."""
    bm, vae = load_body_model("standin"), load_default_pose_prior()
    body = _body(True, T=2)
    z0 = body.pose_z.detach().clone()
    with torch.no_grad():
        p = body.decode(vae)
        bend = p["body_pose"].clone()
        bend[:, :, LEFT_KNEE] = bend[:, :, LEFT_KNEE] @ axis_angle_to_matrix(torch.tensor([0.5, 0.0, 0.0]))
        target = bm(torch.zeros(1, 1, 10), p["global_orient"], bend, p["transl"], return_vertices=False).joints[..., :22, :]
    body.pose_z.requires_grad_(False)
    opt = torch.optim.LBFGS([body.pose_res], max_iter=200, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        q = body.decode(vae)
        j = bm(torch.zeros(1, 1, 10), q["global_orient"], q["body_pose"], q["transl"], return_vertices=False).joints[..., :22, :]
        e = 1e6 * E.joint_target(j, target) + 1e-2 * E.pose_residual(body.pose_res)
        e.sum().backward()
        return e.sum()

    for _ in range(3):
        opt.step(closure)
    r = body.pose_res.detach()
    assert torch.equal(body.pose_z, z0)
    with torch.no_grad():
        q = body.decode(vae)
        j = bm(torch.zeros(1, 1, 10), q["global_orient"], q["body_pose"], q["transl"], return_vertices=False).joints[..., :22, :]
    assert float((j - target).norm(dim=-1).max()) < 1e-3  # every joint within 1 mm
    assert torch.allclose(r[0, :, LEFT_KNEE].norm(dim=-1), torch.full((2,), 0.5), atol=0.05)
    assert float(r[0, :, LEFT_KNEE, 0].min()) > 0.45  # about the bend's own axis
    others = torch.cat([r[0, :, :LEFT_KNEE], r[0, :, LEFT_KNEE + 1:]], 1)
    assert float(others.norm(dim=-1).max()) < 0.05


def test_state_holds_the_residual_in_body_pose_not_pose_z():
    vae = load_default_pose_prior()
    body = _body(False)
    with torch.no_grad():
        p = body.decode(vae)
    state = State(global_orient=p["global_orient"], body_pose=p["body_pose"], pose_z=body.pose_z.detach(),
                  transl=p["transl"], betas=p["betas"], R_w2c=torch.eye(3).expand(1, 1, 3, 3, 3).clone(),
                  t_w2c=torch.zeros(1, 1, 3, 3), starts=[0], lengths=[3])
    moving = torch.zeros(1, dtype=torch.bool)
    K = torch.eye(3)[None]
    assert state.problem(moving, K).body.pose_res is None
    problem = state.problem(moving, K, residual=True)
    with torch.no_grad():
        problem.body.pose_res[0, :, LEFT_KNEE] = torch.tensor([0.0, 0.0, math.pi / 6])

    class Ctx:
        pose_prior = vae

    out = State.from_problem(problem, Ctx(), [0], [3])
    assert torch.equal(out.pose_z, state.pose_z)
    turn = state.body_pose[0, :, LEFT_KNEE].transpose(-1, -2) @ out.body_pose[0, :, LEFT_KNEE]
    assert torch.allclose(turn, axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 6])).expand(3, 3, 3), atol=1e-5)


def test_pose_res_is_a_known_group_and_a_misspelt_one_is_refused():
    cfg = FitConfig(sequence="s", out="o")
    cfg.smooth = StageConfig(phases=[PhaseConfig(name="s", free=["root", "pose_res"], optimizer="lbfgs")])
    cfg.validate()
    cfg.smooth = StageConfig(phases=[PhaseConfig(name="s", free=["root", "pose_resid"])])
    with pytest.raises(InputError, match="unknown variable group.*pose_resid"):
        cfg.validate()
