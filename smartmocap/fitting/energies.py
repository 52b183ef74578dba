"""The fitter's energy terms (paper eq. 3-10) as pure functions, separate from the optimizer loop.

Every term takes tensors with any leading batch dims ``...`` (the fitter stacks N chunks, e.g.
``kp2d (N, C, T, K, 2)``) and returns one value per problem, shape ``(...)``: everything after
the batch dims is reduced, so N chunks are optimized in one tensor program (``total.sum()``) while
their energies stay separate. Terms are means over frames, cameras and windows, so a weight does
not depend on the chunk length or the camera count. Each is differentiable, has finite gradients
and gives no NaN for missing observations.

Terms and their names in :func:`total_energy` (weights: :class:`EnergyWeights`), paper equation:

- ``"2d"``: :func:`reprojection`, E_2D (eq. 4);
- ``"motion"``: :func:`motion_prior`, E_m (eq. 5);
- ``"pose"``: :func:`pose_prior` of the VPoser latent (or :func:`pose_prior_from_pose`), E_z (eq. 8);
- ``"betas"``: :func:`betas_prior`, E_beta (eq. 8);
- ``"joint_smooth"``: :func:`joint_smoothness`, E_3DS (eq. 6);
- ``"joint_accel"``: :func:`joint_acceleration`, the joints' acceleration in m/s^2 (not in the paper);
- ``"cam_orient_smooth"``, ``"cam_pos_smooth"``: the two outputs of :func:`camera_smoothness`,
  E_COS and E_CPS (eq. 7);
- ``"ground"``: :func:`ground_penetration`, E_HGP (eq. 9);
- ``"cam_ground"``: :func:`camera_ground_penetration`, E_CGP (eq. 10);
- ``"contact_height"``, ``"contact_slide"``: :func:`contact_height` and :func:`contact_slide`,
  feet in contact on the ground and not sliding (not in the paper; ``fitting/ground.py``).

Where these differ from the paper's formulas and from the authors' released code
(``robot-perception-group/SmartMocap``, ``fitting_in_vp_latent_multires.py``), the term's
docstring says so; :class:`EnergyWeights` lists, per weight, the factor between our term and the
one the authors' weight was tuned on. In short: the authors' code takes element means where the
paper writes norms (``betas``: mean over 10 coefficients; camera terms: means over the 9 matrix
entries and the 3 coordinates; pose latent: mean over 32 dims), sums the 3D smoothness over
frames and joints, sums E_2D over cameras and averages it over all frame-keypoint slots (missing
ones included), and uses an unsquared hinge for ground penetration.

Body-frame windows for :func:`motion_prior` come from
:func:`smartmocap.body.motion.window_features` (or ``canonicalize_motion`` +
``motion_features`` per window), exactly as the prior's training windows are made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import torch
from torch import Tensor

from smartmocap.geometry.rotations import matrix_to_axis_angle
from smartmocap.priors.energy import DEFAULT_ENERGY, motion_energy, pose_energy

ROBUST_KINDS: tuple[str, ...] = ("l2", "gm")
DEFAULT_SIGMA_PX = 50.0
"""Geman-McClure scale (pixels) of :func:`reprojection`: residuals well below it cost ``r^2``, a
residual far above it costs at most ``sigma^2``. The one default of ``FitConfig.sigma_px`` and
``EnergyContext.sigma_px`` too (the fit always passes its config's value)."""
DEFAULT_MIN_DEPTH = 1e-3
"""Camera depth (m) at or below which a point counts as behind the camera in :func:`reprojection`."""

TERM_WEIGHTS: dict[str, str] = {
    "2d": "w_2d",
    "motion": "w_motion",
    "pose": "w_pose",
    "betas": "w_betas",
    "joint_smooth": "w_joint_smooth",
    "joint_accel": "w_joint_accel",
    "rot_accel": "w_rot_accel",
    "joint_target": "w_joint_target",
    "pose_res": "w_pose_res",
    "cam_orient_smooth": "w_cam_orient_smooth",
    "cam_pos_smooth": "w_cam_pos_smooth",
    "ground": "w_ground",
    "cam_ground": "w_cam_ground",
    "contact_height": "w_contact_height",
    "contact_slide": "w_contact_slide",
}
"""Term name (the keys of :func:`total_energy`'s ``terms``) -> :class:`EnergyWeights` field."""
TERM_NAMES: tuple[str, ...] = tuple(TERM_WEIGHTS)


# ---------------------------------------------------------------------------------------------
# E_2D
# ---------------------------------------------------------------------------------------------
def reprojection(kp2d_pred: Tensor, kp2d_obs: Tensor, conf: Tensor, keypoint_weights: Tensor | None = None,
                 robust: str = "gm", sigma_px: float | Tensor = DEFAULT_SIGMA_PX, depth: Tensor | None = None,
                 min_depth: float = DEFAULT_MIN_DEPTH, behind_penalty: float | None = None) -> Tensor:
    """Confidence-weighted reprojection error E_2D (pixels^2), one value per problem.

    ``kp2d_pred (..., C, T, K, 2)`` projected keypoints, ``kp2d_obs (..., C, T, K, 2)`` detections,
    ``conf (..., C, T, K)`` detector confidences (0 = missing), ``keypoint_weights (K,) | None``
    per-keypoint weights, ``depth (..., C, T, K) | None`` camera depth of each predicted point
    (:func:`smartmocap.geometry.cameras.project`'s second output) -> ``(...)``. Leading dims of
    the inputs broadcast.

    Per point, with ``r^2 = ||pred - obs||^2`` and ``w = conf * keypoint_weight``:
    ``rho = r^2`` (``robust="l2"``) or Geman-McClure ``sigma^2 r^2 / (r^2 + sigma^2)`` (``"gm"``,
    ``sigma = sigma_px``; ``~r^2`` for small residuals, never above ``sigma^2``). The energy is
    ``sum w * rho / n_obs`` where ``n_obs`` counts the observations (points with ``w > 0``, finite
    ``w`` and finite detections), so copies of the data over more frames or cameras leave it
    unchanged; it is 0 when nothing is observed.

    ``sigma_px`` may be a tensor broadcastable to ``conf`` (a scale per point: :func:`agreement_scale`);
    the behind-camera penalty then defaults to the largest ``sigma_px^2``.

    Missing points (``w <= 0``, NaN confidence or NaN detection) contribute exactly 0, with zero
    gradient, whatever ``kp2d_pred`` and ``depth`` hold there (NaN and inf included). Points
    behind the camera (``depth <= min_depth``, when ``depth`` is given) replace their meaningless
    pixels by ``behind_penalty * (1 + (min_depth - depth))`` (depth in metres: it grows by
    ``behind_penalty`` per metre behind, so its gradient pushes the point forward), still weighted by
    ``w``; ``behind_penalty`` defaults to ``sigma_px^2``, the most any point in front of the camera
    can cost under ``"gm"`` (under ``"l2"`` it is just a large finite number). An observed point
    whose prediction is NaN (not behind the camera) gives NaN: that is a bug upstream, not a
    missing observation.

    Differences: the paper (eq. 4) divides by ``N T`` (keypoints x frames) and sums over cameras;
    the authors' code sums over cameras and averages over all frame-keypoint slots, observed or
    not, with plain l2 (a GM with sigma 40 px is commented out), so their E_2D is about
    ``C * (observed fraction)`` times ours.
    """
    if robust not in ROBUST_KINDS:
        raise ValueError(f"unknown robust kind {robust!r}; expected one of {ROBUST_KINDS}")
    if kp2d_pred.shape[-1] != 2 or kp2d_obs.shape[-1] != 2:
        raise ValueError(f"keypoints must be (..., C, T, K, 2); got {tuple(kp2d_pred.shape)} and {tuple(kp2d_obs.shape)}")
    if conf.dim() < 3:
        raise ValueError(f"conf must be (..., C, T, K); got {tuple(conf.shape)}")
    sigma_max = float(sigma_px.max()) if isinstance(sigma_px, Tensor) else float(sigma_px)
    if not (sigma_max > 0 and (not isinstance(sigma_px, Tensor) or bool((sigma_px > 0).all()))):
        raise ValueError(f"sigma_px must be > 0 (got {sigma_px})")
    dtype = torch.promote_types(kp2d_pred.dtype, kp2d_obs.dtype)
    w = conf.to(dtype)
    if keypoint_weights is not None:
        kw = torch.as_tensor(keypoint_weights, dtype=dtype, device=w.device)
        if kw.dim() != 1 or kw.shape[0] != conf.shape[-1]:
            raise ValueError(f"keypoint_weights must be (K,) = ({conf.shape[-1]},); got {tuple(kw.shape)}")
        w = w * kw
    valid = torch.isfinite(w) & (w > 0) & torch.isfinite(kp2d_obs).all(-1)
    valid = valid.expand(torch.broadcast_shapes(valid.shape, kp2d_pred.shape[:-1]))
    w = torch.where(valid, w, torch.zeros((), dtype=dtype, device=w.device))
    # Sanitize BEFORE any arithmetic: torch.where only zeroes the gradient of the branch it drops,
    # a NaN inside that branch's own backward would still poison it.
    behind = None
    if depth is not None:
        if depth.shape[-3:] != conf.shape[-3:]:
            raise ValueError(f"depth must be (..., C, T, K) like conf {tuple(conf.shape)}; got {tuple(depth.shape)}")
        dep = torch.where(valid, depth.to(dtype), torch.ones((), dtype=dtype, device=depth.device))
        behind = dep <= min_depth
        use = valid & ~behind
    else:
        use = valid
    obs = torch.where(use[..., None], kp2d_obs.to(dtype), torch.zeros((), dtype=dtype, device=kp2d_obs.device))
    pred = torch.where(use[..., None], kp2d_pred.to(dtype), obs)
    d = pred - obs
    r2 = (d * d).sum(-1)
    if robust == "l2":
        rho = r2
    else:
        s2 = sigma_px.to(dtype) ** 2 if isinstance(sigma_px, Tensor) else sigma_max ** 2
        # clamp so s2 * r2 cannot overflow for enormous residuals (the value is s2 there anyway)
        r2c = r2.clamp_max(torch.finfo(dtype).max / (4.0 * max(sigma_max ** 2, 1.0)))
        rho = s2 * r2c / (r2c + s2)
    if behind is not None:
        pen = sigma_max ** 2 if behind_penalty is None else float(behind_penalty)
        dep_b = torch.where(behind, dep, torch.full((), min_depth, dtype=dtype, device=dep.device))
        rho = torch.where(behind, pen * (1.0 + (min_depth - dep_b)), rho)
    num = (w * rho).sum((-1, -2, -3))
    n_obs = valid.sum((-1, -2, -3)).to(dtype).clamp_min(1.0)
    return num / n_obs


def agreement_scale(kp2d_pred: Tensor, kp2d_obs: Tensor, conf: Tensor, sigma_px: float, factor: float,
                    min_views: int = 3, depth: Tensor | None = None) -> Tensor:
    """Per-point Geman-McClure scale from the views' agreement: ``kp2d_pred``, ``kp2d_obs
    (..., C, T, K, 2)``, ``conf (..., C, T, K)`` -> ``(..., 1, T, K)`` pixels (no gradient).

    Where ``min_views`` or more views observe a point, its scale is ``max(sigma_px, factor *
    median residual over those views)``; elsewhere ``sigma_px``. A point that every view sees away
    from the body (the body is wrong, the evidence consistent) then sits in the kernel's
    quadratic part and pulls the body, while one view's gross error, far above the median of the
    others, still costs at most about ``sigma_px^2``.
    """
    with torch.no_grad():
        r = (kp2d_pred - kp2d_obs).norm(dim=-1)
        ok = torch.isfinite(r) & torch.isfinite(conf) & (conf > 0)
        if depth is not None:
            ok = ok & (depth > DEFAULT_MIN_DEPTH)
        r = torch.where(ok, r, torch.full_like(r, float("nan")))
        med = torch.nanmedian(r, dim=-3, keepdim=True).values
        views = ok.sum(-3, keepdim=True)
        scale = torch.nan_to_num(med * float(factor), nan=0.0).clamp_min(float(sigma_px))
        return torch.where(views >= min_views, scale, torch.full_like(scale, float(sigma_px)))


# ---------------------------------------------------------------------------------------------
# Priors: E_m, E_z, E_beta
# ---------------------------------------------------------------------------------------------
def motion_prior(features: Tensor, model: Any, kind: str = DEFAULT_ENERGY, normalize: bool = True) -> Tensor:
    """Motion-prior energy E_m: mean over the windows of
    :func:`smartmocap.priors.energy.motion_energy`.

    ``features (..., W, 25, 22, 9)`` (or ``(..., W, 25, 198)``) raw canonical features of W windows,
    each canonicalized at its own first frame (:func:`smartmocap.body.motion.window_features`),
    ``model`` a :class:`~smartmocap.priors.motion_vae.MotionVAE` in eval mode -> ``(...)``.
    ``kind`` and ``normalize`` as in ``motion_energy`` (default ``"rec_pos"``, the kind that ranked
    corrupted motion highest; ``"mu2"`` is the paper's ``||mu||^2``; ``normalize`` = means over the
    latent dims / features instead of sums).

    Differences: the paper sums over the windows (eq. 5, every start ``t``); the authors' code sums
    ``mean(mu^2)`` over windows with stride ``25 - overlap``. For one 25-frame chunk (W = 1) and
    ``kind="mu2"`` ours equals the authors'; for longer sequences the mean keeps the weight
    independent of T.
    """
    e = motion_energy(features, model, kind, reduction="none", normalize=normalize)  # (..., W)
    if e.dim() < 1:
        raise ValueError(f"features must have a window axis: (..., W, 25, 22, 9); got {tuple(features.shape)}")
    return e.mean(-1)


def pose_prior(z: Tensor, normalize: bool = True) -> Tensor:
    """VPoser latent regularizer E_z. ``z (..., T, L)`` (L = 32) -> ``(...)``.

    The mean over frames of ``||z_t||^2``, divided by L when ``normalize`` (the default: the
    authors' code takes ``mean(z^2)`` over frames and latent dims, the convention of
    :func:`smartmocap.priors.energy.pose_energy` too); ``normalize=False`` gives the paper's
    ``||z||^2`` per frame (eq. 8), averaged over frames.
    """
    if z.dim() < 2:
        raise ValueError(f"z must be (..., T, L); got {tuple(z.shape)}")
    sq = (z * z).sum(-1)
    if normalize:
        sq = sq / z.shape[-1]
    return sq.mean(-1)


def pose_prior_from_pose(body_pose: Tensor, model: Any, kind: str = "mu2", normalize: bool = True) -> Tensor:
    """Pose-prior energy of explicit body poses: mean over frames of
    :func:`smartmocap.priors.energy.pose_energy`.

    ``body_pose (..., T, 21, 3, 3)`` rotation matrices, ``(..., T, 21, 3)`` or ``(..., T, 63)``
    axis-angle; ``model`` a :class:`~smartmocap.priors.pose_vae.PoseVAE` in eval mode -> ``(...)``.
    ``kind``: ``"mu2"`` (default, ``||mu(body_pose)||^2``: :func:`pose_prior` of the encoder mean,
    with the same ``normalize``), ``"kl"``, ``"rec"`` or ``"elbo"`` (see ``pose_energy``). For the
    fitter that optimizes the VPoser latent itself (the paper), use :func:`pose_prior` on ``z``.
    Matrices are converted by ``geometry.rotations.matrix_to_axis_angle`` (finite gradients at the identity).
    """
    if body_pose.dim() >= 4 and body_pose.shape[-2:] == (3, 3):
        aa = matrix_to_axis_angle(body_pose)  # (..., T, 21, 3)
    elif body_pose.dim() >= 3 and body_pose.shape[-1] == 3:
        aa = body_pose
    elif body_pose.dim() >= 2 and body_pose.shape[-1] % 3 == 0:
        aa = body_pose.reshape(body_pose.shape[:-1] + (-1, 3))
    else:
        raise ValueError(f"body_pose must be (..., T, 21, 3, 3), (..., T, 21, 3) or (..., T, 63); got {tuple(body_pose.shape)}")
    return pose_energy(aa, model, kind, reduction="none", normalize=normalize).mean(-1)


def betas_prior(betas: Tensor) -> Tensor:
    """Shape regularizer E_beta = ``||beta||^2`` (paper eq. 8). ``betas (..., B)`` -> ``(...)``.

    Difference: the authors' code takes ``mean(beta^2)``, i.e. ``||beta||^2 / 10``.
    """
    return (betas * betas).sum(-1)


# ---------------------------------------------------------------------------------------------
# Smoothness: E_3DS, E_COS, E_CPS
# ---------------------------------------------------------------------------------------------
def joint_smoothness(joints: Tensor, order: int = 1) -> Tensor:
    """Temporal smoothness of 3D joints E_3DS. ``joints (..., T, J, 3)`` -> ``(...)`` (m^2).

    ``order=1`` (default) is the paper's term (eq. 6, ``||J_t - J_{t-1}||^2``: consecutive
    differences, a velocity penalty; the authors' code does the same); ``order=2`` penalizes the
    acceleration ``J_{t+1} - 2 J_t + J_{t-1}`` instead. Returns the mean over the ``T - order``
    differences and the J joints of the squared 3D norm; 0 when ``T <= order``.

    Difference: the paper and the authors' code SUM over frames and joints (their weight 1 on a
    25-frame chunk with 22 joints is ``24 * 22 = 528`` on this mean).
    """
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2 (got {order})")
    if joints.dim() < 3 or joints.shape[-1] != 3:
        raise ValueError(f"joints must be (..., T, J, 3); got {tuple(joints.shape)}")
    if joints.shape[-3] <= order:
        return joints.new_zeros(joints.shape[:-3])
    d = torch.diff(joints, n=order, dim=-3)
    return (d * d).sum(-1).mean((-1, -2))


def joint_acceleration(joints: Tensor, fps: float, weights: Tensor | None = None) -> Tensor:
    """Joint acceleration in physical units: ``joints (..., T, J, 3)``, frame rate ``fps`` ->
    ``(...)`` (m^2/s^4), the mean over the ``T - 2`` second differences and the J joints of
    ``||(J_{t+1} - 2 J_t + J_{t-1}) fps^2||^2``, each times ``weights (..., T - 2, J)`` when given
    (``fitting/smoothing.py``: an inverse variance per frame and joint); 0 when ``T <= 2``.

    Not in the paper. A Gaussian prior on acceleration: against a velocity penalty (E_3DS) it
    does not slow steady motion down, and in m/s^2 one weight means the same at any frame rate.
    Human joints accelerate at about 9 m/s^2 RMS (Bandai-Namco training clips at 30 fps, the
    median clip 7 m/s^2, docs/DECISIONS.md).
    """
    if joints.dim() < 3 or joints.shape[-1] != 3:
        raise ValueError(f"joints must be (..., T, J, 3); got {tuple(joints.shape)}")
    if joints.shape[-3] <= 2:
        return joints.new_zeros(joints.shape[:-3])
    d = torch.diff(joints, n=2, dim=-3) * float(fps) ** 2
    a2 = (d * d).sum(-1)  # (..., T-2, J)
    if weights is not None:
        a2 = a2 * weights
    return a2.mean((-1, -2))


def rotation_acceleration(R_w: Tensor, fps: float) -> Tensor:
    """Angular acceleration of rotations in physical units: ``R_w (..., T, J, 3, 3)`` world-frame
    rotations (e.g. every joint's global rotation), frame rate ``fps`` -> ``(...)`` (rad^2/s^4), the
    mean over the ``T - 2`` frames and the J rotations of ``||(w_{t+1} - w_t) fps||^2``, where
    ``w_t = vee(A - A^T) / 2 * fps`` with ``A = R_{t+1} R_t^T`` is the world-frame angular velocity
    (the sine-based axis-angle of one frame's rotation, exact for small steps, smooth everywhere:
    no logarithm and its singularity at pi); 0 when ``T <= 2``.

    Not in the paper. Joint positions do not see every rotation: the pelvis turning about the hip
    axis or a limb's twist about its bone barely move any joint, so a prior on joint positions
    (:func:`joint_acceleration`) leaves them free to flicker from frame to frame. This is the same
    Gaussian prior on the rotations themselves.
    """
    if R_w.dim() < 4 or R_w.shape[-2:] != (3, 3):
        raise ValueError(f"R_w must be (..., T, J, 3, 3); got {tuple(R_w.shape)}")
    if R_w.shape[-4] <= 2:
        return R_w.new_zeros(R_w.shape[:-4])
    A = R_w[..., 1:, :, :, :] @ R_w[..., :-1, :, :, :].transpose(-1, -2)  # (..., T-1, J, 3, 3)
    S = A - A.transpose(-1, -2)
    w = torch.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], -1) * (0.5 * float(fps))  # (..., T-1, J, 3) rad/s
    d = torch.diff(w, dim=-3) * float(fps)
    return (d * d).sum(-1).mean((-1, -2))


