"""The regressor's training task for the shared loop (:func:`smartmocap.train.loop.train_loop`).

A training batch holds motion windows (``synthesis.ParamWindowDataset``); :meth:`RegressorTask.loss`
renders one random view of each (``synthesis.render_views``, seeded from the loop's generator)
and scores the network's estimate against the truth; a validation batch arrives rendered
(:class:`RenderedViews`: fixed views drawn once with a fixed seed).

Loss (weights in :class:`LossWeights`), averaged over frames with a detection:
rotation matrices of the body pose and of the root in the camera frame (squared error),
root-relative 3D joints and keypoints of the predicted body (metres, L2 per point), the root's
depth (``|log z - log z_true|``) and image position (box units), the up direction (squared
error of unit vectors), the reprojection of the predicted body's keypoints onto the true
keypoints seen by the camera (box units, visible points), and the betas (squared error).

Validation metrics, means over frames with a detection (lower is better):
``val_score`` = PA-MPJPE / 6 cm + up error / 5 deg + root orientation error / 10 deg + depth
error / 10 % (each error over the benchmark's target, so 4 = every target just met; selects
``best.pt``), then ``val_pa_mpjpe_cm``, ``val_mpjpe_cm`` (root-relative), ``val_orient_deg``,
``val_up_deg``, ``val_depth_pct``.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import Dataset, default_collate

from smartmocap.geometry.align import procrustes_align
from smartmocap.geometry.rotations import geodesic_angle
from smartmocap.regressor.model import BodyRegressor, RegressorNetConfig
from smartmocap.regressor.synthesis import (
    ParamWindowDataset,
    ViewSamplerConfig,
    body_keypoints,
    render_views,
    union_regressor,
)
from smartmocap.train.checkpoint import Checkpointable

TARGETS = {"pa_mpjpe_cm": 6.0, "up_deg": 5.0, "orient_deg": 10.0, "depth_pct": 10.0}
"""The benchmark's targets; ``val_score`` sums each error over its target."""


@dataclass
class LossWeights:
    """Weights of the regressor's loss terms (module docstring)."""

    pose: float = 1.0
    """Body-pose rotation matrices (squared error, mean over entries)."""
    root: float = 5.0
    """Root orientation in the camera frame (squared error, mean over entries: 15 deg is 0.015)."""
    joints: float = 5.0
    """Root-relative joints and keypoints, metres."""
    depth: float = 1.0
    """``|log z - log z_true|`` of the root."""
    xy: float = 1.0
    """Root image position, box units."""
    up: float = 10.0
    """Up direction (squared error of unit vectors: 10 deg is 0.03)."""
    reproj: float = 1.0
    """Keypoint reprojection, box units."""
    betas: float = 0.05
    """Shape coefficients (squared error)."""


TERMS = ("pose", "root", "joints", "depth", "xy", "up", "reproj", "betas")


def _fmean(x: Tensor, w: Tensor) -> Tensor:
    """Weighted mean of ``x (B, T, ...)`` over all entries with frame weights ``w (B, T)``."""
    x = x.reshape(x.shape[0], x.shape[1], -1).mean(-1)
    x = torch.where(w > 0, x, torch.zeros_like(x))  # frames without truth may hold NaN
    return (x * w).sum() / w.sum().clamp_min(1.0)


def frame_weights(views: dict[str, Tensor]) -> Tensor:
    """``(B, T)`` 1 where a frame has a detection and the pelvis is in front of the camera."""
    return (views["frame_ok"] & (views["transl_c"][..., 2] > 0.1)).float()


