"""Running the regressor (or reading PARE outputs) on every view of a sequence.

:func:`regress_keypoints` runs a trained :class:`~smartmocap.regressor.model.BodyRegressor` on
stacked views ``kp2d (C, T, K, 3)`` of one keypoint format in one batch: the network is fully
convolutional in time, so a whole sequence is one forward pass per view (no windows, no seams).
:func:`regress_sequence` does that for a loaded sequence and, per camera, prefers PARE's output
where ``regressor/<camera>/`` holds one (``pare.py``), as the paper does; this is the function
the fitter's initialization calls.

A frame's confidence is ``mean confidence of its detected points x detected fraction of the
format's points`` (0 where the frame has fewer than ``normalize.MIN_POINTS`` points); frames
with confidence 0 are NaN in every estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from smartmocap.body.model import load_body_model
from smartmocap.io.formats import KeypointFormat, get_format, overlap_format
from smartmocap.regressor.estimates import ViewEstimate, empty_view
from smartmocap.regressor.layout import UNION_NAMES, to_union, union_index
from smartmocap.regressor.model import BodyRegressor, load_regressor
from smartmocap.regressor.normalize import normalize_keypoints
from smartmocap.regressor.pare import find_pare_file, pare_view


@torch.no_grad()
def regress_keypoints(model: BodyRegressor, kp2d: np.ndarray, fmt: str | KeypointFormat, K: np.ndarray,
                      dist: np.ndarray | None = None) -> list[ViewEstimate]:
    """Estimates of C views. ``kp2d (C, T, K, 3)`` pixels + confidence in format ``fmt``,
    ``K (C, 3, 3)``, ``dist (C, 5) | None`` -> one :class:`ViewEstimate` per view."""
    p = next(model.parameters())
    dev, dt = p.device, torch.float32
    kp = to_union(torch.as_tensor(np.asarray(kp2d), dtype=dt), fmt).to(dev)  # (C, T, 28, 3)
    Kt = torch.as_tensor(np.asarray(K), dtype=dt, device=dev)
    dt_dist = None if dist is None else torch.as_tensor(np.asarray(dist), dtype=dt, device=dev)
    points, box, ok = normalize_keypoints(kp, Kt, dt_dist)
    was = model.training
    model.eval()
    pred = BodyRegressor.decode(model(points, box, ok), box)
    model.train(was)
    n_fmt = len(union_index(fmt))
    conf_pts = kp[..., 2].clamp(0, 1)
    det = conf_pts > 0
    mean_conf = (conf_pts * det).sum(-1) / det.sum(-1).clamp_min(1)
    conf = (mean_conf * det.sum(-1) / n_fmt * ok).cpu().numpy().astype(np.float32)  # (C, T)
    out = []
    for c in range(kp.shape[0]):
        if not bool(ok[c].any()):
            out.append(empty_view(kp.shape[1]))
            continue
        bad = ~ok[c].cpu().numpy()
        est = {k: _masked(pred[k][c], bad) for k in ("global_orient_c", "transl_c", "body_pose", "up_c")}
        out.append(ViewEstimate(**est,
                                betas=pred["betas"][c].float().cpu().numpy().astype(np.float32),
                                conf=conf[c], source="regressor"))
    return out


def _masked(x: torch.Tensor, bad: np.ndarray) -> np.ndarray:
    """``x (T, ...)`` as float32 numpy with NaN in the frames ``bad (T,)``."""
    a = x.float().cpu().numpy().astype(np.float32).copy()
    a[bad] = np.nan
    return a


@dataclass
class RegressInfo:
    """How each view was estimated (``summary.json`` of ``smartmocap regress``)."""

    views: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per camera: ``source`` ("regressor" | "pare"), ``frames_with_estimate``, and for PARE the file
    and person read."""


def regress_sequence(seq, model: BodyRegressor | None = None, use_pare: bool = True, body_model=None
                     ) -> tuple[list[ViewEstimate], RegressInfo]:
    """Per-view estimates of a loaded :class:`smartmocap.io.sequence.Sequence`, in its camera
    order: PARE's output where ``regressor/<camera>/`` holds one (and ``use_pare``), else the
    regressor (``model``; default the shipped weights)."""
    names = list(seq.camera_names)
    views: list[ViewEstimate | None] = [None] * len(names)
    info = RegressInfo()
    for c, name in enumerate(names):
        folder = seq.regressor_dir.get(name) if use_pare else None
        path = find_pare_file(folder) if folder is not None else None
        if path is None:
            continue
        if body_model is None:
            body_model = load_body_model("standin")
        v, pinfo = pare_view(path, seq.cameras[name].K, seq.frame_ids, body_model)
        views[c] = v
        info.views[name] = {"source": "pare", **{k: (str(x) if k == "file" else x) for k, x in pinfo.items()}}
    todo = [c for c, v in enumerate(views) if v is None]
    if todo:
        if model is None:
            model = load_regressor()
        K = np.stack([seq.cameras[names[c]].K for c in todo])
        dist = np.stack([seq.cameras[names[c]].dist5 for c in todo])
        fmt = seq.keypoint_format if isinstance(seq.keypoint_format, KeypointFormat) else get_format(seq.keypoint_format)
        fmt, cols = overlap_format(fmt, UNION_NAMES)  # e.g. MEDIAPIPE_POSE_33: the 21 points the union knows
        for c, v in zip(todo, regress_keypoints(model, seq.kp2d_obs[todo][..., cols, :], fmt, K, dist)):
            views[c] = v
            info.views[names[c]] = {"source": "regressor"}
    for name, v in zip(names, views):
        info.views[name]["frames_with_estimate"] = int((v.conf > 0).sum())
    return [v for v in views if v is not None], info