def joint_target(joints: Tensor, target: Tensor) -> Tensor:
    """Squared distance to target joints: ``joints (..., T, J, 3)``, ``target`` (broadcastable) ->
    ``(...)`` (m^2), the mean over frames and joints of ``||J - target||^2``."""
    if joints.dim() < 3 or joints.shape[-1] != 3:
        raise ValueError(f"joints must be (..., T, J, 3); got {tuple(joints.shape)}")
    d = joints - target
    return (d * d).sum(-1).mean((-1, -2))


def pose_residual(pose_res: Tensor) -> Tensor:
    """Size of the rotations applied after the decoded pose: ``pose_res (..., T, J, 3)`` axis-angle
    -> ``(...)`` (rad^2), the mean over frames and joints of ``||r||^2``."""
    if pose_res.dim() < 3 or pose_res.shape[-1] != 3:
        raise ValueError(f"pose_res must be (..., T, J, 3); got {tuple(pose_res.shape)}")
    return (pose_res * pose_res).sum(-1).mean((-1, -2))


def camera_smoothness(R_w2c: Tensor, centers_w: Tensor, moving: Tensor | Any,
                      rotation: str = "chordal") -> tuple[Tensor, Tensor]:
    """Camera motion smoothness E_COS, E_CPS of the moving cameras.

    ``R_w2c (..., C, T, 3, 3)``, ``centers_w (..., C, T, 3)`` per-frame poses (a static camera's
    pose repeated), ``moving (C,)`` (or ``(..., C)``) bool -> ``(orientation (...), position (...))``.

    ``orientation = sum_{moving c, t} ||R_t - R_{t-1}||^2 / (C (T - 1))`` with the chordal
    (Frobenius) distance (``rotation="chordal"``, the same for ``R_w2c`` and its transpose, as in
    the authors' code) or the distance of the 6D representations (``"6d"``: the first two rows of
    ``R_w2c``, the layout the authors optimize, as the paper's text says);
    ``position = sum_{moving c, t} ||c_t - c_{t-1}||^2 / (C (T - 1))`` (m^2). Static cameras add
    exactly 0 but count in ``C`` (paper eq. 7's ``1 / (C T)``; this keeps a moving camera's
    smoothness in proportion to its share of E_2D). Both are 0 when ``T < 2``.

    Difference: the authors' code takes element means, i.e. ``/ 9`` (orientation) and ``/ 3``
    (position) relative to ours.
    """
    if rotation not in ("chordal", "6d"):
        raise ValueError(f"rotation must be 'chordal' or '6d' (got {rotation!r})")
    if R_w2c.dim() < 4 or R_w2c.shape[-2:] != (3, 3):
        raise ValueError(f"R_w2c must be (..., C, T, 3, 3); got {tuple(R_w2c.shape)}")
    if centers_w.shape[-1] != 3 or centers_w.shape[-3:-1] != R_w2c.shape[-4:-2]:
        raise ValueError(f"centers_w must be (..., C, T, 3) like R_w2c {tuple(R_w2c.shape)}; got {tuple(centers_w.shape)}")
    C, T = R_w2c.shape[-4], R_w2c.shape[-3]
    mov = torch.as_tensor(moving, device=R_w2c.device).to(torch.bool)
    if mov.shape[-1:] != (C,):
        raise ValueError(f"moving must be (C,) = ({C},); got {tuple(mov.shape)}")
    Rm = R_w2c[..., :2, :] if rotation == "6d" else R_w2c
    dR = Rm[..., 1:, :, :] - Rm[..., :-1, :, :]
    e_rot = (dR * dR).sum((-1, -2))  # (..., C, T-1)
    dc = centers_w[..., 1:, :] - centers_w[..., :-1, :]
    e_pos = (dc * dc).sum(-1)  # (..., C, T-1)
    zero = torch.zeros((), dtype=e_rot.dtype, device=e_rot.device)
    denom = float(max(C * (T - 1), 1))  # T < 2: no differences, both terms are 0
    orient = torch.where(mov[..., None], e_rot, zero).sum((-1, -2)) / denom
    pos = torch.where(mov[..., None], e_pos, zero.to(e_pos.dtype)).sum((-1, -2)) / denom
    return orient, pos


