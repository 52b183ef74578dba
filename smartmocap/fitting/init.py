"""Stage 1: a first guess of the body and every camera in one world, from per-view estimates.

Input: one :class:`~smartmocap.regressor.estimates.ViewEstimate` per camera (the keypoint
regressor's or PARE's: root orientation and pelvis position in the camera frame, body pose,
up direction). The body is what the views share: at frame t every camera sees the same root
orientation ``R_w(t)`` and pelvis ``p_w(t)``, so ``R_w2c = R_bc(t) R_w(t)^T`` and
``t_w2c = p_c(t) - R_w2c p_w(t)``. :func:`init_from_views`:

1. **Reference camera**: the static camera with the most confident estimates (else the
   camera with the most). Its rotation comes from its mean up direction (the world's +Z) and
   the body's heading in its first confident frame; its centre is put anywhere (the world is
   re-centred in step 5).
2. **Root orientation** per frame from the cameras placed so far, then every other **static**
   camera's rotation as the confidence-weighted chordal mean over the frames both see of
   ``R_bc(t) R_w(t)^T``, repeated until no camera is left (cameras that share no frame with the
   placed ones stay unplaced). **Moving** cameras get one rotation per frame.
3. **Positions** the same way: the pelvis from the placed cameras, a static camera's
   translation as the median over frames, a moving camera's per frame.
4. **No static camera** (drones, a handheld phone): single-view estimates cannot tell the
   camera's motion from the body's. As the paper does (the decoded mean of the motion latent),
   the body walks straight ahead at the motion prior's mean speed with the heading of its first
   frame; each camera's pose per frame follows from its view of that body.
5. **Body**: per frame the pose-VAE latent averaged over the views (the paper's
   ``theta_init``), betas 0. Frames nobody sees take the nearest frame's estimate. The floor is
   found under the mean-shape body (the rule of the training clips), and the world is then put
   in the ground frame of the first frame (origin under the pelvis, +Y the body's forward).

Everything is numpy float64 here, torch where the body model or priors run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from smartmocap.body.motion import features_to_positions
from smartmocap.data.amass import sole_offset
from smartmocap.data.windows import mean_shape_floor
from smartmocap.geometry.canonical import canonical_transform
from smartmocap.geometry.rotations import matrix_to_axis_angle, project_to_so3
from smartmocap.regressor.estimates import ViewEstimate
from smartmocap.regressor.normalize import fill_nearest


@dataclass
class SequenceInit:
    """The initial body and cameras of a whole sequence, in the ground frame (numpy float64)."""

    R_w2c: np.ndarray
    """(C, T, 3, 3)."""
    t_w2c: np.ndarray
    """(C, T, 3)."""
    global_orient: np.ndarray
    """(T, 3, 3) root orientation, body -> world."""
    transl: np.ndarray
    """(T, 3) SMPL translation."""
    pose_z: np.ndarray
    """(T, Z) pose-VAE latent."""
    betas: np.ndarray
    """(10,)."""
    placed: np.ndarray
    """(C,) bool: cameras the views could place."""
    info: dict = field(default_factory=dict)


def chordal_mean(R: np.ndarray, w: np.ndarray | None = None, axis: int = 0) -> np.ndarray:
    """Weighted chordal L2 mean of rotations ``R (..., M, 3, 3)`` over ``axis`` (of the leading
    dims) -> ``(..., 3, 3)``: the weighted sum projected to SO(3) (``geometry.rotations.project_to_so3``).

    The same mean as :func:`smartmocap.fitting.rig.average_rotations` (torch, unweighted, masked),
    kept apart on purpose: numpy's ``einsum`` and torch's ``sum`` add in different orders, so
    either one in the other's place changes the fit's last digits."""
    R = np.moveaxis(np.asarray(R, dtype=np.float64), axis, -3)
    w = np.ones(R.shape[:-2]) if w is None else np.moveaxis(np.asarray(w, dtype=np.float64), axis, -1)
    M = np.einsum("...m,...mij->...ij", w, R)
    return project_to_so3(torch.from_numpy(M)).numpy()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True).clip(1e-12)


def _fill_nearest(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``x (T, ...)`` with rows where ``ok (T,)`` is False set to the nearest ok row
    (``regressor.normalize.fill_nearest``, the rule the regressor's input uses)."""
    if ok.all() or not ok.any():
        return x
    flat = torch.from_numpy(np.ascontiguousarray(x).reshape(len(ok), -1))
    return fill_nearest(flat, torch.from_numpy(np.asarray(ok, dtype=bool))).numpy().reshape(x.shape)


