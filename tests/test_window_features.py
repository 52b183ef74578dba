"""Fitter inputs of the motion prior: window_features (every canonical window of a sequence) and
BodyModel.joints_points_rotations (one body evaluation for the 2D term and the prior)."""

import math

import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.body.motion import motion_features, window_features
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.canonical import apply_to_rotations, apply_transform, canonicalize_motion

F64 = torch.float64


def _motion(g, lead=(2,), T=40, J=22):
    """A random smooth-ish motion: world joints (lead, T, J, 3), global rotations (lead, T, J, 3, 3)."""
    joints = torch.randn(lead + (T, J, 3), generator=g, dtype=F64).cumsum(-3) * 0.05
    joints[..., 2] += 1.0
    aa = (torch.randn(lead + (1, J, 3), generator=g, dtype=F64)
          + 0.05 * torch.randn(lead + (T, J, 3), generator=g, dtype=F64).cumsum(-3))
    return joints, rot.axis_angle_to_matrix(aa)


def _slow(joints, R, window, stride):
    T = joints.shape[-3]
    out = []
    for s in range(0, T - window + 1, stride):
        jc, Rc, _ = canonicalize_motion(joints[..., s:s + window, :, :], R[..., s:s + window, :, :, :])
        out.append(motion_features(Rc, jc))
    return torch.stack(out, -4)


@pytest.mark.parametrize("T,window,stride,N", [(40, 25, 1, 16), (40, 25, 3, 6), (30, 25, 2, 3), (25, 25, 1, 1),
                                               (12, 5, 4, 2)])
def test_windows_equal_slow_canonicalization(T, window, stride, N):
    g = torch.Generator().manual_seed(T + window + stride)
    joints, R = _motion(g, (2, 3), T)
    x = window_features(joints, R, window, stride)
    assert x.shape == (2, 3, N, window, 22, 9)
    ref = _slow(joints, R, window, stride)
    assert ref.shape == x.shape
    assert torch.allclose(x, ref, atol=1e-12, rtol=0)
    # each window really is in its own first frame's ground frame: root at (0, 0, h), facing +Y
    assert torch.allclose(x[..., 0, 0, 6:8], torch.zeros(2, 3, N, 2, dtype=F64), atol=1e-12)
    assert torch.allclose(x[..., 0, 0, 8], joints[..., 0:(N - 1) * stride + 1:stride, 0, 2], atol=1e-12)
    fwd = rot.rot6d_to_matrix(x[..., 0, 0, :6])[..., :, 2]
    assert torch.allclose(fwd[..., 0], torch.zeros_like(fwd[..., 0]), atol=1e-12)
    assert (fwd[..., 1] > 0).all()


def test_no_batch_dims_and_float32():
    g = torch.Generator().manual_seed(3)
    joints, R = _motion(g, (), 30)
    x = window_features(joints.float(), R.float(), 25, 5)
    assert x.shape == (2, 25, 22, 9) and x.dtype == torch.float32
    assert torch.allclose(x.double(), _slow(joints, R, 25, 5), atol=1e-4)


def test_invariant_to_rotation_about_z_and_xy_shift():
    g = torch.Generator().manual_seed(1)
    joints, R = _motion(g, (2,), 35)
    Rz = rot.rotation_about_z(torch.tensor([0.7, -2.9], dtype=F64))  # (2, 3, 3)
    t = torch.tensor([[3.0, -1.5, 0.0], [-0.4, 7.0, 0.0]], dtype=F64)
    x = window_features(joints, R, 25, 2)
    x2 = window_features(apply_transform(Rz, t, joints), apply_to_rotations(Rz, R), 25, 2)
    assert torch.allclose(x, x2, atol=1e-10)
    # a height change is NOT removed (canonicalization keeps z)
    up = torch.tensor([0.0, 0.0, 0.3], dtype=F64)
    x3 = window_features(joints + up, R, 25, 2)
    assert torch.allclose(x3[..., 8] - x[..., 8], torch.full_like(x[..., 8], 0.3), atol=1e-12)


def test_windows_differ_from_one_global_canonicalization():
    """Windows after the first are canonicalized at their own start, not at frame 0."""
    g = torch.Generator().manual_seed(2)
    joints, R = _motion(g, (), 30)
    jc, Rc, _ = canonicalize_motion(joints, R)
    whole = motion_features(Rc, jc)
    x = window_features(joints, R, 25, 5)
    assert torch.allclose(x[0], whole[:25], atol=1e-12)
    assert (x[1] - whole[5:30]).abs().max() > 1e-2


def test_too_short_and_bad_arguments():
    g = torch.Generator().manual_seed(4)
    joints, R = _motion(g, (), 24)
    with pytest.raises(ValueError, match="24 frames, fewer than one motion-prior window of 25"):
        window_features(joints, R, 25)
    with pytest.raises(ValueError, match="stride"):
        window_features(joints, R, 5, 0)
    with pytest.raises(ValueError, match="does not match"):
        window_features(joints, R[:-1], 5)
    with pytest.raises(ValueError, match="joints_w"):
        window_features(joints[..., :2], R, 5)