# ---------------------------------------------------------------------------------------------
# Ground penetration: E_HGP, E_CGP
# ---------------------------------------------------------------------------------------------
def _below(z: Tensor, level: float, power: float) -> Tensor:
    if not power > 0:
        raise ValueError(f"power must be > 0 (got {power})")
    depth = torch.relu(level - z)
    return depth * depth if power == 2 else depth ** power


def ground_penetration(points_w: Tensor, margin: float = 0.0, power: float = 2.0) -> Tensor:
    """Human ground penetration E_HGP. ``points_w (..., T, P, 3)`` world points (joints, foot
    vertices; Z up, ground z = 0) -> ``(...)`` (m^2).

    Mean over frames and points of ``relu(margin - z)^power`` (the squared depth below
    ``z = margin`` by default); 0 for points above it. ``power=1`` is the paper's hinge (eq. 9,
    whose ``max(0, J^z)`` is a sign slip for ``max(0, -J^z)``) and the authors' code, which takes the
    mean over frames and joints.
    """
    if points_w.dim() < 3 or points_w.shape[-1] != 3:
        raise ValueError(f"points_w must be (..., T, P, 3); got {tuple(points_w.shape)}")
    return _below(points_w[..., 2], float(margin), power).mean((-1, -2))


def camera_ground_penetration(centers_w: Tensor, min_height: float = 0.0, power: float = 2.0) -> Tensor:
    """Camera ground penetration E_CGP. ``centers_w (..., C, T, 3)`` camera centres -> ``(...)`` (m^2).

    Mean over cameras and frames of ``relu(min_height - z)^power`` (paper eq. 10's ``1 / (C T)``;
    ``power=1`` is the paper's and the authors' hinge).
    """
    if centers_w.dim() < 3 or centers_w.shape[-1] != 3:
        raise ValueError(f"centers_w must be (..., C, T, 3); got {tuple(centers_w.shape)}")
    return _below(centers_w[..., 2], float(min_height), power).mean((-1, -2))