def camera_from_up_and_heading(up_c: np.ndarray, forward_c: np.ndarray) -> np.ndarray:
    """World-to-camera rotation whose world +Z is ``up_c (3,)`` and whose world +Y is the ground
    projection of ``forward_c (3,)`` (both in camera coordinates) -> ``(3, 3)``."""
    z = _unit(up_c)
    y = forward_c - (forward_c @ z) * z
    if np.linalg.norm(y) < 1e-6:  # looking straight along the body's forward: any heading
        y = np.array([0.0, 0.0, 1.0]) - z[2] * z
    y = _unit(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)  # columns: the world axes in camera coordinates


def init_from_views(views: list[ViewEstimate], moving: np.ndarray, body_model, pose_vae, motion_prior=None,
                    fps: float = 30.0) -> SequenceInit:
    """The stage-1 guess (module docstring). ``moving (C,)`` bool."""
    C, T = len(views), views[0].num_frames
    conf = np.stack([np.nan_to_num(v.conf) for v in views]).astype(np.float64)  # (C, T)
    ok = conf > 0
    Rb = np.stack([v.global_orient_c for v in views]).astype(np.float64)  # (C, T, 3, 3) body -> camera
    P = np.stack([v.transl_c for v in views]).astype(np.float64)  # (C, T, 3) pelvis in camera
    U = np.stack([v.up_c for v in views]).astype(np.float64)
    moving = np.asarray(moving, dtype=bool)
    if not ok.any():
        raise ValueError("no view has a usable estimate in any frame")
    score = conf.sum(1)
    static_score = np.where(~moving, score, 0.0)
    ref = int(np.argmax(static_score)) if static_score.max() > 0 else int(np.argmax(score))
    ref_static = not moving[ref]
    R_w2c = np.full((C, T, 3, 3), np.nan)
    t_w2c = np.full((C, T, 3), np.nan)
    placed = np.zeros(C, dtype=bool)
    R_w = np.full((T, 3, 3), np.nan)
    p_w = np.full((T, 3), np.nan)
    info: dict = {"reference_camera": ref, "reference_static": bool(ref_static)}

    if ref_static:
        w = conf[ref, ok[ref]]
        up = _unit((U[ref, ok[ref]] * w[:, None]).sum(0))
        t0 = int(np.flatnonzero(ok[ref])[0])
        R_ref = camera_from_up_and_heading(up, Rb[ref, t0][:, 2])
        R_w2c[ref] = R_ref
        t_w2c[ref] = 0.0
        placed[ref] = True
        for _ in range(C):  # place static cameras through the frames they share with placed ones
            R_w, seen_r = _root_orientation(Rb, R_w2c, conf, placed & ~moving)
            progress = False
            for c in np.flatnonzero(~placed & ~moving):
                both = ok[c] & seen_r
                if not both.any():
                    continue
                rel = np.einsum("tij,tkj->tik", Rb[c, both], R_w[both])  # R_bc R_w^T
                R_w2c[c] = chordal_mean(rel, conf[c, both])
                placed[c] = True
                progress = True
            if not progress:
                break
        R_w, seen_r = _root_orientation(Rb, R_w2c, conf, placed & ~moving)
        for _ in range(C):  # translations of the static cameras, same order of discovery
            p_w, seen_p = _pelvis(P, R_w2c, t_w2c, conf, placed & ~moving & np.isfinite(t_w2c[:, 0, 0]))
            progress = False
            for c in np.flatnonzero(placed & ~moving & ~np.isfinite(t_w2c[:, 0, 0])):
                both = ok[c] & seen_p
                if not both.any():
                    continue
                t_w2c[c] = np.median(P[c, both] - np.einsum("ij,tj->ti", R_w2c[c, 0], p_w[both]), axis=0)
                progress = True
            if not progress:
                break
        placed &= np.isfinite(t_w2c[:, 0, 0]) | moving
        p_w, seen_p = _pelvis(P, R_w2c, t_w2c, conf, placed & ~moving)
        seen = seen_r & seen_p
        R_w = np.where(seen[:, None, None], R_w, np.nan)
        p_w = np.where(seen[:, None], p_w, np.nan)
    else:
        info["body_trajectory"] = "prior mean walk"
        seen = ok.any(0)
        # body: heading of its first seen frame (+Y), upright, walking straight at the prior's mean speed
        speed = _prior_mean_speed(motion_prior, fps)
        t = np.arange(T) / fps
        p_w = np.stack([np.zeros(T), speed * (t - t[0]), np.full(T, 0.93)], -1)
        # root orientation: the reference view's body orientation relative to gravity, heading +Y
        R_w = np.full((T, 3, 3), np.nan)
        for tt in np.flatnonzero(ok[ref]):
            Rc = camera_from_up_and_heading(U[ref, tt], Rb[ref, tt][:, 2])
            R_w[tt] = Rc.T @ Rb[ref, tt]
        has = np.isfinite(R_w[:, 0, 0])
        R_w = _fill_nearest(R_w, has)
    R_w = _fill_nearest(R_w, np.isfinite(R_w[:, 0, 0]))
    p_w = _fill_nearest(p_w, np.isfinite(p_w[:, 0]))

    # moving cameras: per frame from their view of the body
    for c in np.flatnonzero(moving):
        fr = ok[c]
        if not fr.any():
            continue
        Rc = np.einsum("tij,tkj->tik", Rb[c, fr], R_w[fr])
        tc = P[c, fr] - np.einsum("tij,tj->ti", Rc, p_w[fr])
        R_w2c[c, fr], t_w2c[c, fr] = Rc, tc
        R_w2c[c] = _fill_nearest(R_w2c[c], fr)
        t_w2c[c] = _fill_nearest(t_w2c[c], fr)
        placed[c] = True
    info["placed"] = placed.tolist()
    info["frames_without_estimate"] = int((~seen).sum())

    # body pose: the views' pose-VAE latents averaged per frame
    pose_z = _mean_pose_latent(views, conf, pose_vae)
    betas = np.zeros(10)
    with torch.no_grad():
        rest_pelvis = body_model.rest_joints(torch.zeros(10, dtype=body_model.v_template.dtype))[0].double().numpy()
    transl = p_w - rest_pelvis
    init = SequenceInit(R_w2c, t_w2c, R_w, transl, pose_z, betas, placed, info)
    return to_ground_frame(init, body_model, pose_vae, fps)


