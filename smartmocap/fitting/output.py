"""A fit's state as a ``result.npz`` dict (docs/FORMATS.md section 3.1), and stage files.

:func:`make_result` poses the body once (joints, keypoints in the input format), projects the
keypoints into every camera (``kp2d_pred``) and converts rotations to axis-angle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from smartmocap.geometry.cameras import project
from smartmocap.geometry.rotations import matrix_to_axis_angle


def make_result(global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor, betas: torch.Tensor,
                R_w2c: torch.Tensor, t_w2c: torch.Tensor, K: torch.Tensor, data, ctx
                ) -> dict[str, Any]:
    """``global_orient (T, 3, 3)``, ``body_pose (T, 21, 3, 3)``, ``transl (T, 3)``, ``betas (10,)``,
    cameras ``R_w2c (C, T, 3, 3)``, ``t_w2c (C, T, 3)``, ``K (C, 3, 3)``, the (unchunked) fit data
    and energy context -> a dict in the result.npz schema (numpy)."""
    with torch.no_grad():
        bm = ctx.body_model
        dt = bm.v_template.dtype
        dev = bm.v_template.device
        go, bp, tr, b = (x.to(dev, dt) for x in (global_orient, body_pose, transl, betas))
        joints, points = bm.joints_and_points(b, go, bp, tr, ctx.keypoint_regressor.vertex_ids)
        kp = ctx.keypoint_regressor(joints, points)  # (T, K, 3), NaN without a counterpart
        uv, depth = project(torch.nan_to_num(kp)[None], R_w2c.to(dev, dt), t_w2c.to(dev, dt), K.to(dev, dt)[:, None],
                            data.dist.to(dev, dt)[:, None])
        uv = torch.where(torch.isfinite(kp[..., 0])[None, ..., None] & (depth[..., None] > 0), uv,
                         torch.full_like(uv, float("nan")))
    T = go.shape[0]
    obs = torch.cat([data.kp2d, data.conf[..., None]], -1)
    res = {
        "betas": b.cpu().numpy(), "global_orient": matrix_to_axis_angle(go).cpu().numpy(),
        "body_pose": matrix_to_axis_angle(bp).reshape(T, 63).cpu().numpy(), "transl": tr.cpu().numpy(),
        "joints": joints.cpu().numpy(), "keypoints3d": kp.cpu().numpy(),
        "camera_names": np.asarray(data.camera_names), "K": K.detach().cpu().numpy(),
        "R_w2c": R_w2c.detach().cpu().numpy(), "t_w2c": t_w2c.detach().cpu().numpy(),
        "moving": data.moving.cpu().numpy().astype(bool), "frame_ids": data.frame_ids.cpu().numpy().astype(np.int64),
        "fps": np.float32(data.fps), "kp2d_pred": uv.cpu().numpy(), "kp2d_obs": obs.cpu().numpy(),
    }
    return res


def save_stage(out: Path, index: int, name: str, result: dict[str, Any]) -> Path:
    """``out/stages/<index>_<name>.npz`` (replaced when it exists: stages belong to this fit)."""
    from smartmocap.io.results import save_result

    path = Path(out) / "stages" / f"{index}_{name}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    save_result(path, result, overwrite=True)
    return path
