"""The variables of a fit and its energy: N independent problems (chunks) over T frames each.

:class:`BodyParams` holds the person, in each problem's own world (Z-up, ground z = 0):
``transl (N, T, 3)`` (SMPL translation), ``root6d (N, T, 6)`` (root orientation, body -> world),
``pose_z (N, T, Z)`` (pose-VAE latent, decoded to the 21 local joint rotations), ``betas (N, 10)``,
and, where a stage frees the ``pose_res`` group, ``pose_res (N, T, 21, 3)``: an axis-angle rotation
of each joint applied after the decoded one (``R_local = decode(pose_z) @ exp(pose_res)``; zero at
the start, held near it by ``w_pose_res``), so the smooth stage can reach joints the decoder's
poses do not (docs/DECISIONS.md "The smooth stage reaches its target").
:class:`FitProblem` pairs them with a :class:`~smartmocap.fitting.rig.CameraRig` and evaluates
the energy (``fitting/energies.py``) with ONE body evaluation per step
(``BodyModel.joints_points_rotations``: joints, keypoint vertices and global rotations together)
plus a joints-only pass at the mean shape for the motion prior (whose features are defined on
the mean-shape body).

:class:`EnergyContext` is what does not change during a fit: body model, keypoint regressor of
the sequence's format, priors, per-keypoint weights, the reprojection settings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from smartmocap.body.keypoints import KeypointRegressor
from smartmocap.body.motion import window_features
from smartmocap.body.skeleton import FOOT_JOINTS
from smartmocap.data.amass import CONTACT_INDEX, sole_min_heights, sole_vertices
from smartmocap.errors import InputError
from smartmocap.fitting import energies as E
from smartmocap.fitting.rig import CameraRig
from smartmocap.geometry.cameras import project
from smartmocap.geometry.rotations import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix

FOOT_POINT_NAMES = ("left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel")


class BodyParams(nn.Module):
    """The person's parameters of N problems over T frames (module docstring)."""

    def __init__(self, transl: Tensor, global_orient: Tensor, pose_z: Tensor, betas: Tensor,
                 residual: bool = False):
        super().__init__()
        self.transl = nn.Parameter(transl.detach().clone())  # (N, T, 3)
        self.root6d = nn.Parameter(matrix_to_rot6d(global_orient).detach().clone())  # (N, T, 6)
        self.pose_z = nn.Parameter(pose_z.detach().clone())  # (N, T, Z)
        self.betas = nn.Parameter(betas.detach().clone())  # (N, 10)
        self.pose_res = nn.Parameter(transl.new_zeros(transl.shape[:2] + (21, 3))) if residual else None  # (N, T, 21, 3)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.transl.shape[0]), int(self.transl.shape[1])

    def groups(self) -> dict[str, list[nn.Parameter]]:
        return {"root": [self.transl, self.root6d], "pose": [self.pose_z], "betas": [self.betas],
                "pose_res": [] if self.pose_res is None else [self.pose_res]}

    def decode(self, pose_vae) -> dict[str, Tensor]:
        """``global_orient (N, T, 3, 3)``, ``body_pose (N, T, 21, 3, 3)``, ``transl (N, T, 3)``, ``betas (N, 10)``."""
        body_pose = pose_vae.decode_matrot(self.pose_z)  # (N, T, 21, 3, 3)
        if self.pose_res is not None:
            body_pose = body_pose @ axis_angle_to_matrix(self.pose_res).to(body_pose.dtype)
        return {"global_orient": rot6d_to_matrix(self.root6d), "body_pose": body_pose,
                "transl": self.transl, "betas": self.betas}


