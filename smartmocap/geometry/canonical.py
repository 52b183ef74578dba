"""The ground frame (docs/FORMATS.md): canonicalize a motion about the vertical axis.

World is Z-up with the ground at z = 0. The body's own frame is Y-up, facing +Z, left on +X,
so the body's forward in the world is the third column of its root orientation,
``R_root_w[..., :, 2]``. The canonical frame of a motion puts frame 0's root ground projection
at the origin and its forward direction (projected on the ground) on +Y. The transform is a
rotation about Z plus a translation in XY only, ``x_can = R @ x_w + t``: the ground stays the
ground and the root keeps its height.

Degenerate forward (the body's +Z within ~0.06 degrees of vertical, e.g. lying face-up or
face-down): the body's Y (feet-to-head) axis is projected instead, with the sign that is
continuous with the nearby poses: ``-Y`` when forward points up (lying face-up: leaning back
from standing keeps forward's ground direction, which is the feet's side), ``+Y`` when forward
points down (face-down: the head's side). That is ``-sign(forward_z) * Y``.

Broadcasting: a transform ``R (..., 3, 3)``, ``t (..., 3)`` applies to points/rotations with
MORE leading dims, aligned on the LEFT: ``R (B, 3, 3)`` transforms ``points (B, T, J, 3)``.
"""

from __future__ import annotations

import torch
from torch import Tensor

_DEGENERATE = 1e-3  # |forward_xy| below this: forward is (nearly) vertical


def _normalize_xy(v: Tensor) -> tuple[Tensor, Tensor]:
    """Ground projection of ``v (..., 3)``, normalized, and its norm before normalizing."""
    v_xy = torch.cat([v[..., :2], torch.zeros_like(v[..., 2:])], -1)
    n = v_xy.norm(dim=-1, keepdim=True)
    return v_xy / n.clamp_min(1e-12), n[..., 0]


def forward_direction(R_root_w: Tensor) -> Tensor:
    """Unit ground direction the body faces. ``(..., 3, 3) -> (..., 3)`` with z = 0.

    The body's +Z axis projected on the ground; when that is (nearly) vertical, the body's
    ``-sign(forward_z) * Y`` axis projected (see the module docstring).
    """
    fwd = R_root_w[..., :, 2]
    up = R_root_w[..., :, 1]
    d, n = _normalize_xy(fwd)
    sign = torch.where(fwd[..., 2:] > 0, -torch.ones_like(fwd[..., 2:]), torch.ones_like(fwd[..., 2:]))
    d_alt, _ = _normalize_xy(sign * up)
    return torch.where((n < _DEGENERATE)[..., None], d_alt, d)


def transform_from_forward(forward_w: Tensor, root_w: Tensor) -> tuple[Tensor, Tensor]:
    """Canonical transform from a ground direction and a root position.

    ``forward_w (..., 3)`` (only x, y used; need not be unit), ``root_w (..., 3)`` ->
    ``R (..., 3, 3)`` about Z mapping forward to +Y, ``t (..., 3)`` with ``t_z = 0`` mapping
    the root's ground projection to the origin.
    """
    d, _ = _normalize_xy(forward_w)
    dx, dy = d[..., 0], d[..., 1]
    o, i = torch.zeros_like(dx), torch.ones_like(dx)
    # rows: world direction that becomes +X (d rotated by -90 deg), +Y (d), +Z.
    R = torch.stack([dy, -dx, o, dx, dy, o, o, o, i], -1).reshape(dx.shape + (3, 3))
    root_rot = (R @ root_w[..., None])[..., 0]
    t = torch.cat([-root_rot[..., :2], torch.zeros_like(root_rot[..., 2:])], -1)
    return R, t


def canonical_transform(R_root_w: Tensor, root_w: Tensor) -> tuple[Tensor, Tensor]:
    """``R_root_w (..., 3, 3)``, ``root_w (..., 3)`` -> ``R (..., 3, 3)``, ``t (..., 3)``.

    ``x_can = R @ x_w + t`` puts the root at ``(0, 0, root_z)`` and its forward on +Y; ``R`` is a
    proper rotation about Z and ``t_z = 0``.
    """
    return transform_from_forward(forward_direction(R_root_w), root_w)


def _expand_left(A: Tensor, n_core: int, target_ndim: int) -> Tensor:
    """Insert singleton axes after ``A``'s leading dims so it has ``target_ndim`` dims."""
    extra = target_ndim - A.dim()
    if extra <= 0:
        return A
    lead = A.shape[: A.dim() - n_core]
    return A.reshape(lead + (1,) * extra + A.shape[A.dim() - n_core:])


def apply_transform(R: Tensor, t: Tensor, points: Tensor) -> Tensor:
    """``R @ p + t``. ``R (..., 3, 3)``, ``t (..., 3)``, ``points (..., *, 3) -> (..., *, 3)``."""
    R = _expand_left(R, 2, points.dim() + 1)
    t = _expand_left(t, 1, points.dim())
    return (R @ points[..., None])[..., 0] + t


def apply_to_rotations(R: Tensor, R_w: Tensor) -> Tensor:
    """``R @ R_w``. ``R (..., 3, 3)``, ``R_w (..., *, 3, 3) -> (..., *, 3, 3)``."""
    return _expand_left(R, 2, R_w.dim()) @ R_w


def forward_from_hips(joints_w: Tensor, left_hip: int = 1, right_hip: int = 2) -> Tensor:
    """Ground forward from the hip joints (SMPL order by default), for motions without rotations.

    ``joints_w (..., J, 3) -> (..., 3)``: ``unit(left_hip - right_hip) x up_w`` projected (the
    body's left is its +X, so forward = left x up).
    """
    left = joints_w[..., left_hip, :] - joints_w[..., right_hip, :]
    up = torch.zeros_like(left)
    up[..., 2] = 1.0
    return _normalize_xy(torch.cross(left, up, dim=-1))[0]


def canonicalize_motion(joints_w: Tensor, R_global_w: Tensor | None, root_index: int = 0
                        ) -> tuple[Tensor, Tensor | None, tuple[Tensor, Tensor]]:
    """Express a motion window in the canonical frame of its first frame.

    ``joints_w (..., T, J, 3)``, ``R_global_w (..., T, J, 3, 3) | None`` -> ``joints_can``,
    ``R_global_can`` (None when not given), ``(R (..., 3, 3), t (..., 3))``. Frame 0's root
    (joint ``root_index``) orientation defines forward; without rotations, forward comes from
    the hips (:func:`forward_from_hips`, SMPL joint order).
    """
    if joints_w.dim() < 3 or joints_w.shape[-1] != 3:
        raise ValueError(f"joints_w must be (..., T, J, 3); got {tuple(joints_w.shape)}")
    root0 = joints_w[..., 0, root_index, :]
    if R_global_w is None:
        R, t = transform_from_forward(forward_from_hips(joints_w[..., 0, :, :]), root0)
        return apply_transform(R, t, joints_w), None, (R, t)
    if R_global_w.shape[:-2] != joints_w.shape[:-1] or R_global_w.shape[-2:] != (3, 3):
        raise ValueError(f"R_global_w {tuple(R_global_w.shape)} does not match joints_w "
                         f"{tuple(joints_w.shape)}; expected (..., T, J, 3, 3)")
    R, t = canonical_transform(R_global_w[..., 0, root_index, :, :], root0)
    return apply_transform(R, t, joints_w), apply_to_rotations(R, R_global_w), (R, t)
