import math

import pytest
import torch

from smartmocap.geometry import rotations as rot


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_rot6d_is_first_two_columns_row_major():
    R = rot.euler_to_matrix(torch.tensor([0.3, -0.7, 1.1], dtype=torch.float64), "ZXY")
    d6 = rot.matrix_to_rot6d(R)
    expected = torch.stack([R[0, 0], R[0, 1], R[1, 0], R[1, 1], R[2, 0], R[2, 1]])
    assert torch.equal(d6, expected)
    # the two columns are recoverable from the 6D vector as a (3, 2) block
    assert torch.equal(d6.reshape(3, 2), R[:, :2])
    assert torch.allclose(rot.rot6d_to_matrix(d6), R, atol=1e-12)


def test_rot6d_gram_schmidt_of_unnormalized_input():
    d6 = torch.tensor([2.0, 1.0, 0.0, 3.0, 0.0, 0.0], dtype=torch.float64)  # cols (2,0,0), (1,3,0)
    R = rot.rot6d_to_matrix(d6)
    assert torch.allclose(R, torch.eye(3, dtype=torch.float64))


def test_round_trips_any_batch_dims():
    R = rot.random_rotation((4, 3, 5), generator=_gen(1), dtype=torch.float64)
    assert R.shape == (4, 3, 5, 3, 3)
    assert torch.allclose(rot.axis_angle_to_matrix(rot.matrix_to_axis_angle(R)), R, atol=1e-10)
    assert torch.allclose(rot.quaternion_to_matrix(rot.matrix_to_quaternion(R)), R, atol=1e-10)
    assert torch.allclose(rot.rot6d_to_matrix(rot.matrix_to_rot6d(R)), R, atol=1e-10)
    aa = rot.matrix_to_axis_angle(R)
    assert torch.allclose(rot.quaternion_to_axis_angle(rot.axis_angle_to_quaternion(aa)), aa, atol=1e-9)


def test_axis_angle_known_values_and_near_pi():
    aa = torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64)
    R = rot.axis_angle_to_matrix(aa)
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
                          torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-12)
    near_pi = torch.tensor([math.pi - 1e-7, 0.0, 0.0], dtype=torch.float64)
    back = rot.matrix_to_axis_angle(rot.axis_angle_to_matrix(near_pi))
    assert torch.allclose(rot.axis_angle_to_matrix(back), rot.axis_angle_to_matrix(near_pi), atol=1e-9)


def test_gradients_finite_at_zero_and_correct():
    aa = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R = rot.axis_angle_to_matrix(aa)
    R.sum().backward()
    assert torch.isfinite(aa.grad).all()
    # d/d(aa) of R at zero is the skew generator: R ~ I + skew(aa)
    x = torch.randn(3, dtype=torch.float64, generator=_gen(2)) * 0.3
    assert torch.autograd.gradcheck(rot.axis_angle_to_matrix, (x.requires_grad_(),))
    y = torch.randn(6, dtype=torch.float64, generator=_gen(3)).requires_grad_()
    assert torch.autograd.gradcheck(rot.rot6d_to_matrix, (y,))


def test_euler_bvh_order_and_inverse():
    a = torch.tensor([0.2, -0.4, 0.9], dtype=torch.float64)
    R = rot.euler_to_matrix(a, "ZXY")
    Rz = rot.euler_to_matrix(torch.tensor([0.2, 0, 0], dtype=torch.float64), "ZXY")
    Rx = rot.euler_to_matrix(torch.tensor([-0.4, 0, 0], dtype=torch.float64), "XYZ")
    Ry = rot.euler_to_matrix(torch.tensor([0.9, 0, 0], dtype=torch.float64), "YXZ")
    assert torch.allclose(R, Rz @ Rx @ Ry, atol=1e-12)
    for order in ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]:
        assert torch.allclose(rot.matrix_to_euler(rot.euler_to_matrix(a, order), order), a, atol=1e-10)
    deg = rot.euler_to_matrix(torch.tensor([90.0, 0, 0]), "ZXY", degrees=True)
    assert torch.allclose(deg, rot.rotation_about_z(torch.tensor(math.pi / 2)), atol=1e-6)
    with pytest.raises(ValueError, match="Euler order"):
        rot.euler_to_matrix(a, "XQZ")


def test_geodesic_angle():
    R1 = rot.random_rotation((10,), generator=_gen(4), dtype=torch.float64)
    ang = torch.linspace(0.0, 3.0, 10, dtype=torch.float64)
    R2 = R1 @ rot.rotation_about_z(ang)
    assert torch.allclose(rot.geodesic_angle(R1, R2), ang, atol=1e-7)


def test_slerp_matrices_interpolates_along_the_shortest_arc():
    from smartmocap.geometry.rotations import rotation_about_z, slerp_matrices

    angles = torch.tensor([0.0, 1.0, 3.0], dtype=torch.float64)
    R = rotation_about_z(angles)  # (3, 3, 3)
    out = slerp_matrices(R, torch.tensor([0.0, 0.5, 1.0, 1.25, 2.0, 5.0], dtype=torch.float64))
    expect = rotation_about_z(torch.tensor([0.0, 0.5, 1.0, 1.5, 3.0, 3.0], dtype=torch.float64))  # clamped at the end
    assert torch.allclose(out, expect, atol=1e-9)
    # across the +-pi seam: 3.0 rad to -3.0 rad passes through pi, not through 0
    R2 = rotation_about_z(torch.tensor([3.0, -3.0], dtype=torch.float64))
    mid = slerp_matrices(R2, torch.tensor([0.5], dtype=torch.float64))
    assert torch.allclose(mid[0], rotation_about_z(torch.tensor(math.pi, dtype=torch.float64)), atol=1e-9)
    # extra batch axes: (T, J, 3, 3)
    Rb = torch.stack([R, R.flip(0)], 1)
    assert slerp_matrices(Rb, torch.tensor([0.5], dtype=torch.float64)).shape == (1, 2, 3, 3)


def test_quaternion_slerp_endpoints_midpoint_and_short_arc():
    from smartmocap.geometry.rotations import quaternion_slerp, rotation_about_z

    q0 = rot.matrix_to_quaternion(rotation_about_z(torch.tensor(0.0, dtype=torch.float64)))
    q1 = rot.matrix_to_quaternion(rotation_about_z(torch.tensor(math.pi / 2, dtype=torch.float64)))
    a = torch.tensor([[0.0], [0.5], [1.0]], dtype=torch.float64)
    q = quaternion_slerp(q0.expand(3, 4), q1.expand(3, 4), a)
    torch.testing.assert_close(q.norm(dim=-1), torch.ones(3, dtype=torch.float64))
    torch.testing.assert_close(q[0], q0)
    torch.testing.assert_close(q[2], q1)
    torch.testing.assert_close(rot.quaternion_to_matrix(q[1]), rotation_about_z(torch.tensor(math.pi / 4, dtype=torch.float64)))
    # -q1 is the same rotation: the short arc is taken, so the midpoint is the same
    torch.testing.assert_close(rot.quaternion_to_matrix(quaternion_slerp(q0, -q1, a[1])), rot.quaternion_to_matrix(q[1]))