@dataclass
class EnergyContext:
    """What stays fixed during a fit (module docstring)."""

    body_model: Any
    keypoint_regressor: Any
    """:class:`smartmocap.body.keypoints.KeypointRegressor` of the sequence's format."""
    motion_prior: Any
    pose_prior: Any
    keypoint_valid: Tensor
    """(K,) bool: the format's points the body model provides."""
    keypoint_weights: Tensor
    """(K,) reprojection weight per keypoint."""
    foot_points: Tensor
    """(F,) indices into the keypoints of the toe/heel points (may be empty)."""
    sole_ids: Tensor
    """(S,) the body model's sole vertices (``data/amass.py`` ``sole_vertices``)."""
    sole_group: Tensor
    """(S,) contact group of each sole vertex (0 left heel, 1 left toe, 2 right heel, 3 right toe)."""
    robust: str = "gm"
    sigma_px: float = E.DEFAULT_SIGMA_PX
    motion_energy: str = "rec_pos"
    motion_stride: int = 5
    window: int = 25
    agreement: float = 0.0
    """> 0: the reprojection kernel's scale per point from the views' agreement
    (``energies.agreement_scale``, this factor times the median residual of the views that see
    it, at least ``sigma_px``; 0: ``sigma_px`` everywhere)."""
    fps: float = 30.0
    """Input frame rate (the acceleration term is in m/s^2)."""
    views: str = "sum"
    """``sum``: E_2D and the camera smoothness terms are summed over the cameras (each camera's
    mean: more views, more evidence against the same priors; the paper's eq. 4 and the authors'
    code); ``mean``: averaged over them (the project's convention before issue 19)."""
    frame_step: float = 1.0
    """Input frames per motion-prior frame (``fps / 30``): the prior sees its windows on a 30 fps
    grid, interpolated from the input frames (60 fps phones: 2, 25 fps broadcast: 0.83)."""

    def to(self, device) -> EnergyContext:
        for k in ("keypoint_valid", "keypoint_weights", "foot_points", "sole_ids", "sole_group"):
            setattr(self, k, getattr(self, k).to(device))
        self.body_model = self.body_model.to(device)
        self.motion_prior = self.motion_prior.to(device)
        self.pose_prior = self.pose_prior.to(device)
        return self


def make_context(body_model, fmt, motion_prior, pose_prior, keypoint_weights: dict[str, float], **kw) -> EnergyContext:
    """An :class:`EnergyContext` for keypoint format ``fmt`` (a ``KeypointFormat``)."""
    reg = KeypointRegressor(body_model, fmt)
    valid = torch.as_tensor(np.array([s != "none" for s in reg.sources]))
    unknown = [k for k in keypoint_weights if k not in fmt.names]
    if unknown:
        raise InputError(None, f"keypoint_weights name(s) {unknown} not in format {fmt.name} ({', '.join(fmt.names)})")
    w = torch.tensor([float(keypoint_weights.get(n, 1.0)) for n in fmt.names])
    feet = torch.tensor([i for i, n in enumerate(fmt.names) if n in FOOT_POINT_NAMES and bool(valid[i])], dtype=torch.long)
    sole_ids, sole_group = sole_vertices(body_model)
    return EnergyContext(body_model, reg, motion_prior, pose_prior, valid, w, feet, torch.as_tensor(sole_ids),
                         torch.as_tensor(sole_group), **kw)


