"""Rotation conversions: one function per conversion, any leading batch dims.

Conventions (pinned by ``tests/test_rotations.py``):

- Rotation matrices act on column vectors: ``x' = R @ x``.
- Axis-angle is a 3-vector ``angle * unit_axis`` (SMPL/AMASS native), right-handed.
- Quaternions are ``(w, x, y, z)``, scalar first; returned with ``w >= 0``.
- The 6D representation (Zhou et al. 2019) is the **first two columns** of the matrix,
  laid out as the (3, 2) block ``R[..., :, :2]`` flattened row-major:
  ``(r00, r01, r10, r11, r20, r21)``. This is VPoser's layout (its decoder output is viewed
  as ``(-1, 3, 2)``), so VPoser weights map onto our pose prior without a permutation.
  ``rot6d_to_matrix`` runs Gram-Schmidt on the two columns.
- Euler angles follow the BVH convention: channel order ``"ZXY"`` means
  ``R = Rz(a0) @ Rx(a1) @ Ry(a2)`` (intrinsic rotations applied in the listed order).

Shapes: ``(..., 3)`` axis-angle, ``(..., 4)`` quaternion, ``(..., 6)`` 6D, ``(..., 3, 3)`` matrix.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

_SMALL = 1e-8


def skew(v: Tensor) -> Tensor:
    """Cross-product matrix. ``(..., 3) -> (..., 3, 3)`` with ``skew(a) @ b == a x b``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape[:-1] + (3, 3))