# ---------------------------------------------------------------------------------------------
# Foot contacts (not in the paper)
# ---------------------------------------------------------------------------------------------
def contact_height(heights: Tensor, contact: Tensor) -> Tensor:
    """Planted feet down on the ground. ``heights (..., T, P)`` height above z = 0 of each contact
    group's lowest sole vertex (``data/amass.py`` ``sole_points``), ``contact (..., T, P)`` labels
    (bool or weights in [0, 1]) -> ``(...)`` (m^2).

    Mean over the contact samples of ``relu(height)^2``: a planted heel or toe touches the ground.
    One-sided: below the ground is :func:`ground_penetration`'s (of every sole vertex), so the two
    hold a planted foot at z = 0 from both sides. 0 without contacts.
    """
    if heights.dim() < 2:
        raise ValueError(f"heights must be (..., T, P); got {tuple(heights.shape)}")
    w = contact.to(heights.dtype)
    d = torch.relu(heights)
    return (w * d * d).sum((-1, -2)) / w.sum((-1, -2)).clamp_min(1.0)


def contact_slide(feet_w: Tensor, contact: Tensor) -> Tensor:
    """Planted feet do not slide. ``feet_w (..., T, P, 3)``, ``contact (..., T, P)`` -> ``(...)`` (m^2).

    Mean over consecutive frames where the joint is in contact in both of the squared 3D
    displacement ``||x_{t+1} - x_t||^2`` (per frame, not per second). 0 without such pairs.
    """
    if feet_w.dim() < 3 or feet_w.shape[-1] != 3:
        raise ValueError(f"feet_w must be (..., T, P, 3); got {tuple(feet_w.shape)}")
    if feet_w.shape[-3] < 2:
        return feet_w.new_zeros(feet_w.shape[:-3])
    c = contact.to(feet_w.dtype)
    both = c[..., 1:, :] * c[..., :-1, :]
    d = feet_w[..., 1:, :, :] - feet_w[..., :-1, :, :]
    return (both * (d * d).sum(-1)).sum((-1, -2)) / both.sum((-1, -2)).clamp_min(1.0)