def _root_orientation(Rb, R_w2c, conf, cams) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the confidence-weighted chordal mean over ``cams`` of ``R_w2c^T R_bc`` -> ``(T, 3, 3)``, seen ``(T,)``."""
    idx = np.flatnonzero(cams)
    w = np.where(conf[idx] > 0, conf[idx], 0.0)  # (Ci, T)
    seen = w.sum(0) > 0
    Rw = np.einsum("ctji,ctjk->ctik", np.nan_to_num(R_w2c[idx]), np.nan_to_num(Rb[idx]))  # (Ci, T, 3, 3)
    out = np.full(Rb.shape[1:], np.nan)
    if seen.any():
        out[seen] = chordal_mean(Rw[:, seen], w[:, seen], axis=0)
    return out, seen


def _pelvis(P, R_w2c, t_w2c, conf, cams) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the confidence-weighted mean over ``cams`` of ``R^T (p_c - t)`` -> ``(T, 3)``, seen ``(T,)``."""
    T = P.shape[1]
    num, den = np.zeros((T, 3)), np.zeros(T)
    for c in np.flatnonzero(cams):
        w = np.where(conf[c] > 0, conf[c], 0.0)
        pw = np.einsum("tji,tj->ti", R_w2c[c], np.nan_to_num(P[c]) - t_w2c[c])
        num += w[:, None] * np.nan_to_num(pw)
        den += w
    seen = den > 0
    out = np.where(seen[:, None], num / np.maximum(den, 1e-12)[:, None], np.nan)
    return out, seen