def test_gradient_is_finite_and_reaches_every_input_frame():
    g = torch.Generator().manual_seed(5)
    joints, R = _motion(g, (2,), 30)
    joints = joints.clone().requires_grad_(True)
    d6 = rot.matrix_to_rot6d(R).clone().requires_grad_(True)
    x = window_features(joints, rot.rot6d_to_matrix(d6), 25, 1)
    (x ** 2).sum().backward()
    for grad in (joints.grad, d6.grad):
        assert torch.isfinite(grad).all()
        assert (grad.abs().flatten(2).sum(-1) > 0).all()  # every frame of every sequence
    # gradcheck on a small case
    j = joints.detach()[:1, :8, :3].clone().requires_grad_(True)
    r = d6.detach()[:1, :8, :3].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: window_features(a, rot.rot6d_to_matrix(b), 5, 2), (j, r))


def test_window_features_of_a_posed_body_match_the_training_path():
    """The fitter's path (one body evaluation -> window_features) equals the prior's training
    windows (mean-shape body -> canonicalize_motion -> motion_features) window by window."""
    m = load_body_model("standin", dtype=F64)
    g = torch.Generator().manual_seed(6)
    T = 30
    go = rot.axis_angle_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=F64)  # upright
                                  + 0.05 * torch.randn(T, 3, generator=g, dtype=F64).cumsum(0))
    bp = rot.axis_angle_to_matrix(0.2 * torch.randn(1, 21, 3, generator=g, dtype=F64)
                                  + 0.02 * torch.randn(T, 21, 3, generator=g, dtype=F64).cumsum(0))
    tr = 0.03 * torch.randn(T, 3, generator=g, dtype=F64).cumsum(0)
    joints, _, R_g = m.joints_points_rotations(torch.zeros(10, dtype=F64), go, bp, tr, [0, 1])
    x = window_features(joints, R_g, 25, 5)
    out = m(torch.zeros(10, dtype=F64), go, bp, tr, return_vertices=False)
    for n, s in enumerate((0, 5)):
        jc, Rc, _ = canonicalize_motion(out.joints[s:s + 25, :22], out.R_global[s:s + 25, :22])
        assert torch.allclose(x[n], motion_features(Rc, jc), atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_joints_points_rotations_equal_forward(dtype):
    m = load_body_model("standin", dtype=dtype)
    g = torch.Generator().manual_seed(7)
    betas = torch.randn(4, 10, generator=g, dtype=dtype)
    go = rot.random_rotation((4,), generator=g, dtype=dtype)
    bp = rot.axis_angle_to_matrix(0.4 * torch.randn(4, 21, 3, generator=g, dtype=dtype))
    tr = torch.randn(4, 3, generator=g, dtype=dtype)
    ids = [3, 0, 17, 3, m.num_vertices - 1]
    j, p, R = m.joints_points_rotations(betas, go, bp, tr, ids)
    out = m(betas, go, bp, tr)
    assert j.shape == (4, 22, 3) and p.shape == (4, 5, 3) and R.shape == (4, 22, 3, 3)
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(j, out.joints[:, :22], atol=atol)
    assert torch.allclose(p, out.vertices[:, ids], atol=atol)
    assert torch.allclose(R, out.R_global[:, :22], atol=atol)
    j2, p2 = m.joints_and_points(betas, go, bp, tr, ids)
    assert torch.equal(j2, j) and torch.equal(p2, p)


def test_joints_points_rotations_broadcast_leading_dims():
    """Shared shape, per-frame pose, per-problem translation: every output gets the full lead."""
    m = load_body_model("standin", dtype=F64)
    g = torch.Generator().manual_seed(8)
    betas = torch.randn(10, generator=g, dtype=F64)
    go = rot.random_rotation((1, 6), generator=g, dtype=F64)
    bp = rot.axis_angle_to_matrix(0.3 * torch.randn(1, 6, 21, 3, generator=g, dtype=F64))
    tr = torch.randn(3, 1, 3, generator=g, dtype=F64)
    j, p, R = m.joints_points_rotations(betas, go, bp, tr, torch.tensor([5, 9]))
    assert j.shape == (3, 6, 22, 3) and p.shape == (3, 6, 2, 3) and R.shape == (3, 6, 22, 3, 3)
    out = m(betas, go[0, 4], bp[0, 4], tr[2, 0])
    assert torch.allclose(R[2, 4], out.R_global[:22], atol=1e-12)
    assert torch.allclose(j[2, 4], out.joints[:22], atol=1e-12)
    assert torch.allclose(p[2, 4], out.vertices[[5, 9]], atol=1e-12)
    assert torch.equal(R[0], R[1])  # translation does not change rotations