def axis_angle_to_matrix(aa: Tensor) -> Tensor:
    """Rodrigues' formula, smooth (and differentiable) at zero. ``(..., 3) -> (..., 3, 3)``."""
    theta2 = (aa * aa).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    small = theta2 < _SMALL
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    k = skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def matrix_to_quaternion(R: Tensor) -> Tensor:
    """``(..., 3, 3) -> (..., 4)`` (w, x, y, z), w >= 0. Numerically stable branch choice."""
    m = R
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate squared magnitudes (4w^2, 4x^2, 4y^2, 4z^2).
    q_abs2 = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    q_abs = q_abs2.clamp_min(1e-12).sqrt()  # not 0: the gradient of sqrt at 0 is NaN
    # Each row: the quaternion scaled by 4*(its largest component), computed from one branch.
    cand = torch.stack(
        [
            torch.stack([q_abs2[..., 0], m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], q_abs2[..., 1], m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1], q_abs2[..., 2], m[..., 2, 1] + m[..., 1, 2]], -1),
            torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] + m[..., 1, 2], q_abs2[..., 3]], -1),
        ],
        -2,
    )  # (..., 4, 4)
    cand = cand / (2.0 * q_abs[..., None].clamp_min(0.1))
    best = q_abs.argmax(-1)  # (...,)
    q = torch.gather(cand, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(q: Tensor) -> Tensor:
    """``(..., 4)`` (w, x, y, z), any norm > 0 ``-> (..., 3, 3)``."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    R = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        -1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def quaternion_to_axis_angle(q: Tensor) -> Tensor:
    """``(..., 4) -> (..., 3)`` with angle in [0, pi]."""
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., :1], q[..., 1:]
    n = v.norm(dim=-1, keepdim=True)
    small = n < 1e-6
    n_safe = torch.where(small, torch.ones_like(n), n)
    scale = torch.where(small, 2.0 / w.clamp_min(1e-6), 2.0 * torch.atan2(n, w) / n_safe)
    return v * scale


def axis_angle_to_quaternion(aa: Tensor) -> Tensor:
    """``(..., 3) -> (..., 4)``."""
    theta2 = (aa * aa).sum(-1, keepdim=True)
    small = theta2 < _SMALL
    theta = torch.where(small, torch.ones_like(theta2), theta2).sqrt()
    half_sinc = torch.where(small, 0.5 - theta2 / 48.0, torch.sin(theta / 2) / theta)
    w = torch.where(small, 1.0 - theta2 / 8.0, torch.cos(theta / 2))
    return torch.cat([w, aa * half_sinc], -1)


def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """``(..., 3, 3) -> (..., 3)``, angle in [0, pi]."""
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def matrix_to_rot6d(R: Tensor) -> Tensor:
    """First two columns, row-major ``(r00, r01, r10, r11, r20, r21)``. ``(..., 3, 3) -> (..., 6)``."""
    return R[..., :, :2].reshape(R.shape[:-2] + (6,))


def rot6d_to_matrix(d6: Tensor) -> Tensor:
    """Gram-Schmidt on the two columns of the (3, 2) block. ``(..., 6) -> (..., 3, 3)``."""
    m = d6.reshape(d6.shape[:-1] + (3, 2))
    a1, a2 = m[..., 0], m[..., 1]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def axis_angle_to_rot6d(aa: Tensor) -> Tensor:
    """``(..., 3) -> (..., 6)``."""
    return matrix_to_rot6d(axis_angle_to_matrix(aa))


def rot6d_to_axis_angle(d6: Tensor) -> Tensor:
    """``(..., 6) -> (..., 3)``."""
    return matrix_to_axis_angle(rot6d_to_matrix(d6))


def _elementary(axis: str, angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, i = torch.zeros_like(angle), torch.ones_like(angle)
    if axis == "X":
        flat = [i, o, o, o, c, -s, o, s, c]
    elif axis == "Y":
        flat = [c, o, s, o, i, o, -s, o, c]
    elif axis == "Z":
        flat = [c, -s, o, s, c, o, o, o, i]
    else:
        raise ValueError(f"unknown rotation axis {axis!r}; expected X, Y or Z")
    return torch.stack(flat, -1).reshape(angle.shape + (3, 3))


def euler_to_matrix(angles: Tensor, order: str, degrees: bool = False) -> Tensor:
    """Intrinsic Euler angles (BVH channel order). ``(..., 3) -> (..., 3, 3)``.

    ``order="ZXY"`` gives ``Rz(angles[..., 0]) @ Rx(angles[..., 1]) @ Ry(angles[..., 2])``.
    """
    order = order.upper()
    if len(order) != 3 or set(order) - set("XYZ"):
        raise ValueError(f"Euler order must be three of X, Y, Z (got {order!r})")
    if degrees:
        angles = angles * (math.pi / 180.0)
    R = _elementary(order[0], angles[..., 0])
    for k in (1, 2):
        R = R @ _elementary(order[k], angles[..., k])
    return R


def matrix_to_euler(R: Tensor, order: str, degrees: bool = False) -> Tensor:
    """Inverse of :func:`euler_to_matrix` for Tait-Bryan orders (all three axes distinct)."""
    order = order.upper()
    if len(order) != 3 or len(set(order)) != 3 or set(order) - set("XYZ"):
        raise ValueError(f"matrix_to_euler needs three distinct axes (got {order!r})")
    i, j, k = ("XYZ".index(a) for a in order)
    # sign of the permutation (i, j, k): +1 for cyclic XYZ order.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # R = R_i(a) R_j(b) R_k(c); R[i, k] = sign * sin(b).
    sb = (sign * R[..., i, k]).clamp(-1.0, 1.0)
    b = torch.asin(sb)
    a = torch.atan2(-sign * R[..., j, k], R[..., k, k])
    c = torch.atan2(-sign * R[..., i, j], R[..., i, i])
    out = torch.stack([a, b, c], -1)
    return out * (180.0 / math.pi) if degrees else out


def rotation_about_z(angle: Tensor) -> Tensor:
    """Rotation about the world up axis. ``(...,) -> (..., 3, 3)``."""
    return _elementary("Z", angle)


def geodesic_angle(R1: Tensor, R2: Tensor) -> Tensor:
    """Angle (rad, in [0, pi]) of ``R1^T R2``. ``(..., 3, 3), (..., 3, 3) -> (...,)``."""
    rel = R1.transpose(-1, -2) @ R2
    return matrix_to_axis_angle(rel).norm(dim=-1)


def random_rotation(shape: tuple[int, ...], generator: torch.Generator | None = None,
                    dtype: torch.dtype = torch.float32) -> Tensor:
    """Uniform random rotations from normalized Gaussian quaternions. ``-> shape + (3, 3)``."""
    q = torch.randn(shape + (4,), generator=generator, dtype=dtype)
    return quaternion_to_matrix(q)


def project_to_so3(M: Tensor) -> Tensor:
    """Nearest rotation (Frobenius norm) of each matrix. ``(..., 3, 3) -> (..., 3, 3)``.

    ``U diag(1, 1, det(U V^T)) V^T`` from the SVD ``M = U S V^T``; computed in float64.
    """
    U, _, Vh = torch.linalg.svd(M.double())
    d = torch.linalg.det(U @ Vh)
    D = torch.ones(d.shape + (3,), dtype=torch.float64, device=M.device)
    D[..., 2] = d
    return ((U * D[..., None, :]) @ Vh).to(M.dtype)


def quaternion_slerp(q0: Tensor, q1: Tensor, a: Tensor) -> Tensor:
    """Spherical linear interpolation along the short arc, unit quaternions out.
    ``(..., 4), (..., 4), (..., 1) -> (..., 4)`` (``a = 0`` gives ``q0``, ``a = 1`` gives ``±q1``)."""
    d = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(d < 0, -q1, q1)
    d = d.abs().clamp(max=1.0)
    theta = torch.acos(d)
    s = torch.sin(theta)
    small = s < 1e-6
    s_safe = torch.where(small, torch.ones_like(s), s)
    w0 = torch.where(small, 1 - a, torch.sin((1 - a) * theta) / s_safe)
    w1 = torch.where(small, a, torch.sin(a * theta) / s_safe)
    q = w0 * q0 + w1 * q1
    return q / q.norm(dim=-1, keepdim=True)


def slerp_matrices(R: Tensor, t: Tensor) -> Tensor:
    """Rotations ``R (T, ..., 3, 3)`` sampled at fractional indices ``t (n,)`` of their first axis
    -> ``(n, ..., 3, 3)``: spherical linear interpolation between the two neighbouring samples
    (shortest arc; ``t`` clamped to ``[0, T - 1]``)."""
    T = R.shape[0]
    t = t.to(R.dtype).clamp(0, T - 1)
    i0 = t.floor().long().clamp(max=T - 1)
    i1 = (i0 + 1).clamp(max=T - 1)
    a = (t - i0.to(t.dtype)).reshape((-1,) + (1,) * (R.dim() - 2))  # (n, 1.., 1) for the quaternions
    return quaternion_to_matrix(quaternion_slerp(matrix_to_quaternion(R[i0]), matrix_to_quaternion(R[i1]), a))
