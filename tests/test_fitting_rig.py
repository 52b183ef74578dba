"""CameraRig: static/moving camera parameters of N problems, robust init, world transforms, focal."""

import math

import pytest
import torch

from smartmocap.fitting.rig import CameraRig, average_rotations, median_centers, project_to_so3
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.cameras import camera_center, intrinsics, look_at, project

F64 = torch.float64


def _K(C, dtype=F64):
    f = torch.linspace(800.0, 1200.0, C, dtype=dtype)
    return intrinsics(f, f * 1.01, 640.0 - f / 100, 360.0 + f / 200, dtype=dtype)


def _poses(g, N, C, T, dtype=F64):
    """Random per-frame cameras around a subject: R (N, C, T, 3, 3), t (N, C, T, 3)."""
    ang = torch.rand(N, C, T, generator=g, dtype=dtype) * 2 * math.pi
    r = 3.0 + torch.rand(N, C, T, generator=g, dtype=dtype)
    centers = torch.stack([r * torch.cos(ang), r * torch.sin(ang), 1.0 + torch.rand(N, C, T, generator=g, dtype=dtype)], -1)
    target = torch.tensor([0.0, 0.0, 0.9], dtype=dtype) + 0.1 * torch.randn(N, C, T, 3, generator=g, dtype=dtype)
    return look_at(centers, target)


def _static(R, t, T):
    """Repeat one pose (N, C, ...) over T frames."""
    return (R[:, :, None].expand(-1, -1, T, 3, 3).clone(), t[:, :, None].expand(-1, -1, T, 3).clone())


def test_shapes_parameters_and_buffers():
    g = torch.Generator().manual_seed(0)
    N, C, T = 3, 4, 7
    R, t = _poses(g, N, C, T)
    rig = CameraRig([False, True, False, True], R, t, _K(C))
    assert rig.rot6d_static.shape == (N, 2, 6) and rig.center_static.shape == (N, 2, 3)
    assert rig.rot6d_moving.shape == (N, 2, T, 6) and rig.center_moving.shape == (N, 2, T, 3)
    assert rig.log_focal is None and rig.focal_parameters() == []
    assert rig.moving.dtype == torch.bool and rig.moving.tolist() == [False, True, False, True]
    assert "moving" in dict(rig.named_buffers())
    R_out, t_out = rig()
    assert R_out.shape == (N, C, T, 3, 3) and t_out.shape == (N, C, T, 3)
    assert rig.centers_w().shape == (N, C, T, 3) and rig.intrinsics().shape == (N, C, 3, 3)
    assert {id(p) for p in rig.parameters()} == {id(p) for p in rig.rotation_parameters() + rig.center_parameters()}
    assert torch.equal(rig.intrinsics()[2], _K(C))


def test_all_static_or_all_moving_leave_empty_kinds_out():
    g = torch.Generator().manual_seed(1)
    R, t = _poses(g, 2, 3, 5)
    stat = CameraRig([False] * 3, R, t, _K(3))
    assert len(stat.rotation_parameters()) == 1 and stat.rotation_parameters()[0] is stat.rot6d_static
    assert stat()[0].shape == (2, 3, 5, 3, 3)
    mov = CameraRig([True] * 3, R, t, _K(3))
    assert mov.rotation_parameters() == [mov.rot6d_moving] and mov.center_parameters() == [mov.center_moving]
    assert torch.allclose(mov()[0], R, atol=1e-12) and torch.allclose(mov()[1], t, atol=1e-12)


def test_static_camera_from_a_constant_pose_returns_it():
    g = torch.Generator().manual_seed(2)
    R0, t0 = _poses(g, 2, 3, 1)
    R, t = _static(R0[:, :, 0], t0[:, :, 0], 6)
    rig = CameraRig([False, False, True], R, t, _K(3))
    R_out, t_out = rig()
    assert torch.allclose(R_out, R, atol=1e-13, rtol=0)
    assert torch.allclose(t_out, t, atol=1e-12, rtol=0)
    assert torch.allclose(rig.centers_w(), camera_center(R, t), atol=1e-12)
    # float32 too, to float32 precision
    rig32 = CameraRig([False, False, True], R.float(), t.float(), _K(3).float())
    assert rig32.rot6d_static.dtype == torch.float32 and rig32.K.dtype == torch.float32
    assert torch.allclose(rig32()[0].double(), R, atol=1e-6) and torch.allclose(rig32()[1].double(), t, atol=1e-5)


