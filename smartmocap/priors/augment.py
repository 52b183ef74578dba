"""Left-right mirroring of training data (augmentation for small data sets).

The mirror is the reflection ``M = diag(-1, 1, 1)`` of the lateral axis, which is +X both in the
canonical world frame (forward +Y, Z up) and in the body's own frame (left +X), with the left
and right joints swapped. A rotation maps to ``M R M`` (still a proper rotation); in axis-angle
that is ``(a_x, -a_y, -a_z)``; a position maps to ``(-x, y, z)``. A canonical window stays
canonical (its frame-0 root stays on the origin, forward on +Y).
"""

from __future__ import annotations

import torch
from torch import Tensor

from smartmocap.body.skeleton import LEFT_RIGHT_PAIRS, NUM_BODY_JOINTS


def mirror_permutation(num_joints: int = NUM_BODY_JOINTS) -> list[int]:
    """Joint index permutation swapping left and right (first ``num_joints`` SMPL joints)."""
    perm = list(range(num_joints))
    for a, b in LEFT_RIGHT_PAIRS:
        if a < num_joints and b < num_joints:
            perm[a], perm[b] = b, a
    return perm


# signs of M R M on the 6D entries (r00, r01, r10, r11, r20, r21), then on the position
_FEATURE_SIGNS = (1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 1.0)


def mirror_features(x: Tensor) -> Tensor:
    """Mirror motion features. ``(..., T, 22, 9) -> (..., T, 22, 9)``."""
    signs = torch.tensor(_FEATURE_SIGNS, dtype=x.dtype, device=x.device)
    return (x * signs)[..., mirror_permutation(x.shape[-2]), :]


def mirror_body_pose(body_pose: Tensor) -> Tensor:
    """Mirror SMPL body poses (joints 1..21, axis-angle). ``(..., 21, 3) -> (..., 21, 3)``."""
    perm = [j - 1 for j in mirror_permutation(body_pose.shape[-2] + 1)[1:]]
    signs = torch.tensor((1.0, -1.0, -1.0), dtype=body_pose.dtype, device=body_pose.device)
    return (body_pose * signs)[..., perm, :]


def random_mirror(x: Tensor, generator: torch.Generator | None, mirror_fn, p: float = 0.5) -> Tensor:
    """Mirror each item of the batch ``x (B, ...)`` with probability ``p``."""
    flip = torch.rand(x.shape[0], generator=generator, device=x.device) < p
    view = flip.reshape((-1,) + (1,) * (x.dim() - 1))
    return torch.where(view, mirror_fn(x), x)
