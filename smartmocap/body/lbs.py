"""Linear blend skinning (SMPL family) as pure tensor functions.

Conventions (shared by SMPL, SMPL+H and the stand-in; see ``skeleton.py``):

- Joints are ordered so that ``parents[j] < j``; the root has parent ``-1``.
- ``R_local[..., j]`` rotates joint ``j``'s children about joint ``j`` in its parent's frame;
  ``R_global[..., j] = R_global[..., parents[j]] @ R_local[..., j]``.
- Posed joints: ``J_posed[0] = J_rest[0]`` (the root rotates about itself) and
  ``J_posed[j] = J_posed[p] + R_global[p] @ (J_rest[j] - J_rest[p])``. A translation is added
  by the caller afterwards.
- Relative transforms ``A[..., j]`` (4x4) map a rest-pose point rigidly attached to joint ``j``
  to its posed position: ``A_j = [R_global_j, J_posed_j - R_global_j @ J_rest_j]``.
- Pose feature (SMPL's pose-blend input): ``(R_local[..., 1:, :, :] - I)`` flattened joint-major,
  ``(J - 1) * 9`` values (207 for SMPL's 24 joints).
- ``shapedirs`` is ``(V, 3, B)`` and ``posedirs`` is ``(V, 3, P)`` (SMPL's file layout).

Every function accepts any leading batch dims ``...`` on the per-sample inputs; model arrays
(``v_template``, ``shapedirs``, ``weights``, ...) have no batch dims.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor


def shape_blend(v_template: Tensor, shapedirs: Tensor, betas: Tensor) -> Tensor:
    """Rest-pose points of a shape: ``v_template + shapedirs . betas``.

    ``v_template (V, 3)``, ``shapedirs (V, 3, B)``, ``betas (..., B)`` -> ``(..., V, 3)``.
    """
    return v_template + torch.einsum("...b,vcb->...vc", betas, shapedirs)


def regress_joints(J_regressor: Tensor, vertices: Tensor) -> Tensor:
    """Joint locations from vertices. ``J_regressor (J, V)``, ``vertices (..., V, 3)`` -> ``(..., J, 3)``."""
    return torch.einsum("jv,...vc->...jc", J_regressor, vertices)


def pose_features(R_local: Tensor) -> Tensor:
    """SMPL pose-blend feature ``(R_local[1:] - I)`` flattened. ``(..., J, 3, 3)`` -> ``(..., (J-1)*9)``."""
    eye = torch.eye(3, dtype=R_local.dtype, device=R_local.device)
    rel = R_local[..., 1:, :, :] - eye
    return rel.reshape(R_local.shape[:-3] + (-1,))


def pose_blend(posedirs: Tensor, features: Tensor) -> Tensor:
    """Pose-corrective offsets. ``posedirs (V, 3, P)``, ``features (..., P)`` -> ``(..., V, 3)``.

    ``P`` may be smaller than ``posedirs.shape[-1]``: only the first ``P`` columns are used
    (the remaining joints are then taken to be at rest, whose feature is zero).
    """
    return torch.einsum("...p,vcp->...vc", features, posedirs[..., : features.shape[-1]])


def forward_kinematics(
    R_local: Tensor, joints_rest: Tensor, parents: Sequence[int]
) -> tuple[Tensor, Tensor, Tensor]:
    """Pose a skeleton.

    ``R_local (..., J, 3, 3)``, ``joints_rest (..., J, 3)``, ``parents`` length ``J`` (``parents[j] < j``)
    -> ``R_global (..., J, 3, 3)``, ``joints_posed (..., J, 3)``, ``A (..., J, 4, 4)`` relative transforms.
    Leading dims of ``R_local`` and ``joints_rest`` broadcast.
    """
    J = len(parents)
    lead = torch.broadcast_shapes(R_local.shape[:-3], joints_rest.shape[:-2])
    R_local = R_local.expand(lead + (J, 3, 3))
    joints_rest = joints_rest.expand(lead + (J, 3))
    Rg: list[Tensor] = []
    Jp: list[Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            Rg.append(R_local[..., j, :, :])
            Jp.append(joints_rest[..., j, :])
        else:
            bone = (joints_rest[..., j, :] - joints_rest[..., p, :])[..., None]
            Jp.append(Jp[p] + (Rg[p] @ bone)[..., 0])
            Rg.append(Rg[p] @ R_local[..., j, :, :])
    R_global = torch.stack(Rg, dim=-3)
    joints_posed = torch.stack(Jp, dim=-2)
    t = joints_posed - (R_global @ joints_rest[..., None])[..., 0]
    top = torch.cat([R_global, t[..., None]], dim=-1)  # (..., J, 3, 4)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1.0
    A = torch.cat([top, bottom], dim=-2)
    return R_global, joints_posed, A


def skin(points_rest: Tensor, weights: Tensor, A: Tensor) -> Tensor:
    """Linear blend skinning. ``points_rest (..., V, 3)``, ``weights (V, J)``, ``A (..., J, 4, 4)`` -> ``(..., V, 3)``."""
    T = torch.einsum("vj,...jab->...vab", weights, A[..., :3, :])  # (..., V, 3, 4)
    return (T[..., :3] @ points_rest[..., None])[..., 0] + T[..., 3]
