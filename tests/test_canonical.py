import math

import pytest
import torch

from smartmocap.geometry import canonical as can
from smartmocap.geometry import rotations as rot

F64 = torch.float64
# body frame (Y-up, facing +Z) -> Z-up world, body facing world +Y: body Y -> world Z, body Z -> world Y
BODY_TO_ZUP = torch.tensor([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]], dtype=F64)


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _random_motion(g, lead=(), T=6, J=5):
    """Roughly upright random motion in a Z-up world."""
    tilt = rot.axis_angle_to_matrix(torch.randn(lead + (T, J, 3), generator=g, dtype=F64) * 0.3)
    yaw = rot.rotation_about_z(torch.rand(lead + (T, J), generator=g, dtype=F64) * 2 * math.pi)
    R_global = yaw @ BODY_TO_ZUP @ tilt
    joints = torch.randn(lead + (T, J, 3), generator=g, dtype=F64) + torch.tensor([3.0, -2.0, 1.0], dtype=F64)
    return joints, R_global


def _rigid_about_z(g, lead=()):
    Rz = rot.rotation_about_z(torch.rand(lead, generator=g, dtype=F64) * 2 * math.pi)
    d = torch.randn(lead + (3,), generator=g, dtype=F64) * 5
    d[..., 2] = 0.0
    return Rz, d


def test_forward_of_known_orientations():
    # facing world +Y, then turned 90 deg left (about +Z) faces world -X
    assert torch.allclose(can.forward_direction(BODY_TO_ZUP), torch.tensor([0.0, 1.0, 0.0], dtype=F64))
    turned = rot.rotation_about_z(torch.tensor(math.pi / 2, dtype=F64)) @ BODY_TO_ZUP
    assert torch.allclose(can.forward_direction(turned), torch.tensor([-1.0, 0.0, 0.0], dtype=F64), atol=1e-12)
    # leaning forward 30 deg does not change the ground direction
    lean = turned @ rot.euler_to_matrix(torch.tensor([0.5, 0.0, 0.0], dtype=F64), "XYZ")
    assert torch.allclose(can.forward_direction(lean), torch.tensor([-1.0, 0.0, 0.0], dtype=F64), atol=1e-12)


@pytest.mark.parametrize("angle", [math.pi / 2, -math.pi / 2])
def test_degenerate_forward_is_continuous_with_leaning(angle):
    # rotate about the body's X axis: -pi/2 leans back (lying face-up), +pi/2 lies face-down
    def lying(a):
        return BODY_TO_ZUP @ rot.euler_to_matrix(torch.tensor([a, 0.0, 0.0], dtype=F64), "XYZ")
    exact = can.forward_direction(lying(angle))
    almost = can.forward_direction(lying(angle * 0.98))
    assert abs(float(lying(angle)[2, 2])) > 1 - 1e-12  # the body's +Z is vertical
    assert torch.allclose(exact, torch.tensor([0.0, 1.0, 0.0], dtype=F64), atol=1e-9)
    assert torch.allclose(exact, almost, atol=1e-9)


def test_frame0_root_at_origin_facing_plus_y():
    g = _gen(1)
    joints, R_global = _random_motion(g, lead=(3,))
    j_can, R_can, (R, t) = can.canonicalize_motion(joints, R_global)
    root0 = j_can[:, 0, 0]
    assert torch.allclose(root0[:, :2], torch.zeros(3, 2, dtype=F64), atol=1e-12)
    assert torch.allclose(root0[:, 2], joints[:, 0, 0, 2])  # height above ground kept
    assert torch.allclose(can.forward_direction(R_can[:, 0, 0]),
                          torch.tensor([0.0, 1.0, 0.0], dtype=F64).expand(3, 3), atol=1e-12)
    # proper rotation about Z, translation in XY only
    assert torch.allclose(torch.linalg.det(R), torch.ones(3, dtype=F64))
    assert torch.allclose(R[:, 2], torch.tensor([0.0, 0.0, 1.0], dtype=F64).expand(3, 3))
    assert torch.allclose(R[:, :, 2], torch.tensor([0.0, 0.0, 1.0], dtype=F64).expand(3, 3))
    assert torch.all(t[:, 2] == 0)
    # the whole window moves rigidly: distances and relative rotations are preserved
    assert torch.allclose(torch.cdist(j_can[0, 3], j_can[0, 3]), torch.cdist(joints[0, 3], joints[0, 3]))
    assert torch.allclose(R_can[1, 2, 3].T @ R_can[1, 4, 1], R_global[1, 2, 3].T @ R_global[1, 4, 1])


