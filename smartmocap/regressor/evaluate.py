"""Per-view errors of regressor estimates against a synthetic scene's truth (``gt.npz``).

:func:`view_truth` expresses the truth in camera ``c``'s frame; :func:`view_errors` compares a
:class:`~smartmocap.regressor.estimates.ViewEstimate` with it, frame by frame, over the frames
with an estimate and the pelvis in front of the camera:

- ``pa_mpjpe_cm``: 22 joints after a per-frame similarity (Procrustes) alignment;
- ``mpjpe_cm``: 22 joints, root (pelvis) aligned;
- ``orient_deg``: geodesic angle between the estimated and true root orientation in the camera frame;
- ``up_deg``: angle between the estimated and true up direction in the camera frame;
- ``depth_pct``: ``|z / z_true - 1|`` of the pelvis, percent.

The estimated joints are the body model posed by the estimate (its betas, root orientation and
body pose) with the pelvis moved to the estimated position.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from smartmocap.geometry.align import procrustes_align
from smartmocap.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from smartmocap.regressor.estimates import ViewEstimate

METRICS = ("pa_mpjpe_cm", "mpjpe_cm", "orient_deg", "up_deg", "depth_pct")


def view_truth(gt: Any, c: int) -> dict[str, np.ndarray]:
    """Camera ``c``'s view of the truth of a ``gt.npz`` (mapping): ``joints_c (T, 22, 3)``,
    ``global_orient_c (T, 3, 3)``, ``up_c (T, 3)``, ``transl_c (T, 3)`` (pelvis)."""
    R = np.asarray(gt["R_w2c"][c], dtype=np.float64)  # (T, 3, 3)
    t = np.asarray(gt["t_w2c"][c], dtype=np.float64)
    joints_c = np.einsum("tij,tkj->tki", R, np.asarray(gt["joints"], dtype=np.float64)) + t[:, None]
    R_go = axis_angle_to_matrix(torch.as_tensor(np.asarray(gt["global_orient"], dtype=np.float64))).numpy()
    return {"joints_c": joints_c, "global_orient_c": R @ R_go, "up_c": R[:, :, 2], "transl_c": joints_c[:, 0]}


def estimate_joints(view: ViewEstimate, body_model) -> np.ndarray:
    """``(T, 22, 3)`` camera-frame joints of the body an estimate describes (NaN where it has none)."""
    T = view.num_frames
    ok = view.conf > 0
    out = np.full((T, 22, 3), np.nan)
    if not ok.any():
        return out
    f = torch.float32
    with torch.no_grad():
        res = body_model(torch.as_tensor(view.betas, dtype=f), torch.as_tensor(view.global_orient_c[ok], dtype=f),
                         torch.as_tensor(view.body_pose[ok], dtype=f), torch.zeros(int(ok.sum()), 3),
                         return_vertices=False)
    j = res.joints[:, :22].double().numpy()
    out[ok] = j - j[:, :1] + view.transl_c[ok][:, None].astype(np.float64)
    return out


def view_errors(view: ViewEstimate, truth: dict[str, np.ndarray], body_model) -> dict[str, np.ndarray]:
    """Per-frame errors (module docstring) over the scored frames: each ``(N,)``; plus ``frames``
    (the scored frame indices) and ``coverage`` (scored / frames with the pelvis in front)."""
    front = truth["transl_c"][:, 2] > 0.1
    ok = (view.conf > 0) & front
    out: dict[str, np.ndarray] = {"frames": np.flatnonzero(ok)}
    out["coverage"] = np.array(ok.sum() / max(int(front.sum()), 1))
    if not ok.any():
        for k in METRICS:
            out[k] = np.zeros(0)
        return out
    jp = torch.as_tensor(estimate_joints(view, body_model)[ok])
    jt = torch.as_tensor(truth["joints_c"][ok])
    out["pa_mpjpe_cm"] = ((procrustes_align(jp, jt) - jt).norm(dim=-1).mean(-1) * 100).numpy()
    out["mpjpe_cm"] = (((jp - jp[:, :1]) - (jt - jt[:, :1])).norm(dim=-1).mean(-1) * 100).numpy()
    Rp = torch.as_tensor(view.global_orient_c[ok], dtype=torch.float64)
    Rt = torch.as_tensor(truth["global_orient_c"][ok])
    out["orient_deg"] = torch.rad2deg(geodesic_angle(Rp, Rt)).numpy()
    up_p, up_t = view.up_c[ok].astype(np.float64), truth["up_c"][ok]
    cos = (up_p * up_t).sum(-1) / (np.linalg.norm(up_p, axis=-1) * np.linalg.norm(up_t, axis=-1))
    out["up_deg"] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    out["depth_pct"] = np.abs(view.transl_c[ok, 2] / truth["transl_c"][ok, 2] - 1.0) * 100
    return out
