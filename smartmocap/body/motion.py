"""The motion-prior representation x (docs/FORMATS.md section 6).

Per frame and body joint, 9 numbers: the 6D of the joint's GLOBAL orientation
(:func:`smartmocap.geometry.rotations.matrix_to_rot6d`, first two columns) followed by the
joint's 3D position. ``x (..., T, 22, 9)``; the prior sees it flattened joint-major,
``(..., T, 198)`` with index ``9 * joint + feature``. Positions come from the body model with
the mean shape (betas = 0) and the window is canonicalized at its first frame
(:mod:`smartmocap.geometry.canonical`).

For fitting, :func:`window_features` gives the features of every window of a whole sequence
``(..., N, window, 22, 9)``, each window canonicalized at its own first frame exactly as the
prior's training windows are (:class:`smartmocap.data.windows.MotionWindowDataset`), from strided
views of the sequence (no loop over windows).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from smartmocap.body.skeleton import NUM_BODY_JOINTS
from smartmocap.geometry.canonical import canonical_transform, canonicalize_motion
from smartmocap.geometry.rotations import matrix_to_rot6d, rot6d_to_matrix

FEATURES_PER_JOINT = 9


def global_rotations(R_local: Tensor, parents: Sequence[int] | Tensor) -> Tensor:
    """Compose local joint rotations along the tree: ``G_j = G_parent(j) @ L_j``.

    ``R_local (..., J, 3, 3)``, ``parents`` length J with ``parents[0] = -1`` and
    ``parents[j] < j`` -> ``(..., J, 3, 3)``.
    """
    parents = [int(p) for p in (parents.tolist() if isinstance(parents, Tensor) else parents)]
    J = R_local.shape[-3]
    if len(parents) != J:
        raise ValueError(f"{len(parents)} parents for {J} joints")
    out: list[Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            out.append(R_local[..., j, :, :])
        elif p < j:
            out.append(out[p] @ R_local[..., j, :, :])
        else:
            raise ValueError(f"parents must come before children (joint {j} has parent {p})")
    return torch.stack(out, -3)


def motion_features(R_global_w: Tensor, joints_w: Tensor) -> Tensor:
    """``R_global_w (..., T, J, 3, 3)``, ``joints_w (..., T, J, 3) -> x (..., T, J, 9)``.

    Per joint ``[6D global orientation, position]``; J is 22 for the motion prior.
    """
    if R_global_w.shape[:-2] != joints_w.shape[:-1] or joints_w.shape[-1] != 3:
        raise ValueError(f"R_global_w {tuple(R_global_w.shape)} and joints_w "
                         f"{tuple(joints_w.shape)} must be (..., T, J, 3, 3) and (..., T, J, 3)")
    return torch.cat([matrix_to_rot6d(R_global_w), joints_w], -1)


def window_features(joints_w: Tensor, R_global_w: Tensor, window: int = 25, stride: int = 1) -> Tensor:
    """Canonical motion features of every window of a sequence.

    ``joints_w (..., T, J, 3)``, ``R_global_w (..., T, J, 3, 3)`` (J = 22 for the motion prior)
    -> ``x (..., N, window, J, 9)`` with ``N = 1 + (T - window) // stride`` windows starting at
    frames ``0, stride, 2 stride, ...`` (trailing frames that do not fill a window are left out).
    Window ``n`` starts at ``s = n * stride`` and equals, up to rounding::

        joints_can, R_can, _ = canonicalize_motion(joints_w[..., s:s + window, :, :],
                                                   R_global_w[..., s:s + window, :, :, :])
        motion_features(R_can, joints_can)

    i.e. it is expressed in the ground frame of its own first frame (root joint 0), as the
    prior's training windows are. Differentiable; the windows are strided views of the inputs
    (``Tensor.unfold``), transformed in one batched product. Raises ValueError when
    ``T < window`` or on mismatched shapes.
    """
    window, stride = int(window), int(stride)
    if window < 1 or stride < 1:
        raise ValueError(f"window and stride must be >= 1 (got window={window}, stride={stride})")
    if joints_w.dim() < 3 or joints_w.shape[-1] != 3:
        raise ValueError(f"joints_w must be (..., T, J, 3); got {tuple(joints_w.shape)}")
    if R_global_w.shape[:-2] != joints_w.shape[:-1] or R_global_w.shape[-2:] != (3, 3):
        raise ValueError(f"R_global_w {tuple(R_global_w.shape)} does not match joints_w "
                         f"{tuple(joints_w.shape)}; expected (..., T, J, 3, 3)")
    T = joints_w.shape[-3]
    if T < window:
        raise ValueError(f"the motion has {T} frames, fewer than one motion-prior window of {window} frames")
    N = 1 + (T - window) // stride
    # Ground frame of each window's first frame: (..., N, 3, 3), (..., N, 3).
    first = slice(0, (N - 1) * stride + 1, stride)
    R, t = canonical_transform(R_global_w[..., first, 0, :, :], joints_w[..., first, 0, :])
    # unfold puts the window axis last: (..., N, J, 3, window) -> (..., N, window, J, 3).
    J_win = joints_w.unfold(-3, window, stride).movedim(-1, -3)
    R_win = R_global_w[..., :2].unfold(-4, window, stride).movedim(-1, -4)  # (..., N, window, J, 3, 2)
    joints_can = torch.einsum("...nab,...nwjb->...nwja", R, J_win) + t[..., :, None, None, :]
    cols_can = torch.einsum("...nab,...nwjbc->...nwjac", R, R_win)  # first two columns of R @ R_g
    rot6d = cols_can.reshape(cols_can.shape[:-2] + (6,))
    return torch.cat([rot6d, joints_can], -1)


def flatten_features(x: Tensor) -> Tensor:
    """Joint-major flattening. ``(..., T, J, 9) -> (..., T, 9 J)`` (198 for 22 joints)."""
    if x.shape[-1] != FEATURES_PER_JOINT:
        raise ValueError(f"expected (..., T, J, 9) features; got {tuple(x.shape)}")
    return x.reshape(x.shape[:-2] + (x.shape[-2] * FEATURES_PER_JOINT,))


def unflatten_features(x_flat: Tensor, num_joints: int = NUM_BODY_JOINTS) -> Tensor:
    """Inverse of :func:`flatten_features`. ``(..., T, 9 J) -> (..., T, J, 9)``."""
    if x_flat.shape[-1] != num_joints * FEATURES_PER_JOINT:
        raise ValueError(f"expected last dim {num_joints * FEATURES_PER_JOINT} "
                         f"({num_joints} joints x 9); got {tuple(x_flat.shape)}")
    return x_flat.reshape(x_flat.shape[:-1] + (num_joints, FEATURES_PER_JOINT))


def _check_unflat(x: Tensor) -> None:
    if x.shape[-1] != FEATURES_PER_JOINT:
        raise ValueError(f"expected (..., T, J, 9) features (use unflatten_features on "
                         f"flat ones); got {tuple(x.shape)}")


def features_to_positions(x: Tensor) -> Tensor:
    """Joint positions. ``(..., T, J, 9) -> (..., T, J, 3)``."""
    _check_unflat(x)
    return x[..., 6:9]


def features_to_rotations(x: Tensor) -> Tensor:
    """Global joint orientations via Gram-Schmidt. ``(..., T, J, 9) -> (..., T, J, 3, 3)``."""
    _check_unflat(x)
    return rot6d_to_matrix(x[..., :6])


def smpl_motion_features(body_model: Any, global_orient: Tensor, body_pose: Tensor, transl: Tensor,
                         canonicalize: bool = True) -> Tensor:
    """Motion features of an SMPL motion with the mean shape (betas = 0).

    ``body_model`` follows the BodyModel API (``body_model(betas, global_orient, body_pose,
    transl, return_vertices=False)`` -> ``.joints (..., 24, 3)``, ``.R_global (..., 24, 3, 3)``);
    ``global_orient (..., T, 3, 3)``, ``body_pose (..., T, 21, 3, 3)``, ``transl (..., T, 3)``
    -> ``x (..., T, 22, 9)``, canonicalized at frame 0 when ``canonicalize``.
    """
    if global_orient.shape[-2:] != (3, 3) or global_orient.dim() < 3:
        raise ValueError(f"global_orient must be (..., T, 3, 3); got {tuple(global_orient.shape)}")
    lead = global_orient.shape[:-2]
    if body_pose.shape[:-3] != lead or transl.shape[:-1] != lead:
        raise ValueError(f"shapes disagree: global_orient {tuple(global_orient.shape)}, "
                         f"body_pose {tuple(body_pose.shape)}, transl {tuple(transl.shape)}")
    num_betas = int(getattr(body_model, "num_betas", 10))
    betas = torch.zeros(lead + (num_betas,), dtype=global_orient.dtype, device=global_orient.device)
    out = body_model(betas, global_orient, body_pose, transl, return_vertices=False)
    joints = out.joints[..., :NUM_BODY_JOINTS, :]
    R_global = out.R_global[..., :NUM_BODY_JOINTS, :, :]
    if canonicalize:
        joints, R_global, _ = canonicalize_motion(joints, R_global)
    return motion_features(R_global, joints)