def test_static_camera_from_noisy_poses_is_the_robust_average():
    g = torch.Generator().manual_seed(3)
    N, T = 2, 9
    R0, t0 = _poses(g, N, 1, 1)
    R0, c0 = R0[:, 0, 0], camera_center(R0, t0)[:, 0, 0]  # (N, 3, 3), (N, 3)
    # rotation noise symmetric in pairs: R0 @ exp(+w) and R0 @ exp(-w) average back to R0 exactly
    w = 0.05 * torch.randn(N, (T - 1) // 2, 3, generator=g, dtype=F64)
    w = torch.cat([w, -w, torch.zeros(N, 1, 3, dtype=F64)], 1)
    R = R0[:, None] @ rot.axis_angle_to_matrix(w)  # (N, T, 3, 3)
    dc = torch.tensor([-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03, 0.04, 0.0], dtype=F64)[None, :, None].expand(N, T, 3)
    c = c0[:, None] + dc
    c[:, 3] = c0 + torch.tensor([50.0, -80.0, 20.0], dtype=F64)  # one outlier frame
    t = -(R @ c[..., None])[..., 0]
    rig = CameraRig([False], R[:, None], t[:, None], _K(1))
    R_out = rig()[0][:, 0]
    assert torch.allclose(R_out, R0[:, None].expand(N, T, 3, 3), atol=1e-12)
    # per axis, the 9 offsets are -0.03 -0.02 -0.01 0.01 0.02 0.03 0.04 0.0 and the outlier: the median
    # (5th smallest) is 0.01 when the outlier is large (x, z) and 0.0 when it is small (y)
    expected = c0 + torch.tensor([0.01, 0.0, 0.01], dtype=F64)
    assert torch.allclose(rig.centers_w()[:, 0], expected[:, None].expand(N, T, 3), atol=1e-12)
    # the chordal mean of non-symmetric noise stays within the noise of the true rotation
    R_noisy = R0[:, None] @ rot.axis_angle_to_matrix(0.05 * torch.randn(N, 200, 3, generator=g, dtype=F64))
    avg = average_rotations(R_noisy)
    assert (rot.geodesic_angle(avg, R0) < 0.01).all()
    assert torch.allclose(avg.transpose(-1, -2) @ avg, torch.eye(3, dtype=F64).expand(N, 3, 3), atol=1e-12)


def test_helpers_project_and_ignore_invalid_frames():
    g = torch.Generator().manual_seed(4)
    Rt = rot.random_rotation((5,), generator=g, dtype=F64)
    noisy = Rt + 0.01 * torch.randn(5, 3, 3, generator=g, dtype=F64)
    P = project_to_so3(noisy)
    assert torch.allclose(torch.linalg.det(P), torch.ones(5, dtype=F64), atol=1e-12)
    assert (rot.geodesic_angle(P, Rt) < 0.03).all()
    reflected = Rt @ torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=F64))  # det -1 in, a rotation out
    assert torch.allclose(torch.linalg.det(project_to_so3(reflected)), torch.ones(5, dtype=F64), atol=1e-12)
    R = torch.stack([Rt[0], Rt[1], Rt[0]])
    valid = torch.tensor([True, False, True])
    assert torch.allclose(average_rotations(R, valid), Rt[0], atol=1e-12)
    c = torch.tensor([[1.0, 2, 3], [100, 100, 100], [3, 4, 5]], dtype=F64)
    assert torch.allclose(median_centers(c, valid), torch.tensor([2.0, 3, 4], dtype=F64))