def test_invariant_to_ground_rotation_and_translation():
    g = _gen(2)
    joints, R_global = _random_motion(g, lead=(4,))
    Rz, d = _rigid_about_z(g, lead=(4,))
    joints2 = can.apply_transform(Rz, d, joints)
    R_global2 = can.apply_to_rotations(Rz, R_global)
    a = can.canonicalize_motion(joints, R_global)
    b = can.canonicalize_motion(joints2, R_global2)
    assert torch.allclose(a[0], b[0], atol=1e-10)
    assert torch.allclose(a[1], b[1], atol=1e-10)
    # a vertical shift is NOT removed (the ground stays fixed)
    c = can.canonicalize_motion(joints + torch.tensor([0.0, 0.0, 0.5], dtype=F64), R_global)
    assert torch.allclose(c[0] - a[0], torch.tensor([0.0, 0.0, 0.5], dtype=F64).expand_as(a[0]), atol=1e-12)


def test_transform_maps_root_and_forward():
    g = _gen(3)
    _, R_global = _random_motion(g, lead=(7,), T=1, J=1)
    R_root = R_global[:, 0, 0]
    root = torch.randn(7, 3, generator=g, dtype=F64)
    R, t = can.canonical_transform(R_root, root)
    assert torch.allclose(can.apply_transform(R, t, root), root * torch.tensor([0.0, 0.0, 1.0], dtype=F64), atol=1e-12)
    fwd = can.forward_direction(R_root)
    assert torch.allclose((R @ fwd[..., None])[..., 0], torch.tensor([0.0, 1.0, 0.0], dtype=F64).expand(7, 3), atol=1e-12)


def test_apply_transform_left_aligned_broadcast():
    g = _gen(4)
    Rz, d = _rigid_about_z(g, lead=(2,))
    pts = torch.randn(2, 5, 4, 3, generator=g, dtype=F64)
    out = can.apply_transform(Rz, d, pts)
    assert out.shape == pts.shape
    assert torch.allclose(out[1, 3, 2], Rz[1] @ pts[1, 3, 2] + d[1])
    Rs = rot.random_rotation((2, 5), generator=g, dtype=F64)
    assert torch.allclose(can.apply_to_rotations(Rz, Rs)[1, 4], Rz[1] @ Rs[1, 4])


def test_without_rotations_uses_hips():
    g = _gen(5)
    joints, R_global = _random_motion(g, T=3, J=4)
    # frame 0's root: turned and leaning forward (about its own X, so no roll); hips on its X
    R_global[0, 0] = rot.rotation_about_z(torch.tensor(2.0, dtype=F64)) @ BODY_TO_ZUP \
        @ rot.euler_to_matrix(torch.tensor([0.4, 0.0, 0.0], dtype=F64), "XYZ")
    left_w = R_global[0, 0, :, 0]
    joints[0, 1] = joints[0, 0] + 0.1 * left_w
    joints[0, 2] = joints[0, 0] - 0.1 * left_w
    with_rot = can.canonicalize_motion(joints, R_global)
    without = can.canonicalize_motion(joints, None)
    assert without[1] is None
    assert torch.allclose(with_rot[0], without[0], atol=1e-10)


def test_shape_errors():
    with pytest.raises(ValueError, match="does not match"):
        can.canonicalize_motion(torch.zeros(2, 3, 3), torch.zeros(2, 4, 3, 3))
