"""What a user takes away from a fit's motion, against the truth (both in the result.npz schema).

The fitter's accuracy metrics (``eval/world.py``) say how far the joints are; these say whether the
motion could be shipped: is it as smooth as the person, do the feet stand on a level floor, does
the root turn as the person turns. Each fit is read in ITS OWN world (ground z = 0, Z up, the
world frame's definition, docs/FORMATS.md), the truth in its own; only the tilt needs the two
worlds related (:func:`smartmocap.eval.world.world_alignment`).

:func:`motion_report` returns, for one fit (``est``) and its truth (``gt``):

- ``jerk_ratio``: median joint jerk ``|d3x/dt3|`` (over frames and joints) of the fit over the
  truth's;
- ``root_speed_ratio``: median angle (deg) the root turns between frames, fit over truth;
  ``root_speed_deg``, ``root_speed_true_deg`` the two medians;
- ``root_pop_deg``: the largest frame-to-frame root rotation of the fit among the frames where the
  truth turns less than ``POP_CALM_DEG``;
- ``contact_height_cm_median`` / ``_p90``: in the truth's contact samples (HuMoR's rule on the
  truth, ``data/amass.py`` ``foot_contacts``), the distance of the fit's foot from its own ground:
  ``|h|`` of the lowest sole vertex under that contact joint (``data/amass.py`` ``sole_heights``),
  how far a planted foot floats above or sinks into the floor the user sees;
  ``contact_height_true_cm_median`` the truth's own (its feet are not always flat when planted);
- ``foot_pitch_err_cm``: in the truth's toe-contact samples, the median of ``|(heel - toe)_fit -
  (heel - toe)_truth|``, the heights (cm) of the foot's lowest heel and toe sole vertices: whether a
  planted foot is pitched as the person's is (a prior that holds feet toes-down shows here);
- ``skate_ratio``: mean horizontal speed of the fit's foot joints in those samples over the
  truth's (a floor of 1 cm/s on the truth's so a perfectly planted truth does not divide by 0);
- ``tilt_deg``: the angle between the fit's vertical and the truth's (the rotation of the world
  alignment applied to +Z);
- ``joint_err_median_cm``, ``joint_err_p95_cm``, ``joint_err_p95_ratio``: per joint and frame
  distance after the world alignment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from smartmocap.data.amass import CONTACT_INDEX, foot_contacts, sole_heights, sole_offset
from smartmocap.eval.world import world_alignment
from smartmocap.geometry.rotations import axis_angle_to_matrix, geodesic_angle

POP_CALM_DEG = 3.0
"""Frames where the truth's root turns less than this (deg) count for ``root_pop_deg``."""
SKATE_FLOOR_CM_S = 1.0
"""Least truth skate (cm/s) :func:`motion_report` divides by."""


def joint_jerk(joints_w: np.ndarray, fps: float) -> np.ndarray:
    """``joints_w (T, J, 3)`` -> ``(T - 3, J)`` jerk magnitude (m/s^3) from third differences."""
    x = np.asarray(joints_w, np.float64)
    if x.shape[0] < 4:
        return np.zeros((0, x.shape[1]))
    return np.linalg.norm(np.diff(x, n=3, axis=0), axis=-1) * float(fps) ** 3


def root_turn_deg(global_orient: np.ndarray) -> np.ndarray:
    """``global_orient (T, 3)`` axis-angle -> ``(T - 1,)`` degrees the root turns between frames."""
    R = axis_angle_to_matrix(torch.as_tensor(np.asarray(global_orient, np.float64)))
    if R.shape[0] < 2:
        return np.zeros(0)
    return np.degrees(geodesic_angle(R[1:], R[:-1]).numpy())


def tilt_deg(R_align: np.ndarray) -> float:
    """Angle (deg) between ``R_align @ +Z`` and +Z: how far the fit's vertical leans in the truth's world."""
    z = np.asarray(R_align, np.float64)[:, 2]
    return float(np.degrees(np.arccos(np.clip(z[2] / np.linalg.norm(z), -1.0, 1.0))))


def foot_pitch_err_cm(h_fit: np.ndarray, h_true: np.ndarray, contact: np.ndarray) -> float:
    """``h_fit``, ``h_true (T, 4)`` sole heights (m; left heel, left toe, right heel, right toe,
    ``data/amass.py`` ``sole_heights``), ``contact (T, 4)`` the truth's labels -> the median (cm)
    over the frames where a foot's toe is in contact of ``|(heel - toe)_fit - (heel - toe)_truth|``
    (NaN without such a frame)."""
    d = [(h_fit[contact[:, t], h] - h_fit[contact[:, t], t]) - (h_true[contact[:, t], h] - h_true[contact[:, t], t])
         for h, t in ((0, 1), (2, 3))]
    d = np.abs(np.concatenate(d)) * 100.0
    return float(np.median(d)) if d.size else float("nan")