def test_static_init_skips_non_finite_frames_and_rejects_hopeless_ones():
    g = torch.Generator().manual_seed(5)
    R0, t0 = _poses(g, 1, 2, 1)
    R, t = _static(R0[:, :, 0], t0[:, :, 0], 4)
    R[0, 0, 1] = float("nan")
    t[0, 0, 2] = float("inf")
    rig = CameraRig([False, False], R, t, _K(2))
    assert torch.allclose(rig()[0][0, 0], R0[0, 0, 0].expand(4, 3, 3), atol=1e-12)
    assert torch.allclose(rig()[1][0, 0], t0[0, 0, 0].expand(4, 3), atol=1e-12)
    R[0, 1] = float("nan")
    with pytest.raises(ValueError, match=r"static camera\(s\) \[1\]"):
        CameraRig([False, False], R, t, _K(2))
    with pytest.raises(ValueError, match=r"moving camera\(s\) \[0, 1\]"):
        CameraRig([True, True], R, t, _K(2))
    with pytest.raises(ValueError, match="R_w2c_init"):
        CameraRig([True, False, False], R, t, _K(3))
    with pytest.raises(ValueError, match="K must be"):
        CameraRig([True, False], R0.expand(1, 2, 4, 3, 3), t0.expand(1, 2, 4, 3), _K(3))


def test_moving_camera_returns_its_per_frame_poses():
    g = torch.Generator().manual_seed(6)
    R, t = _poses(g, 2, 3, 8)
    rig = CameraRig([True, False, True], R, t, _K(3))
    R_out, t_out = rig()
    assert torch.allclose(R_out[:, [0, 2]], R[:, [0, 2]], atol=1e-13)
    assert torch.allclose(t_out[:, [0, 2]], t[:, [0, 2]], atol=1e-12)
    # the static camera repeats one pose over T
    assert torch.equal(R_out[:, 1], R_out[:, 1, :1].expand_as(R_out[:, 1]))
    assert not torch.allclose(R_out[:, 1, 0], R[:, 1, 0], atol=1e-3)  # an average of random views, not frame 0


def test_gradients_reach_only_the_right_parameters():
    g = torch.Generator().manual_seed(7)
    R, t = _poses(g, 2, 3, 5)
    rig = CameraRig([False, True, True], R, t, _K(3), refine_focal=True)
    params = {"rot6d_static": rig.rot6d_static, "center_static": rig.center_static, "rot6d_moving": rig.rot6d_moving,
              "center_moving": rig.center_moving, "log_focal": rig.log_focal}

    def grads(loss):
        rig.zero_grad(set_to_none=True)
        loss.backward()
        return {k: (p.grad is not None and bool(p.grad.abs().sum() > 0)) for k, p in params.items()}

    R_out, t_out = rig()
    assert grads(R_out[:, 0].sum()) == {"rot6d_static": True, "center_static": False, "rot6d_moving": False,
                                        "center_moving": False, "log_focal": False}
    assert grads(rig.centers_w()[:, 2, 3].sum()) == {"rot6d_static": False, "center_static": False,
                                                     "rot6d_moving": False, "center_moving": True, "log_focal": False}
    assert grads(rig.intrinsics().sum()) == {"rot6d_static": False, "center_static": False, "rot6d_moving": False,
                                             "center_moving": False, "log_focal": True}
    # only frame 3 of moving camera 2 (moving slot 1) of problem 1 gets a gradient
    rig.zero_grad(set_to_none=True)
    rig()[1][1, 2, 3].sum().backward()
    assert torch.nonzero(rig.center_moving.grad.abs().sum(-1) > 0).tolist() == [[1, 1, 3]]
    assert torch.nonzero(rig.rot6d_moving.grad.abs().sum(-1) > 0).tolist() == [[1, 1, 3]]
    assert all(p.grad is None or not p.grad.any() for p in (rig.rot6d_static, rig.center_static, rig.log_focal))
    # param groups cover all parameters exactly once
    groups = rig.rotation_parameters() + rig.center_parameters() + rig.focal_parameters()
    assert len(groups) == 5 and {id(p) for p in groups} == {id(p) for p in rig.parameters()}
    torch.optim.Adam([{"params": rig.rotation_parameters(), "lr": 0.01}, {"params": rig.center_parameters()},
                      {"params": rig.focal_parameters()}])


