import math

import cv2
import numpy as np
import pytest
import torch

from smartmocap.geometry import cameras as cam
from smartmocap.geometry import rotations as rot

F64 = torch.float64


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_project_hand_computed_simple_camera():
    # camera at world (0, -5, 1) looking along world +Y: x_cam = X, y_cam = -Z, z_cam = Y.
    R = torch.tensor([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=F64)
    t = cam.pose_from_center(R, torch.tensor([0.0, -5.0, 1.0], dtype=F64))
    K = cam.intrinsics(1000.0, 900.0, 640.0, 360.0, dtype=F64)
    pts = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 2.0], [-0.5, 5.0, 0.0]], dtype=F64)
    uv, depth = cam.project(pts, R, t, K)
    # camera-frame points: (0,0,5), (1,-1,5), (-0.5,1,10)
    expected = torch.tensor([[640.0, 360.0], [640.0 + 200.0, 360.0 - 180.0],
                             [640.0 - 50.0, 360.0 + 90.0]], dtype=F64)
    assert torch.allclose(uv, expected, atol=1e-9)
    assert torch.allclose(depth, torch.tensor([5.0, 5.0, 10.0], dtype=F64))
    assert torch.allclose(cam.world_to_camera(pts, R, t)[1], torch.tensor([1.0, -1.0, 5.0], dtype=F64))


@pytest.mark.parametrize("dist", [None, [-0.28, 0.09, 1.5e-3, -8e-4, -0.015]])
def test_project_matches_opencv(dist):
    g = _gen(3)
    R = rot.random_rotation((), generator=g, dtype=F64)
    t = torch.tensor([0.1, -0.2, 6.0], dtype=F64)
    K = torch.tensor([[1450.0, 0.0, 955.0], [0.0, 1440.0, 530.0], [0.0, 0.0, 1.0]], dtype=F64)
    # points in front of the camera: sample in camera space, map back to the world
    p_c = torch.rand((50, 3), generator=g, dtype=F64) * torch.tensor([4.0, 3.0, 4.0], dtype=F64) \
        - torch.tensor([2.0, 1.5, -3.0], dtype=F64)
    pts_w = (p_c - t) @ R  # R^T (p_c - t)
    d = None if dist is None else torch.tensor(dist, dtype=F64)
    uv, depth = cam.project(pts_w, R, t, K, d)
    rvec, _ = cv2.Rodrigues(R.numpy())
    uv_cv, _ = cv2.projectPoints(pts_w.numpy(), rvec, t.numpy(), K.numpy(),
                                 None if dist is None else np.asarray(dist, np.float64))
    assert np.abs(uv.numpy() - uv_cv[:, 0]).max() < 1e-6
    assert torch.allclose(depth, p_c[:, 2], atol=1e-12)


def test_project_broadcasts_cameras_and_frames():
    g = _gen(4)
    C, T, N = 2, 3, 5
    R = rot.random_rotation((C, T), generator=g, dtype=F64)
    t = torch.randn((C, T, 3), generator=g, dtype=F64) + torch.tensor([0, 0, 10.0], dtype=F64)
    K = cam.intrinsics(torch.full((C, 1), 800.0, dtype=F64), 800.0, 320.0, 240.0).expand(C, T, 3, 3)
    dist = torch.tensor([[0.1, 0, 0, 0, 0], [-0.1, 0.01, 0, 0, 0]], dtype=F64)[:, None]  # (C,1,5)
    pts = torch.randn((C, T, N, 3), generator=g, dtype=F64)
    uv, depth = cam.project(pts, R, t, K, dist)
    assert uv.shape == (C, T, N, 2) and depth.shape == (C, T, N)
    uv11, _ = cam.project(pts[1, 1], R[1, 1], t[1, 1], K[1, 1], dist[1, 0])
    assert torch.allclose(uv[1, 1], uv11)


def test_depth_behind_camera_is_true_and_pixels_finite():
    R = torch.eye(3, dtype=F64)
    t = torch.zeros(3, dtype=F64)
    K = cam.intrinsics(500.0, 500.0, 320.0, 240.0, dtype=F64)
    pts = torch.tensor([[0.1, 0.1, -2.0], [0.1, 0.1, 0.0], [0.1, 0.1, 2.0]], dtype=F64)
    uv, depth = cam.project(pts, R, t, K)
    assert torch.equal(depth, torch.tensor([-2.0, 0.0, 2.0], dtype=F64))
    assert torch.isfinite(uv).all()


def test_distort_known_value():
    xy = torch.tensor([0.3, -0.2], dtype=F64)
    d = torch.tensor([0.1, 0.01, 0.001, 0.002, 0.0005], dtype=F64)
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    radial = 1 + 0.1 * r2 + 0.01 * r2**2 + 0.0005 * r2**3
    xd = x * radial + 2 * 0.001 * x * y + 0.002 * (r2 + 2 * x * x)
    yd = y * radial + 0.001 * (r2 + 2 * y * y) + 2 * 0.002 * x * y
    assert torch.allclose(cam.distort_normalized(xy, d), torch.tensor([xd, yd], dtype=F64), atol=1e-15)
    # four coefficients mean k3 = 0
    assert torch.allclose(cam.distort_normalized(xy, d[:4]), cam.distort_normalized(xy, torch.cat([d[:4], d.new_zeros(1)])))
    with pytest.raises(ValueError, match="4 or 5 coefficients"):
        cam.distort_normalized(xy, d[:3])