def _horizontal_speed_cm_s(x: np.ndarray, fps: float) -> np.ndarray:
    """``x (T, F, 3)`` -> ``(T, F)`` horizontal speed (cm/s), forward differences, the last repeated."""
    v = np.linalg.norm(np.diff(x[..., :2], axis=0), axis=-1) * fps * 100.0
    return np.concatenate([v, v[-1:]], 0) if len(v) else np.zeros(x.shape[:2])


def motion_report(est: Mapping[str, Any], gt: Mapping[str, Any], body_model, skip: int = 0) -> dict[str, float]:
    """The module docstring's figures of fit ``est`` against truth ``gt`` (same frames) from frame
    ``skip`` on; ``body_model`` gives the truth's toe rest height for its contact labels."""
    fps = float(gt["fps"])
    je = np.asarray(est["joints"], np.float64)[skip:, :22]
    jt = np.asarray(gt["joints"], np.float64)[skip:, :22]
    if je.shape != jt.shape:
        raise ValueError(f"fit joints {je.shape} and truth joints {jt.shape} differ")
    out: dict[str, float] = {}
    jerk_e, jerk_t = np.median(joint_jerk(je, fps)), np.median(joint_jerk(jt, fps))
    out["jerk_ratio"] = float(jerk_e / max(jerk_t, 1e-9))
    turn_e = root_turn_deg(np.asarray(est["global_orient"])[skip:])
    turn_t = root_turn_deg(np.asarray(gt["global_orient"])[skip:])
    out["root_speed_deg"], out["root_speed_true_deg"] = float(np.median(turn_e)), float(np.median(turn_t))
    out["root_speed_ratio"] = out["root_speed_deg"] / max(out["root_speed_true_deg"], 1e-6)
    calm = turn_t < POP_CALM_DEG
    out["root_pop_deg"] = float(turn_e[calm].max()) if calm.any() else 0.0
    sole = sole_offset(body_model, torch.as_tensor(np.asarray(gt["betas"], np.float64)))
    contact = foot_contacts(jt, fps, sole)  # (T, 4) truth contacts
    fe, ft = je[:, list(CONTACT_INDEX)], jt[:, list(CONTACT_INDEX)]
    if contact.any():
        h_fit = sole_heights(body_model, est["betas"], np.asarray(est["global_orient"])[skip:],
                             np.asarray(est["body_pose"])[skip:], np.asarray(est["transl"])[skip:])
        h_true = sole_heights(body_model, gt["betas"], np.asarray(gt["global_orient"])[skip:],
                              np.asarray(gt["body_pose"])[skip:], np.asarray(gt["transl"])[skip:])
        out["contact_height_true_cm_median"] = float(np.median(np.abs(h_true[contact]))) * 100.0
        dz = np.abs(h_fit[contact]) * 100.0
        out["contact_height_cm_median"] = float(np.median(dz))
        out["contact_height_cm_p90"] = float(np.percentile(dz, 90))
        out["foot_pitch_err_cm"] = foot_pitch_err_cm(h_fit, h_true, contact)
        skate_e = _horizontal_speed_cm_s(fe, fps)[contact].mean()
        skate_t = _horizontal_speed_cm_s(ft, fps)[contact].mean()
        out["skate_cm_s"], out["skate_true_cm_s"] = float(skate_e), float(skate_t)
        out["skate_ratio"] = float(skate_e / max(skate_t, SKATE_FLOOR_CM_S))
    else:
        for k in ("contact_height_cm_median", "contact_height_cm_p90", "contact_height_true_cm_median",
                  "foot_pitch_err_cm", "skate_cm_s", "skate_true_cm_s", "skate_ratio"):
            out[k] = float("nan")
    s, R, t = world_alignment(je, jt)
    out["tilt_deg"] = tilt_deg(R)
    err = np.linalg.norm(s * je @ R.T + t - jt, axis=-1) * 100.0
    out["joint_err_median_cm"] = float(np.median(err))
    out["joint_err_p95_cm"] = float(np.percentile(err, 95))
    out["joint_err_p95_ratio"] = out["joint_err_p95_cm"] / max(out["joint_err_median_cm"], 1e-9)
    out["w_mpjpe_cm"] = float(err.mean())
    return out