def test_apply_world_transform_keeps_projections():
    g = torch.Generator().manual_seed(8)
    N, C, T = 2, 3, 4
    R, t = _poses(g, N, C, T)
    rig = CameraRig([False, True, False], R, t, _K(C))
    X = torch.randn(N, T, 10, 3, generator=g, dtype=F64) * 0.5 + torch.tensor([0, 0, 0.9], dtype=F64)
    dist = torch.tensor([0.05, -0.01, 0.001, 0.002, 0.0], dtype=F64)
    uv0, d0 = project(X[:, None], *rig(), rig.intrinsics()[:, :, None], dist)
    Rw = rot.random_rotation((N,), generator=g, dtype=F64)
    tw = torch.randn(N, 3, generator=g, dtype=F64)
    c_before = rig.centers_w()
    rig.apply_world_transform(Rw, tw)
    X2 = (Rw[:, None, None] @ X[..., None])[..., 0] + tw[:, None, None]
    uv1, d1 = project(X2[:, None], *rig(), rig.intrinsics()[:, :, None], dist)
    assert torch.allclose(uv0, uv1, atol=1e-8) and torch.allclose(d0, d1, atol=1e-10)
    assert torch.allclose(rig.centers_w(), (Rw[:, None, None] @ c_before[..., None])[..., 0] + tw[:, None, None, :],
                          atol=1e-12)
    assert not torch.allclose(uv0, project(X2[:, None], R, t, rig.intrinsics()[:, :, None], dist)[0], atol=1.0)
    with pytest.raises(ValueError, match="R must be"):
        rig.apply_world_transform(Rw[0], tw[0])


def test_set_from_reinitializes_in_place():
    g = torch.Generator().manual_seed(9)
    R, t = _poses(g, 2, 2, 6)
    rig = CameraRig([True, False], R, t, _K(2), refine_focal=True)
    ids = [id(p) for p in rig.parameters()]
    with torch.no_grad():
        rig.log_focal.fill_(0.1)
    R2, t2 = _poses(g, 2, 2, 6)
    R2[:, 1], t2[:, 1] = R2[:, 1, :1].expand(-1, 6, 3, 3).clone(), t2[:, 1, :1].expand(-1, 6, 3).clone()
    rig.set_from(R2, t2)
    assert [id(p) for p in rig.parameters()] == ids
    assert torch.allclose(rig()[0], R2, atol=1e-12) and torch.allclose(rig()[1], t2, atol=1e-12)
    assert torch.allclose(rig.log_focal, torch.full((2, 2), 0.1, dtype=F64))  # focal kept
    with pytest.raises(ValueError, match="poses must be"):
        rig.set_from(R2[:, :, :5], t2[:, :, :5])


def test_focal_refinement_changes_only_fx_fy():
    g = torch.Generator().manual_seed(10)
    R, t = _poses(g, 2, 3, 2)
    K = _K(3)
    K[:, 0, 1] = 0.5  # a skew, kept
    rig = CameraRig([False, True, False], R, t, K, refine_focal=True)
    assert rig.log_focal.shape == (2, 3) and rig.focal_parameters() == [rig.log_focal]
    assert torch.equal(rig.intrinsics(), K.expand(2, 3, 3, 3))
    with torch.no_grad():
        rig.log_focal.copy_(torch.tensor([[0.1, -0.2, 0.0], [0.3, 0.0, -0.5]], dtype=F64))
    K2 = rig.intrinsics()
    scale = torch.exp(rig.log_focal.detach())
    assert torch.allclose(K2[..., 0, 0], K[:, 0, 0] * scale) and torch.allclose(K2[..., 1, 1], K[:, 1, 1] * scale)
    mask = torch.ones(3, 3, dtype=torch.bool)
    mask[0, 0] = mask[1, 1] = False
    assert torch.equal(K2[..., mask], K.expand(2, 3, 3, 3)[..., mask])
    assert not torch.allclose(K2[0, 0], K2[1, 0])  # per problem