def _pelvis_from_rays(P, R_w2c, t_w2c, conf, min_angle_deg: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the point nearest (weighted least squares) to the cameras' rays through their
    estimated pelvis, where two or more rays at least ``min_angle_deg`` apart see it: the views'
    pelvis DIRECTIONS are far more accurate than their depths. -> ``(T, 3)``, ``ok (T,)``."""
    C, T = conf.shape
    A = np.zeros((T, 3, 3))
    b = np.zeros((T, 3))
    dirs = np.full((C, T, 3), np.nan)
    for c in range(C):
        w = np.where(conf[c] > 0, conf[c], 0.0)
        if not w.any() or not np.isfinite(R_w2c[c]).all():
            continue
        d = _unit(np.einsum("tji,tj->ti", R_w2c[c], np.nan_to_num(P[c])))  # R^T p_c: world ray direction
        o = -np.einsum("tji,tj->ti", R_w2c[c], t_w2c[c])  # camera centre
        M = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A += w[:, None, None] * M
        b += w[:, None] * np.einsum("tij,tj->ti", M, o)
        dirs[c] = np.where((w > 0)[:, None], d, np.nan)
    # a frame counts where two seen rays are at least min_angle apart
    d = np.nan_to_num(dirs)  # unseen: zero vectors, |cos| 0 ...
    seen = np.isfinite(dirs[..., 0])
    cos = np.abs(np.einsum("atk,btk->tab", d, d))  # (T, C, C)
    pair = seen.T[:, :, None] & seen.T[:, None, :]  # ... so only seen pairs count
    ok = (pair & (cos < np.cos(np.radians(min_angle_deg)))).any((1, 2))
    out = np.full((T, 3), np.nan)
    if ok.any():
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out, ok


def _prior_mean_speed(motion_prior, fps: float) -> float:
    """Ground speed (m/s) of the motion prior's decoded zero latent (0 without a prior)."""
    if motion_prior is None:
        return 0.0
    with torch.no_grad():
        x = motion_prior.decode(torch.zeros(1, motion_prior.cfg.latent))
    p = features_to_positions(x.reshape(1, -1, 22, 9))[0, :, 0].double().numpy()  # (25, 3)
    return float(np.linalg.norm(p[-1, :2] - p[0, :2]) / ((len(p) - 1) / fps))


def _mean_pose_latent(views: list[ViewEstimate], conf: np.ndarray, pose_vae) -> np.ndarray:
    """``(T, Z)``: per frame the confidence-weighted mean of the views' pose-VAE means."""
    C, T = conf.shape
    Z = pose_vae.cfg.latent
    num, den = np.zeros((T, Z)), np.zeros(T)
    for c, v in enumerate(views):
        fr = conf[c] > 0
        if not fr.any():
            continue
        aa = matrix_to_axis_angle(torch.as_tensor(v.body_pose[fr], dtype=torch.float32))
        with torch.no_grad():
            z = pose_vae.mu(aa).double().numpy()
        num[fr] += conf[c, fr, None] * z
        den[fr] += conf[c, fr]
    z = np.where(den[:, None] > 0, num / np.maximum(den, 1e-12)[:, None], 0.0)
    return _fill_nearest(z, den > 0)


def to_ground_frame(init: SequenceInit, body_model, pose_vae, fps: float) -> SequenceInit:
    """Put the floor under the mean-shape body at z = 0 and the world in the first frame's
    ground frame (origin under the pelvis, +Y the body's forward); cameras follow."""
    dt = body_model.v_template.dtype
    with torch.no_grad():
        bp = pose_vae.decode_matrot(torch.as_tensor(init.pose_z, dtype=torch.float32)).to(dt)
        out = body_model(torch.zeros(10, dtype=dt), torch.as_tensor(init.global_orient, dtype=dt), bp,
                         torch.as_tensor(init.transl, dtype=dt), return_vertices=False)
    joints = out.joints[:, :22]
    floor = mean_shape_floor(joints, fps, sole_offset(body_model))
    Rg, tg = canonical_transform(torch.as_tensor(init.global_orient[0]), joints[0, 0].double())
    R, t = Rg.numpy(), tg.numpy()
    t = t - np.array([0.0, 0.0, floor])
    return apply_world_transform(init, R, t, body_model)


def apply_world_transform(init: SequenceInit, R: np.ndarray, t: np.ndarray, body_model) -> SequenceInit:
    """``x' = R x + t`` for the body and cameras of ``init`` (SMPL's transl moves with its pelvis)."""
    with torch.no_grad():
        rest_pelvis = body_model.rest_joints(torch.zeros(10, dtype=body_model.v_template.dtype))[0].double().numpy()
    pelvis = init.transl + rest_pelvis
    pelvis2 = pelvis @ R.T + t
    R_w2c = np.einsum("ctij,kj->ctik", init.R_w2c, R)  # R_w2c R^T
    t_w2c = init.t_w2c - np.einsum("ctij,j->cti", R_w2c, t)
    return SequenceInit(R_w2c=R_w2c, t_w2c=t_w2c, global_orient=np.einsum("ij,tjk->tik", R, init.global_orient),
                        transl=pelvis2 - rest_pelvis, pose_z=init.pose_z, betas=init.betas, placed=init.placed,
                        info=init.info)


def init_with_cameras(views: list[ViewEstimate], R_w2c: np.ndarray, t_w2c: np.ndarray, body_model, pose_vae
                      ) -> SequenceInit:
    """Stage 1 with known cameras (``R_w2c (C, T, 3, 3)``, ``t_w2c (C, T, 3)``, the calibrated
    oracle): the body's root orientation and pelvis per frame from every view through its camera,
    in the cameras' world (left as it is)."""
    C = len(views)
    conf = np.stack([np.nan_to_num(v.conf) for v in views]).astype(np.float64)
    Rb = np.stack([v.global_orient_c for v in views]).astype(np.float64)
    P = np.stack([v.transl_c for v in views]).astype(np.float64)
    cams = np.ones(C, dtype=bool)
    R_w, seen_r = _root_orientation(Rb, R_w2c, conf, cams)
    p_w, seen_p = _pelvis(P, R_w2c, t_w2c, conf, cams)
    p_rays, seen_rays = _pelvis_from_rays(P, R_w2c, t_w2c, conf)
    p_w = np.where(seen_rays[:, None], p_rays, p_w)  # two or more views: their rays meet; else depth
    if not seen_r.any():
        raise ValueError("no view has a usable estimate in any frame")
    R_w = _fill_nearest(R_w, seen_r)
    p_w = _fill_nearest(p_w, seen_p)
    with torch.no_grad():
        rest_pelvis = body_model.rest_joints(torch.zeros(10, dtype=body_model.v_template.dtype))[0].double().numpy()
    return SequenceInit(np.asarray(R_w2c, dtype=np.float64), np.asarray(t_w2c, dtype=np.float64), R_w, p_w - rest_pelvis,
                        _mean_pose_latent(views, conf, pose_vae), np.zeros(10), cams,
                        {"reference_camera": None, "frames_without_estimate": int((~seen_r).sum())})


def rotation_to_z(g: np.ndarray) -> np.ndarray:
    """The smallest rotation ``R (3, 3)`` with ``R @ unit(g) = +Z``."""
    g = _unit(np.asarray(g, dtype=np.float64))
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(g, z), float(g @ z)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def init_from_mvg(views: list[ViewEstimate], R_w2c: np.ndarray, t_w2c: np.ndarray, moving: np.ndarray, body_model,
                  pose_vae, fps: float = 30.0) -> SequenceInit:
    """Stage 1 from multi-view geometry (``fitting/mvg.py``: the cameras' relative poses from the
    keypoints, metric through the body's limb lengths) plus the views: the world's up is the
    regressed up direction averaged over the static cameras and frames, the body is placed through
    the cameras (:func:`init_with_cameras`), then the floor and the ground frame (:func:`to_ground_frame`)."""
    conf = np.stack([np.nan_to_num(v.conf) for v in views]).astype(np.float64)
    U = np.stack([v.up_c for v in views]).astype(np.float64)
    g = np.zeros(3)
    for c in np.flatnonzero(~np.asarray(moving, dtype=bool)):
        fr = conf[c] > 0
        if fr.any():
            g += (conf[c, fr, None] * np.einsum("tji,tj->ti", R_w2c[c, fr], U[c, fr])).sum(0)  # R^T up_c
    if np.linalg.norm(g) < 1e-9:
        raise ValueError("no static view has an up-direction estimate")
    Rg = rotation_to_z(g)
    R2 = np.einsum("ctij,kj->ctik", R_w2c, Rg)  # the same cameras in the gravity-aligned world
    init = init_with_cameras(views, R2, t_w2c, body_model, pose_vae)
    init.info.update({"up_from_static_views": True})
    return to_ground_frame(init, body_model, pose_vae, fps)


MVG_AGREEMENT_DEG = 25.0
"""Largest angle between a static camera's rotation relative to the reference from multi-view
geometry and from the views' body orientations for the geometry to be trusted."""


def mvg_agrees_with_views(views: list[ViewEstimate], R_w2c: np.ndarray, moving: np.ndarray) -> tuple[bool, float]:
    """Whether multi-view geometry's static cameras agree with what the views say of their
    relative rotations (``R_c R_ref^T`` against the mean of ``R_bc_c R_bc_ref^T`` over shared
    frames), and the median angle (deg) over the static cameras other than the reference. A
    two-view reconstruction can reproject well and still be a wrong, distorted one; the views'
    body orientations (~10 deg accurate) expose that. The median, not the worst camera: with many
    cameras one view's regressed orientation can be 25-30 deg off while the geometry is exact."""
    static = np.flatnonzero(~np.asarray(moving, dtype=bool))
    conf = np.stack([np.nan_to_num(v.conf) for v in views])
    ref = int(static[np.argmax(conf[static].sum(1))])
    angles = []
    for c in static:
        if c == ref:
            continue
        both = (conf[c] > 0) & (conf[ref] > 0)
        if not both.any():
            continue
        rel_v = chordal_mean(np.einsum("tij,tkj->tik", views[c].global_orient_c[both].astype(np.float64),
                                       views[ref].global_orient_c[both].astype(np.float64)), conf[c, both] * conf[ref, both])
        rel_m = R_w2c[c, 0] @ R_w2c[ref, 0].T
        cos = np.clip((np.trace(rel_v.T @ rel_m) - 1) / 2, -1.0, 1.0)
        angles.append(float(np.degrees(np.arccos(cos))))
    median = float(np.median(angles)) if angles else 0.0
    return median <= MVG_AGREEMENT_DEG, median
