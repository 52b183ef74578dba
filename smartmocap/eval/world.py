"""World-aligned errors of a fit against the truth (both in the result.npz schema).

:func:`world_alignment` finds the one similarity transform ``x_true ~ s R x_est + t`` that
best maps the estimated joints of every frame onto the true ones (Umeyama over all frames);
:func:`world_errors` then reports, in that aligned world:

- ``w_mpjpe_cm``: mean joint error over all frames (22 joints);
- ``pa_mpjpe_cm``: mean joint error after a per-frame similarity alignment;
- ``scale``: the ``s`` the alignment needed (1 = the fit's size was right);
- ``camera_position_cm``: per camera, mean distance between the aligned and true camera centres
  (static cameras: one pose; moving: over frames);
- ``camera_orientation_rad``: per camera, mean geodesic angle between aligned and true rotations;
- ``root_position_cm``, ``root_orientation_rad``: the pelvis and root orientation per frame.

The paper's own metrics (canonicalized at the first evaluated frame) are the evaluation issue's;
these are the fitter benchmark's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from smartmocap.geometry.align import procrustes, procrustes_align
from smartmocap.geometry.rotations import axis_angle_to_matrix, geodesic_angle


def _t(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def world_alignment(joints_est: np.ndarray, joints_true: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, R (3, 3), t (3,))`` with ``x_true ~ s R x_est + t`` over all frames' joints ``(T, J, 3)``."""
    s, R, t = procrustes(_t(joints_est).reshape(-1, 3), _t(joints_true).reshape(-1, 3))
    return float(s), R.numpy(), t.numpy()


def world_errors(est: Any, gt: Any) -> dict[str, Any]:
    """Errors of result ``est`` against truth ``gt`` (mappings with result.npz keys, same cameras
    and frames) in the world-aligned frame (module docstring)."""
    je, jt = _t(est["joints"]), _t(gt["joints"])
    s, R, t = world_alignment(je.numpy(), jt.numpy())
    Rt, tt = torch.as_tensor(R), torch.as_tensor(t)
    ja = s * je @ Rt.T + tt
    out: dict[str, Any] = {"scale": s}
    out["w_mpjpe_cm"] = float((ja - jt).norm(dim=-1).mean() * 100)
    out["pa_mpjpe_cm"] = float((procrustes_align(je, jt) - jt).norm(dim=-1).mean() * 100)
    out["root_position_cm"] = float((ja[:, 0] - jt[:, 0]).norm(dim=-1).mean() * 100)
    Ro_e = Rt @ axis_angle_to_matrix(_t(est["global_orient"]))
    Ro_t = axis_angle_to_matrix(_t(gt["global_orient"]))
    out["root_orientation_rad"] = float(geodesic_angle(Ro_e, Ro_t).mean())
    # cameras: centre c = -R_w2c^T t_w2c; aligned c' = s R c + t; R_w2c' = R_w2c R^T
    Re, te = _t(est["R_w2c"]), _t(est["t_w2c"])
    Rg, tg = _t(gt["R_w2c"]), _t(gt["t_w2c"])
    ce = -(Re.transpose(-1, -2) @ te[..., None])[..., 0]
    cg = -(Rg.transpose(-1, -2) @ tg[..., None])[..., 0]
    ca = s * ce @ Rt.T + tt
    out["camera_position_cm"] = ((ca - cg).norm(dim=-1).mean(-1) * 100).tolist()
    out["camera_orientation_rad"] = geodesic_angle(Re @ Rt.T, Rg).mean(-1).tolist()
    return out