def test_undistort_inverts_distort():
    g = _gen(5)
    K = torch.tensor([[1200.0, 0.0, 960.0], [0.0, 1210.0, 540.0], [0.0, 0.0, 1.0]], dtype=F64)
    dist = torch.tensor([-0.25, 0.08, 1e-3, -5e-4, -0.01], dtype=F64)
    # undistorted pixels over most of a 1920x1080 image
    uv = torch.rand((200, 2), generator=g, dtype=F64) * torch.tensor([1700.0, 950.0], dtype=F64) \
        + torch.tensor([110.0, 65.0], dtype=F64)
    xy = (uv - K[:2, 2]) / torch.stack([K[0, 0], K[1, 1]])
    uv_d = cam.distort_normalized(xy, dist) * torch.stack([K[0, 0], K[1, 1]]) + K[:2, 2]
    uv_back = cam.undistort_pixels(uv_d, K, dist)
    assert (uv_back - uv).abs().max() < 1e-8
    # agrees with OpenCV's iterative undistortion run to convergence (P = K keeps pixel units)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    uv_cv = cv2.undistortPoints(uv_d.numpy()[:, None], K.numpy(), dist.numpy(), R=None, P=K.numpy(),
                                criteria=crit)[:, 0]
    assert np.abs(uv_back.numpy() - uv_cv).max() < 1e-6
    assert torch.equal(cam.undistort_pixels(uv_d, K, None), uv_d)


def test_look_at_target_on_axis_and_up_is_image_up():
    g = _gen(6)
    center = torch.randn((10, 3), generator=g, dtype=F64) * 4 + torch.tensor([0, 0, 2.0], dtype=F64)
    target = torch.randn((10, 3), generator=g, dtype=F64)
    R, t = cam.look_at(center, target)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=F64).expand(10, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(10, dtype=F64))
    K = cam.intrinsics(1000.0, 1000.0, 500.0, 400.0, dtype=F64)
    uv, depth = cam.project(target[:, None], R, t, K)
    assert torch.allclose(uv[:, 0], torch.tensor([500.0, 400.0], dtype=F64).expand(10, 2), atol=1e-8)
    assert (depth > 0).all()
    # a point above the target appears higher in the image (smaller v), same column
    uv_up, _ = cam.project((target + torch.tensor([0, 0, 0.1], dtype=F64))[:, None], R, t, K)
    assert (uv_up[:, 0, 1] < 400.0).all()
    assert torch.allclose(uv_up[:, 0, 0], torch.full((10,), 500.0, dtype=F64), atol=1e-8)
    assert torch.allclose(cam.camera_center(R, t), center, atol=1e-12)


def test_look_at_straight_down_is_valid():
    R, t = cam.look_at(torch.tensor([0.0, 0.0, 5.0]), torch.zeros(3))
    assert torch.isfinite(R).all()
    assert torch.allclose(R @ R.T, torch.eye(3), atol=1e-6)
    assert torch.allclose(R[2], torch.tensor([0.0, 0.0, -1.0]))
    assert torch.allclose(cam.camera_center(R, t), torch.tensor([0.0, 0.0, 5.0]), atol=1e-6)


def test_camera_center_round_trip():
    g = _gen(7)
    R = rot.random_rotation((4, 2), generator=g, dtype=F64)
    c = torch.randn((4, 2, 3), generator=g, dtype=F64)
    t = cam.pose_from_center(R, c)
    assert torch.allclose(cam.camera_center(R, t), c, atol=1e-12)
    # the centre maps to the camera origin
    assert torch.allclose(cam.world_to_camera(c[..., None, :], R, t), torch.zeros(4, 2, 1, 3, dtype=F64), atol=1e-12)


def test_intrinsics_from_fov():
    K = cam.intrinsics_from_fov(90.0, (640, 480))
    assert K.shape == (3, 3)
    assert torch.allclose(K, torch.tensor([[320.0, 0, 319.5], [0, 320.0, 239.5], [0, 0, 1]]))
    # the left image border at depth 1 is at x = -tan(45 deg)
    assert math.isclose(float(K[0, 0]) * math.tan(math.radians(45.0)), 320.0, rel_tol=1e-6)
    with pytest.raises(ValueError, match="field of view"):
        cam.intrinsics_from_fov(180.0, (640, 480))


def test_gradients_flow_through_projection():
    g = _gen(8)
    aa = (torch.randn(3, generator=g, dtype=F64) * 0.2).requires_grad_()
    t = torch.tensor([0.0, 0.0, 5.0], dtype=F64, requires_grad=True)
    K = cam.intrinsics(800.0, 800.0, 320.0, 240.0, dtype=F64).requires_grad_()
    dist = torch.tensor([-0.1, 0.01, 0.0, 0.0, 0.0], dtype=F64, requires_grad=True)
    pts = torch.randn((7, 3), generator=g, dtype=F64, requires_grad=True)
    uv, _ = cam.project(pts, rot.axis_angle_to_matrix(aa), t, K, dist)
    uv.square().sum().backward()
    for p in (aa, t, K, dist, pts):
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
    assert torch.autograd.gradcheck(
        lambda p, tt: cam.project(p, rot.axis_angle_to_matrix(aa.detach()), tt, K.detach(), dist.detach())[0],
        (pts.detach().requires_grad_(), t.detach().requires_grad_()))
