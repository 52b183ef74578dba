"""Pure LBS functions: known values, identities, batch dims."""

import math

import torch

from smartmocap.body import lbs
from smartmocap.body.skeleton import PARENTS
from smartmocap.geometry.rotations import axis_angle_to_matrix, random_rotation


def test_shape_blend_and_regression_are_linear():
    g = torch.Generator().manual_seed(0)
    vt, sd = torch.randn(5, 3, generator=g), torch.randn(5, 3, 2, generator=g)
    betas = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    out = lbs.shape_blend(vt, sd, betas)
    assert out.shape == (2, 5, 3)
    assert torch.allclose(out[0], vt + sd[..., 0]) and torch.allclose(out[1], vt + 2 * sd[..., 1])
    Jr = torch.zeros(2, 5)
    Jr[0, :2] = 0.5
    Jr[1, 4] = 1.0
    J = lbs.regress_joints(Jr, out)
    assert torch.allclose(J[:, 0], 0.5 * (out[:, 0] + out[:, 1])) and torch.allclose(J[:, 1], out[:, 4])


def test_pose_features_zero_at_rest_and_smpl_size():
    R = torch.eye(3).expand(4, 24, 3, 3)
    f = lbs.pose_features(R)
    assert f.shape == (4, 207) and torch.count_nonzero(f) == 0
    R2 = R.clone()
    R2[:, 0] = axis_angle_to_matrix(torch.tensor([0.0, 1.0, 0.0]))  # the root does not count
    assert torch.count_nonzero(lbs.pose_features(R2)) == 0
    R2[:, 1] = R2[:, 0]
    assert torch.count_nonzero(lbs.pose_features(R2)[:, :9]) > 0


def test_forward_kinematics_chain_known_values():
    # three joints on the x axis; rotate the first by 90 deg about z: the chain points along +y
    J = torch.tensor([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    Rz = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    R = torch.stack([Rz, torch.eye(3), Rz])
    Rg, Jp, A = lbs.forward_kinematics(R, J, [-1, 0, 1])
    assert torch.allclose(Jp, torch.tensor([[0.0, 0, 0], [0, 1, 0], [0, 2, 0]]), atol=1e-6)
    assert torch.allclose(Rg[2], Rz @ Rz, atol=1e-6)
    # A maps each rest joint to its posed position
    Jh = torch.cat([J, torch.ones(3, 1)], 1)
    assert torch.allclose((A @ Jh[..., None])[..., :3, 0], Jp, atol=1e-6)


def test_forward_kinematics_identity_and_batch_dims():
    g = torch.Generator().manual_seed(1)
    J = torch.randn(24, 3, generator=g)
    Rg, Jp, A = lbs.forward_kinematics(torch.eye(3).expand(24, 3, 3), J, PARENTS)
    assert torch.allclose(Jp, J) and torch.allclose(A, torch.eye(4).expand(24, 4, 4), atol=1e-6)
    R = random_rotation((2, 3, 24), generator=g)
    Rg, Jp, A = lbs.forward_kinematics(R, J, PARENTS)
    assert Rg.shape == (2, 3, 24, 3, 3) and Jp.shape == (2, 3, 24, 3) and A.shape == (2, 3, 24, 4, 4)
    Rg1, Jp1, _ = lbs.forward_kinematics(R[1, 2], J, PARENTS)
    assert torch.allclose(Jp[1, 2], Jp1, atol=1e-6) and torch.allclose(Rg[1, 2], Rg1, atol=1e-6)
    # bone lengths are preserved
    p = torch.tensor(PARENTS[1:])
    bl = (J[1:] - J[p]).norm(dim=-1)
    assert torch.allclose((Jp[..., 1:, :] - Jp[..., p, :]).norm(dim=-1), bl.expand(2, 3, 23), atol=1e-5)


def test_skin_rigid_and_blend():
    g = torch.Generator().manual_seed(2)
    pts = torch.randn(6, 3, generator=g)
    R = random_rotation((2,), generator=g)
    t = torch.randn(2, 3, generator=g)
    A = torch.zeros(2, 4, 4)
    A[:, :3, :3], A[:, :3, 3], A[:, 3, 3] = R, t, 1.0
    w = torch.zeros(6, 2)
    w[:3, 0], w[3:, 1] = 1.0, 1.0
    out = lbs.skin(pts, w, A)
    assert torch.allclose(out[:3], pts[:3] @ R[0].T + t[0], atol=1e-6)
    assert torch.allclose(out[3:], pts[3:] @ R[1].T + t[1], atol=1e-6)
    w_half = torch.full((6, 2), 0.5)
    mid = lbs.skin(pts, w_half, A)
    assert torch.allclose(mid, 0.5 * (pts @ R[0].T + t[0] + pts @ R[1].T + t[1]), atol=1e-6)