# ---------------------------------------------------------------------------------------------
# Weights and the total
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EnergyWeights:
    """Weights of the energy terms (paper eq. 3). Defaults: the authors' values (their
    ``fit_config.yml``), the same in every phase except ``w_joint_smooth``
    (:meth:`authors_phase`). A weight of 0 drops its term (:func:`total_energy`).

    The authors tuned these on their own reductions; "ours x F = theirs" below gives the factor
    F between the term here and theirs, so ``w * F`` reproduces their balance where it matters.
    """

    w_2d: float = 1.0
    """E_2D (:func:`reprojection`, pixels^2). Authors: 1; their term is about
    ``C * observed fraction`` times ours (summed over cameras, averaged over all slots)."""
    w_motion: float = 10.0
    """E_m (:func:`motion_prior`). Authors: 10 on ``mean(mu^2)`` summed over windows (= ours with
    ``kind="mu2"`` for one 25-frame chunk). The default kind ``"rec_pos"`` has another scale
    (median 0.03 against 0.6 for ``mu2`` on real windows, ``priors.energy.TYPICAL_VALUES``)."""
    w_pose: float = 10.0
    """E_z (:func:`pose_prior`, normalized: mean over frames and latent dims). Authors: 10 on the
    same mean (F = 1)."""
    w_betas: float = 100.0
    """E_beta (:func:`betas_prior`, ``||beta||^2``). Authors: 100 on ``mean(beta^2)`` (ours x 1/10)."""
    w_joint_smooth: float = 1.0
    """E_3DS (:func:`joint_smoothness`, mean over differences and joints, m^2). Authors:
    1, 1, 0.5 in phases a, b, c (0.1 on RICH) on a SUM over frames and joints (ours x (T-1) J,
    528 for a 25-frame chunk)."""
    w_joint_accel: float = 0.0
    """:func:`joint_acceleration` (m^2/s^4; not in the paper: 0 = the authors' method)."""
    w_joint_target: float = 0.0
    """:func:`joint_target` (m^2; not in the paper): the smooth stage's pull to the smoothed joints."""
    w_pose_res: float = 0.0
    """:func:`pose_residual` (rad^2; not in the paper): holds the ``pose_res`` group (the smooth
    stage's rotations after the decoded pose, ``problem.py``) near zero."""
    w_rot_accel: float = 0.0
    """:func:`rotation_acceleration` of every joint's global rotation (rad^2/s^4; not in the
    paper: 0 = the authors' method)."""
    w_cam_orient_smooth: float = 1.0
    """E_COS (:func:`camera_smoothness` orientation, chordal). Authors: 1 on the element mean
    (ours x 1/9)."""
    w_cam_pos_smooth: float = 1e5
    """E_CPS (:func:`camera_smoothness` position, m^2). Authors: 1e5 on the element mean (ours x 1/3)."""
    w_ground: float = 1e4
    """E_HGP (:func:`ground_penetration`, squared depth, m^2). Authors: 1e4 on the unsquared hinge
    (``power=1``), mean over frames and joints."""
    w_cam_ground: float = 1e4
    """E_CGP (:func:`camera_ground_penetration`, squared, m^2). Authors: 1e4 on the unsquared hinge."""
    w_contact_height: float = 0.0
    """:func:`contact_height` (m^2; not in the paper: 0 = the authors' method)."""
    w_contact_slide: float = 0.0
    """:func:`contact_slide` (m^2 per frame; not in the paper)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{f.name} must be a finite number >= 0 (got {v!r})")

    @classmethod
    def authors_phase(cls, phase: str, **overrides: float) -> "EnergyWeights":
        """The authors' weights of phase ``"a"`` (cameras), ``"b"`` (+ root) or ``"c"`` (all):
        the defaults with ``w_joint_smooth`` 1, 1, 0.5; ``overrides`` replace fields."""
        smooth = {"a": 1.0, "b": 1.0, "c": 0.5}
        if phase not in smooth:
            raise ValueError(f"phase must be 'a', 'b' or 'c' (got {phase!r})")
        return cls(**{"w_joint_smooth": smooth[phase], **overrides})

    def weight(self, name: str) -> float:
        """The weight of term ``name`` (one of :data:`TERM_NAMES`)."""
        if name not in TERM_WEIGHTS:
            raise ValueError(f"unknown energy term {name!r}; expected one of {TERM_NAMES}")
        return float(getattr(self, TERM_WEIGHTS[name]))

    def as_dict(self) -> dict[str, float]:
        """``{term name: weight}`` for every term."""
        return {name: self.weight(name) for name in TERM_NAMES}


def total_energy(terms: dict[str, Tensor | None], weights: EnergyWeights) -> tuple[Tensor, dict[str, Tensor]]:
    """Weighted sum of named terms: ``terms {name: (...)}`` -> ``(total (...), weighted {name: w * term})``.

    Names: :data:`TERM_NAMES` (``"2d"``, ``"motion"``, ``"pose"``, ``"betas"``, ``"joint_smooth"``,
    ``"cam_orient_smooth"``, ``"cam_pos_smooth"``, ``"ground"``, ``"cam_ground"``); an unknown
    name raises ValueError (a typo would otherwise drop a term silently). Terms that are absent,
    ``None`` or weighted 0 are skipped (not evaluated into the total, not in ``weighted``, so a NaN
    in a skipped term cannot leak). Per-problem shapes broadcast against each other; with nothing
    to add the total is zeros of the broadcast shape of the given terms.
    """
    bad = [k for k in terms if k not in TERM_WEIGHTS]
    if bad:
        raise ValueError(f"unknown energy term(s) {bad}; expected some of {TERM_NAMES}")
    weighted: dict[str, Tensor] = {}
    for name in TERM_NAMES:
        t = terms.get(name)
        w = weights.weight(name)
        if t is None or w == 0.0:
            continue
        weighted[name] = w * t
    present = [t for t in terms.values() if t is not None]
    if not weighted:
        if present:
            shape = torch.broadcast_shapes(*(t.shape for t in present))
            return torch.zeros(shape, dtype=present[0].dtype, device=present[0].device), weighted
        return torch.zeros(()), weighted
    total = None
    for v in weighted.values():
        total = v if total is None else total + v
    assert total is not None
    return total, weighted