def resample_to_prior_rate(joints: Tensor, R_global: Tensor, step: float) -> tuple[Tensor, Tensor]:
    """Joints ``(N, T, J, 3)`` and rotations ``(N, T, J, 3, 3)`` at the input rate -> the 30 fps
    grid of the motion prior (``step`` input frames per prior frame): positions linearly
    interpolated, rotations from the nearer input frame (differentiable in both)."""
    T = joints.shape[1]
    n = int((T - 1) // step) + 1
    t = torch.arange(n, device=joints.device, dtype=joints.dtype) * step  # (n,) input-frame times
    i0 = t.floor().long().clamp(max=T - 1)
    i1 = (i0 + 1).clamp(max=T - 1)
    a = (t - i0.to(t.dtype))[None, :, None, None]
    j = joints[:, i0] * (1 - a) + joints[:, i1] * a
    near = torch.where(a[0, :, 0, 0] < 0.5, i0, i1)
    return j, R_global[:, near]


def shift_in_time(x: Tensor, shift: Tensor) -> Tensor:
    """``x (N, T, ...)`` sampled at ``t + shift[n, c]`` for every frame ``t`` -> ``(N, C, T, ...)``,
    linearly between the two nearest frames (extrapolated from the end pair beyond the ends);
    differentiable in ``shift (N, C)`` (frames) and ``x``."""
    N, T = x.shape[:2]
    if T < 2:
        return x[:, None].expand((N, shift.shape[1]) + tuple(x.shape[1:]))
    pos = torch.arange(T, device=x.device, dtype=shift.dtype)[None, None] + shift[..., None]  # (N, C, T)
    i0 = pos.detach().floor().long().clamp(0, T - 2)
    a = (pos - i0.to(pos.dtype)).reshape(pos.shape + (1,) * (x.dim() - 2))
    n = torch.arange(N, device=x.device)[:, None, None]
    return x[n, i0] * (1 - a) + x[n, i0 + 1] * a


class FitProblem(nn.Module):
    """Body + cameras of N problems; :meth:`energy` returns ``(total (N,), terms)``."""

    def __init__(self, body: BodyParams, rig: CameraRig):
        super().__init__()
        self.body = body
        self.rig = rig
        self.contacts: Tensor | None = None
        """``(N, T, 4)`` foot contact labels of the contact joints (``fitting/ground.py``; None: none)."""
        self.joint_target: Tensor | None = None
        """``(N, T, 22, 3)`` target joints of :func:`~smartmocap.fitting.energies.joint_target`
        (the smooth stage's smoothed joints, ``fitting/smoothing.py``; None: none)."""

    def groups(self) -> dict[str, list[nn.Parameter]]:
        g = self.body.groups()
        g["cameras"] = list(self.rig.rotation_parameters()) + list(self.rig.center_parameters())
        g["focal"] = list(self.rig.focal_parameters())
        g["time"] = list(self.rig.time_parameters())
        return g

    def posed(self, ctx: EnergyContext, soles: bool = True) -> dict[str, Tensor]:
        """One body evaluation: ``joints (N, T, 22, 3)``, ``kp3d (N, T, K, 3)`` (0 where the body has no
        counterpart), ``R_global (N, T, 22, 3, 3)``, the decoded parameters and, with ``soles``,
        ``soles (N, T, S, 3)`` (the sole vertices, skinned in the same pass)."""
        p = self.body.decode(ctx.pose_prior)
        bm = ctx.body_model
        kp_ids = torch.as_tensor(ctx.keypoint_regressor.vertex_ids, device=ctx.sole_ids.device)
        ids = torch.cat([kp_ids, ctx.sole_ids]) if soles else kp_ids
        joints, points, R_g = bm.joints_points_rotations(p["betas"][:, None], p["global_orient"], p["body_pose"],
                                                         p["transl"], ids)
        P = kp_ids.shape[0]
        kp = ctx.keypoint_regressor(joints, points[..., :P, :])
        kp = torch.where(ctx.keypoint_valid[:, None], kp, torch.zeros_like(kp))
        out = {**p, "joints": joints, "kp3d": kp, "R_global": R_g}
        if soles:
            out["soles"] = points[..., P:, :]
        return out

    def energy(self, data, ctx: EnergyContext, weights: E.EnergyWeights, posed: dict[str, Tensor] | None = None,
               sigma_px: float | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """Total ``(N,)`` and the unweighted terms ``{name: (N,)}``. ``data``: a chunked
        :class:`~smartmocap.fitting.data.FitData` (``kp2d (N, C, T, K, 2)``, ``conf (N, C, T, K)``).
        ``sigma_px``: the reprojection kernel's scale of this phase (None: ``ctx.sigma_px``)."""
        w = weights
        posed = posed if posed is not None else self.posed(ctx)
        R, t = self.rig()  # (N, C, T, 3, 3), (N, C, T, 3)
        K = self.rig.intrinsics()  # (N, C, 3, 3)
        shifts = self.rig.time_shifts()
        kp = posed["kp3d"][:, None] if shifts is None else shift_in_time(posed["kp3d"], shifts)  # (N, 1|C, T, K, 3)
        uv, depth = project(kp, R, t, K[:, :, None], data.dist[None, :, None])
        conf = data.conf * ctx.keypoint_valid
        terms: dict[str, Tensor] = {}
        n_views = float(R.shape[1]) if ctx.views == "sum" else 1.0
        sigma: float | Tensor = ctx.sigma_px if sigma_px is None else float(sigma_px)
        if ctx.agreement > 0 and ctx.robust == "gm":
            sigma = E.agreement_scale(uv, data.kp2d, conf, float(sigma), ctx.agreement, depth=depth)
        if w.w_2d:
            terms["2d"] = n_views * E.reprojection(uv, data.kp2d, conf, ctx.keypoint_weights, ctx.robust, sigma, depth)
        if w.w_motion:
            zeros = torch.zeros_like(posed["betas"])[:, None]
            mean_joints = ctx.body_model(zeros, posed["global_orient"], posed["body_pose"], posed["transl"],
                                         return_vertices=False).joints[..., :22, :]
            R_g = posed["R_global"]
            if abs(ctx.frame_step - 1.0) > 1e-6:
                mean_joints, R_g = resample_to_prior_rate(mean_joints, R_g, ctx.frame_step)
            T = mean_joints.shape[1]
            if T >= ctx.window:
                stride = 1 if T == ctx.window else ctx.motion_stride
                feats = window_features(mean_joints, R_g, ctx.window, stride)
                terms["motion"] = E.motion_prior(feats, ctx.motion_prior, ctx.motion_energy)
        if w.w_pose:
            terms["pose"] = E.pose_prior(self.body.pose_z)
        if w.w_pose_res and self.body.pose_res is not None:
            terms["pose_res"] = E.pose_residual(self.body.pose_res)
        if w.w_betas:
            terms["betas"] = E.betas_prior(posed["betas"])
        if w.w_joint_smooth:
            terms["joint_smooth"] = E.joint_smoothness(posed["joints"])
        if w.w_joint_accel:
            terms["joint_accel"] = E.joint_acceleration(posed["joints"], ctx.fps)
        if w.w_joint_target and self.joint_target is not None:
            terms["joint_target"] = E.joint_target(posed["joints"], self.joint_target)
        if w.w_rot_accel:
            terms["rot_accel"] = E.rotation_acceleration(posed["R_global"], ctx.fps)
        centers = self.rig.centers_w()
        if w.w_cam_orient_smooth or w.w_cam_pos_smooth:
            orient, pos = E.camera_smoothness(R, centers, self.rig.moving)
            terms["cam_orient_smooth"], terms["cam_pos_smooth"] = n_views * orient, n_views * pos
        if w.w_ground:
            feet = torch.cat([posed["joints"][..., list(FOOT_JOINTS), :], posed["kp3d"][..., ctx.foot_points, :],
                              posed["soles"]], -2)
            terms["ground"] = E.ground_penetration(feet)
        if w.w_cam_ground:
            terms["cam_ground"] = E.camera_ground_penetration(centers)
        if self.contacts is not None and (w.w_contact_height or w.w_contact_slide):
            if w.w_contact_height:
                low = sole_min_heights(posed["soles"], ctx.sole_group)  # (N, T, 4) lowest sole vertex per group
                terms["contact_height"] = E.contact_height(low, self.contacts)
            if w.w_contact_slide:
                feet_c = posed["joints"][..., list(CONTACT_INDEX), :]  # (N, T, 4, 3)
                terms["contact_slide"] = E.contact_slide(feet_c, self.contacts)
        total, _ = E.total_energy(terms, w)
        return total, terms