def predicted_body(body_model, regressor, pred: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """Camera-frame ``joints (B, T, 22, 3)`` and union ``keypoints (B, T, 28, 3)`` of a decoded estimate."""
    zeros = torch.zeros_like(pred["transl_c"])
    joints, kp = body_keypoints(body_model, regressor, pred["betas"][:, None], pred["global_orient_c"],
                                pred["body_pose"], zeros)
    shift = pred["transl_c"] - joints[:, :, 0]  # put the pelvis where it was estimated
    return joints + shift[:, :, None], kp + shift[:, :, None]


def frame_errors(pred: dict[str, Tensor], joints_pred: Tensor, views: dict[str, Tensor]) -> dict[str, Tensor]:
    """Per-frame errors ``(B, T)`` of a decoded estimate against rendered ``views``: PA-MPJPE and
    root-relative MPJPE (cm, 22 joints), root orientation and up-vector angles (deg), relative
    depth error (%)."""
    jt = views["joints_c"].to(joints_pred.dtype)
    rel_p = joints_pred - joints_pred[:, :, :1]
    rel_t = jt - jt[:, :, :1]
    pa = (procrustes_align(joints_pred, jt) - jt).norm(dim=-1).mean(-1) * 100.0
    mpjpe = (rel_p - rel_t).norm(dim=-1).mean(-1) * 100.0
    orient = torch.rad2deg(geodesic_angle(pred["global_orient_c"], views["global_orient_c"]))
    cos = (pred["up_c"] * views["up_c"]).sum(-1).clamp(-1.0, 1.0)
    up = torch.rad2deg(torch.arccos(cos))
    depth = (pred["depth"] / views["transl_c"][..., 2] - 1.0).abs() * 100.0
    return {"pa_mpjpe_cm": pa, "mpjpe_cm": mpjpe, "orient_deg": orient, "up_deg": up, "depth_pct": depth}


class RenderedViews(Dataset):
    """Fixed views of motion windows, rendered once (the validation set). Items are the
    per-window slices of :func:`render_views`' output."""

    def __init__(self, windows: Dataset, body_model, cfg: ViewSamplerConfig, seed: int, chunk: int = 64):
        rng = np.random.default_rng(seed)
        regressor = union_regressor(body_model)
        parts: list[dict[str, Tensor]] = []
        for s in range(0, len(windows), chunk):
            batch = default_collate([windows[i] for i in range(s, min(s + chunk, len(windows)))])
            views = render_views(batch, body_model, regressor, cfg, rng)
            views["clip"] = batch["clip"]
            parts.append(views)
        self.data = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}

    def __len__(self) -> int:
        return int(self.data["points"].shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {k: v[i] for k, v in self.data.items()}


class RegressorTask:
    """The task object of the shared training loop (:class:`smartmocap.train.task.TrainTask`)."""

    model_class: ClassVar[type[Checkpointable]] = BodyRegressor
    description: ClassVar[str] = "keypoint regressor"
    terms: ClassVar[tuple[str, ...]] = TERMS
    metric_names: ClassVar[tuple[str, ...]] = ("val_score", "val_pa_mpjpe_cm", "val_mpjpe_cm", "val_orient_deg",
                                               "val_up_deg", "val_depth_pct")

    def __init__(self, net: RegressorNetConfig, views: ViewSamplerConfig, weights: LossWeights, body_model,
                 fps: float = 30.0):
        self.net, self.views, self.w = net, views, weights
        self.body_model = body_model  # poses the predictions, on the training device
        self.render_model = body_model  # renders the views, always on the CPU (a copy once the other moves)
        self.regressor = union_regressor(body_model)
        self.fps = fps

    def to(self, device: torch.device) -> RegressorTask:
        if device.type != "cpu":
            self.body_model = copy.deepcopy(self.render_model).to(device)
        return self

    def build_model(self) -> BodyRegressor:
        return BodyRegressor(self.net)

    def kl_weight(self, epoch: float) -> float:
        return 0.0  # not a VAE

    def _views(self, batch: dict[str, Any], device: torch.device, generator: torch.Generator | None) -> dict[str, Tensor]:
        if "points" not in batch:  # motion windows: render a random view of each
            seed = int(torch.randint(0, 2 ** 62, (1,), generator=generator, device=generator.device).item())
            params = {k: batch[k] for k in ("global_orient", "body_pose", "transl")}
            batch = render_views(params, self.render_model, self.regressor, self.views, np.random.default_rng(seed),
                                 self.fps)
        return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}

    def loss(self, model: nn.Module, batch: dict[str, Any], device: torch.device, generator: torch.Generator | None,
             w_kl: float) -> tuple[Tensor, dict[str, Tensor]]:
        v = self._views(batch, device, generator)
        raw = model(v["points"], v["box"], v["frame_ok"])
        pred = BodyRegressor.decode(raw, v["box"])
        w = frame_weights(v)  # (B, T)
        joints_p, kp_p = predicted_body(self.body_model, self.regressor, pred)
        pts_p = torch.cat([joints_p, kp_p], -2)
        pts_t = torch.cat([v["joints_c"], v["kp3d_c"]], -2)
        rel = (pts_p - pts_p[:, :, :1]) - (pts_t - pts_t[:, :, :1])
        scale = v["box"][..., 2].exp()  # (B, T)
        xy_p = pred["transl_c"][..., :2] / pred["depth"][..., None]
        xy_t = v["transl_c"][..., :2] / v["transl_c"][..., 2:]
        # reprojection of the predicted keypoints onto the true ones (visible points only)
        proj_p = kp_p[..., :2] / kp_p[..., 2:].clamp_min(0.05)
        proj_t = v["kp3d_c"][..., :2] / v["kp3d_c"][..., 2:].clamp_min(0.05)
        vis = v["visible"].float() * w[..., None]
        reproj = ((proj_p - proj_t).norm(dim=-1) / scale[..., None] * vis).sum() / vis.sum().clamp_min(1.0)
        terms = {
            "pose": _fmean((pred["body_pose"] - v["body_pose"]) ** 2, w),
            "root": _fmean((pred["global_orient_c"] - v["global_orient_c"]) ** 2, w),
            "joints": _fmean(rel.norm(dim=-1), w),
            "depth": _fmean((pred["depth"].log() - v["transl_c"][..., 2].clamp_min(0.1).log()).abs(), w),
            "xy": _fmean((xy_p - xy_t).norm(dim=-1) / scale, w),
            "up": _fmean((pred["up_c"] - v["up_c"]) ** 2, w),
            "reproj": reproj,
            "betas": ((pred["betas"] - v["betas"]) ** 2).mean(),
        }
        loss = sum(getattr(self.w, k) * terms[k] for k in TERMS)
        return loss, terms

    @torch.no_grad()
    def eval_sums(self, model: BodyRegressor, batch: dict[str, Any], device: torch.device) -> Tensor:
        v = self._views(batch, device, None)
        raw = model(v["points"], v["box"], v["frame_ok"])
        pred = BodyRegressor.decode(raw, v["box"])
        joints_p, _ = predicted_body(self.body_model, self.regressor, pred)
        err = frame_errors(pred, joints_p, v)
        w = frame_weights(v)
        n_f = w.sum(-1).clamp_min(1.0)
        per_item = {k: torch.where(w > 0, e, torch.zeros_like(e)).sum(-1) / n_f for k, e in err.items()}  # (B,)
        score = sum(per_item[k] / t for k, t in TARGETS.items())
        n = (w.sum(-1) > 0).sum().to(torch.float64)  # items with at least one scored frame
        vals = [score.sum()] + [per_item[k].sum() for k in ("pa_mpjpe_cm", "mpjpe_cm", "orient_deg", "up_deg",
                                                            "depth_pct")]
        return torch.stack(vals + [n]).double()

    @classmethod
    def datasets(cls, train_paths: Sequence, val_paths: Sequence, window: int, windows_per_clip: int,
                 val_windows_per_clip: int, views: ViewSamplerConfig, body_model, seed: int
                 ) -> tuple[Dataset, Dataset | None]:
        """Random motion windows of the training clips; fixed rendered views of the validation clips."""
        train = ParamWindowDataset(train_paths, window, windows_per_clip, torch.Generator().manual_seed(seed))
        val = None
        if val_paths:
            vw = ParamWindowDataset(val_paths, window, val_windows_per_clip, torch.Generator().manual_seed(seed + 7919))
            val = RenderedViews(vw, body_model, views, seed + 104729)
        return train, val
