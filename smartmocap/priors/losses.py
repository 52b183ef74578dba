"""Training losses and validation metrics of the two priors.

Motion VAE (paper eq. 1-2, docs/DECISIONS.md): ``L = 5 * MSE(xn_rec, xn) + w_kl * KL`` on normalized
features, KL averaged over the latent dims (and the batch); ``w_kl`` follows the cyclic
schedule of :func:`kl_weight` (0 -> 1 linearly over 10 epochs, hold 10, reset).

Pose VAE (VPoser-style, weights documented in :class:`PoseLossWeights`)::

    L = w_rot  * mean_b sum_j ||R_rec_j - R_j||_F^2           (rotation matrices)
      + w_jpos * mean_b sum_j ||J_rec_j - J_j||^2  [m^2]       (joints posed from the root)
      + w_kl   * mean_b sum_z KL(q(z | x) || N(0, I))

The KL weight 0.005 is VPoser v2's; ``w_rot``/``w_jpos`` set the reconstruction tolerance the KL
trades against, which in ELBO terms is about 3 degrees per joint and 1.6 cm per joint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from smartmocap.body.lbs import forward_kinematics
from smartmocap.body.motion import features_to_positions, features_to_rotations
from smartmocap.body.skeleton import BODY_PARENTS
from smartmocap.geometry.rotations import axis_angle_to_matrix, geodesic_angle


def kl_weight(epoch: float, cycle_epochs: float = 20.0, ramp_epochs: float = 10.0, max_weight: float = 1.0) -> float:
    """Cyclic KL annealing. ``epoch`` may be fractional (progress within the epoch).

    Within each ``cycle_epochs`` cycle the weight rises linearly from 0 to ``max_weight`` over
    ``ramp_epochs`` and holds; ``cycle_epochs <= 0`` means a constant ``max_weight``.
    """
    if cycle_epochs <= 0:
        return float(max_weight)
    phase = math.fmod(max(epoch, 0.0), cycle_epochs)
    if ramp_epochs <= 0:
        return float(max_weight)
    return float(max_weight * min(1.0, phase / ramp_epochs))


def kl_standard_normal(mu: Tensor, logvar: Tensor) -> Tensor:
    """Elementwise ``KL(N(mu, exp(logvar)) || N(0, 1))``. ``(..., L) -> (..., L)``."""
    return -0.5 * (1.0 + logvar - logvar.exp() - mu * mu)


def motion_vae_loss(xn_rec: Tensor, xn: Tensor, mu: Tensor, logvar: Tensor, w_kl: float,
                    rec_weight: float = 5.0) -> tuple[Tensor, Tensor, Tensor]:
    """``xn_rec, xn (B, T, 198)``, ``mu, logvar (B, L)`` -> ``(loss, rec, kl)`` scalars.

    ``rec`` = mean squared error over all elements; ``kl`` = KL averaged over latent dims and
    batch (paper eq. 2); ``loss = rec_weight * rec + w_kl * kl``.
    """
    rec = torch.mean((xn_rec - xn) ** 2)
    kl = kl_standard_normal(mu, logvar).mean()
    return rec_weight * rec + w_kl * kl, rec, kl


@dataclass
class PoseLossWeights:
    """Weights of the pose-VAE loss terms (see the module docstring)."""

    w_rot: float = 0.5
    """Squared Frobenius error of the 21 rotation matrices, summed over joints."""
    w_jpos: float = 10.0
    """Squared joint position error (m^2) of the posed 22 joints, summed over joints."""
    w_kl: float = 0.005
    """KL to N(0, I), summed over the latent dims (VPoser v2's loss_kl_wt)."""


def pose_joints(R_body: Tensor, joints_rest: Tensor, parents: Sequence[int] = BODY_PARENTS) -> Tensor:
    """Joints posed by the body pose with an identity root at the origin.

    ``R_body (..., 21, 3, 3)``, ``joints_rest (22, 3)`` -> ``(..., 22, 3)``.
    """
    eye = torch.eye(3, dtype=R_body.dtype, device=R_body.device).expand(R_body.shape[:-3] + (1, 3, 3))
    _, joints, _ = forward_kinematics(torch.cat([eye, R_body], -3), joints_rest.to(R_body), list(parents))
    return joints


def pose_vae_loss(R_rec: Tensor, R_true: Tensor, mu: Tensor, scale: Tensor, w: PoseLossWeights,
                  joints_rest: Tensor | None = None) -> tuple[Tensor, dict[str, Tensor]]:
    """``R_rec, R_true (B, 21, 3, 3)``, ``mu, scale (B, Z)`` -> ``(loss, terms)``.

    ``terms`` holds ``rot``, ``jpos`` (zero when ``joints_rest`` is None) and ``kl``, unweighted.
    """
    rot = ((R_rec - R_true) ** 2).sum((-1, -2, -3)).mean()
    if joints_rest is not None and w.w_jpos > 0:
        jpos = ((pose_joints(R_rec, joints_rest) - pose_joints(R_true, joints_rest)) ** 2).sum((-1, -2)).mean()
    else:
        jpos = torch.zeros((), dtype=R_rec.dtype, device=R_rec.device)
    kl = kl_standard_normal(mu, 2.0 * torch.log(scale)).sum(-1).mean()
    loss = w.w_rot * rot + w.w_jpos * jpos + w.w_kl * kl
    return loss, {"rot": rot, "jpos": jpos, "kl": kl}


def motion_errors(x_rec: Tensor, x_true: Tensor) -> tuple[Tensor, Tensor]:
    """Per-joint errors of raw motion features ``(..., T, 22, 9)``.

    -> ``pos_cm (..., T, 22)`` position error in cm, ``rot_deg (..., T, 22)`` geodesic error of
    the global joint orientations in degrees.
    """
    pos_cm = (features_to_positions(x_rec) - features_to_positions(x_true)).norm(dim=-1) * 100.0
    rot = geodesic_angle(features_to_rotations(x_rec), features_to_rotations(x_true))
    return pos_cm, torch.rad2deg(rot)


def pose_errors_deg(R_rec: Tensor, body_pose_true: Tensor) -> Tensor:
    """Geodesic error per joint in degrees. ``(..., 21, 3, 3)``, ``(..., 21, 3)`` -> ``(..., 21)``."""
    return torch.rad2deg(geodesic_angle(R_rec, axis_angle_to_matrix(body_pose_true)))
