"""The keypoint-to-body regressor: a temporal convolution network over one view's keypoints.

Input per frame (``normalize.py``): 28 union points ``(x_rel, y_rel, conf)``, the detection box
``(c_x, c_y, log s)`` and whether the frame has a detection. A per-frame linear embedding is
followed by residual blocks of dilated 1D convolutions over time (dilations 1, 2, 4, 8, 16, ...:
a receptive field of ``1 + (kernel - 1) * sum(dilations)`` frames, 63 with the defaults), then:

- per frame: body pose (21 x 6D), root orientation in the camera frame (6D), the root's image
  position as an offset from the box centre in box units, ``log(z * s)`` (depth times box
  scale: the body's size, which does not depend on the distance), the world's up direction in
  the camera frame (3, normalized);
- per sequence: betas (10), from the detection-weighted mean of the features over time.

The network is fully convolutional in time: it runs on a training window or a whole sequence
alike. :meth:`BodyRegressor.decode` turns its outputs into camera-frame quantities. 6D follows
:mod:`smartmocap.geometry.rotations` (first two matrix columns).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import torch
from torch import Tensor, nn

from smartmocap.errors import InputError
from smartmocap.geometry.rotations import rot6d_to_matrix
from smartmocap.regressor.layout import NUM_POINTS
from smartmocap.train.checkpoint import Checkpointable

LOG_BODY_SIZE = math.log(1.7)
"""Initial ``log(z * s)``: a box of scale ``s`` at depth ``z`` spans ``z * s`` metres (~1.7 m: a standing adult)."""

DEFAULT_REGRESSOR = Path(__file__).resolve().parent.parent / "assets" / "keypoint_regressor.pt"
"""The shipped weights (:func:`load_regressor`'s default)."""


@dataclass
class RegressorNetConfig:
    """Size of :class:`BodyRegressor` (stored in its checkpoints)."""

    width: int = 256
    """Channels of the temporal network."""
    blocks: int = 5
    """Residual blocks; block ``i`` has dilation ``2 ** (i % 5)``."""
    kernel: int = 3
    """Temporal kernel size (odd)."""
    dropout: float = 0.1
    """Dropout inside each block."""
    num_points: int = NUM_POINTS
    """Keypoints per frame (the union layout's 28)."""
    num_betas: int = 10
    """Shape coefficients predicted."""

    def receptive_field(self) -> int:
        return 1 + (self.kernel - 1) * sum(2 ** (i % 5) for i in range(self.blocks))


class _ChannelNorm(nn.LayerNorm):
    """LayerNorm over the channels of ``(B, W, T)``, each frame on its own (so a frame's output
    depends only on the frames in its receptive field, not on the sequence's length)."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x.transpose(1, 2)).transpose(1, 2)


class _Block(nn.Module):
    """``x + W2 GELU(norm(conv_d(x)))``: one dilated temporal residual block over ``(B, W, T)``."""

    def __init__(self, width: int, kernel: int, dilation: int, dropout: float):
        super().__init__()
        self.conv = nn.Conv1d(width, width, kernel, padding=dilation * (kernel - 1) // 2, dilation=dilation,
                              padding_mode="replicate")
        self.norm = _ChannelNorm(width)
        self.mix = nn.Conv1d(width, width, 1)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.drop(self.mix(nn.functional.gelu(self.norm(self.conv(x)))))


class BodyRegressor(Checkpointable):
    """Keypoints of one view over time -> body, camera-relative root, up direction, shape.
    ``BodyRegressor.load(path)`` reads a checkpoint (:mod:`smartmocap.train.checkpoint`)."""

    kind: ClassVar[str] = "keypoint_regressor"
    OUT_POSE = 21 * 6
    OUT_FRAME = OUT_POSE + 6 + 2 + 1 + 3  # pose, root 6D, root offset, log(z s), up

    def __init__(self, cfg: RegressorNetConfig | None = None):
        super().__init__()
        cfg = cfg or RegressorNetConfig()
        if cfg.kernel % 2 != 1:
            raise ValueError(f"kernel must be odd, got {cfg.kernel}")
        self.cfg = cfg
        self.embed = nn.Sequential(nn.Linear(cfg.num_points * 3 + 4, cfg.width), nn.GELU(),
                                   nn.Linear(cfg.width, cfg.width))
        self.blocks = nn.ModuleList(_Block(cfg.width, cfg.kernel, 2 ** (i % 5), cfg.dropout) for i in range(cfg.blocks))
        self.norm = _ChannelNorm(cfg.width)
        self.head = nn.Linear(cfg.width, self.OUT_FRAME)
        self.betas_head = nn.Linear(cfg.width, cfg.num_betas)
        with torch.no_grad():  # start at identity rotations, the box centre, a standing adult, up = -y
            self.head.weight.mul_(0.01)
            b = torch.zeros(self.OUT_FRAME)
            ident = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
            b[: self.OUT_POSE] = ident.repeat(21)
            b[self.OUT_POSE: self.OUT_POSE + 6] = torch.tensor([1.0, 0.0, 0.0, -1.0, 0.0, 0.0])  # upright, facing the camera
            b[self.OUT_POSE + 8] = LOG_BODY_SIZE
            b[self.OUT_POSE + 9: self.OUT_POSE + 12] = torch.tensor([0.0, -1.0, 0.0])
            self.head.bias.copy_(b)
            self.betas_head.weight.mul_(0.01)
            self.betas_head.bias.zero_()

    def model_config(self) -> dict:
        return asdict(self.cfg)

    @classmethod
    def from_model_config(cls, d: dict) -> BodyRegressor:
        return cls(RegressorNetConfig(**d))

    def forward(self, points: Tensor, box: Tensor, frame_ok: Tensor) -> dict[str, Tensor]:
        """``points (B, T, P, 3)``, ``box (B, T, 3)``, ``frame_ok (B, T)`` -> raw outputs:
        ``pose6d (B, T, 21, 6)``, ``root6d (B, T, 6)``, ``root_offset (B, T, 2)``,
        ``log_zs (B, T)``, ``up (B, T, 3)`` (unnormalized), ``betas (B, 10)``."""
        B, T = points.shape[:2]
        ok = frame_ok.to(points.dtype)
        x = torch.cat([points.reshape(B, T, -1), box, ok[..., None]], -1)  # (B, T, 3P + 4)
        h = self.embed(x).transpose(1, 2)  # (B, W, T)
        for blk in self.blocks:
            h = blk(h)
        h = nn.functional.gelu(self.norm(h))
        out = self.head(h.transpose(1, 2))  # (B, T, OUT_FRAME)
        w = ok / ok.sum(-1, keepdim=True).clamp_min(1.0)  # (B, T) detection-weighted mean over time
        pooled = torch.einsum("bwt,bt->bw", h, w)
        o = self.OUT_POSE
        return {"pose6d": out[..., :o].reshape(B, T, 21, 6), "root6d": out[..., o:o + 6],
                "root_offset": out[..., o + 6:o + 8], "log_zs": out[..., o + 8],
                "up": out[..., o + 9:o + 12], "betas": self.betas_head(pooled)}

    @staticmethod
    def decode(raw: dict[str, Tensor], box: Tensor) -> dict[str, Tensor]:
        """Raw outputs + ``box (B, T, 3)`` -> camera-frame estimates: ``global_orient_c (B, T, 3, 3)``,
        ``body_pose (B, T, 21, 3, 3)``, ``transl_c (B, T, 3)`` (pelvis position), ``depth (B, T)``,
        ``up_c (B, T, 3)`` unit, ``betas (B, 10)``."""
        scale = box[..., 2].exp()
        depth = raw["log_zs"].exp() / scale
        xy_n = box[..., :2] + scale[..., None] * raw["root_offset"]  # normalized image coordinates
        pelvis = torch.cat([xy_n * depth[..., None], depth[..., None]], -1)
        return {"global_orient_c": rot6d_to_matrix(raw["root6d"]), "body_pose": rot6d_to_matrix(raw["pose6d"]),
                "transl_c": pelvis, "depth": depth, "up_c": nn.functional.normalize(raw["up"], dim=-1),
                "betas": raw["betas"]}


def load_regressor(path: str | Path | None = None, map_location: str | torch.device = "cpu") -> BodyRegressor:
    """A trained :class:`BodyRegressor` in eval mode (default: the shipped
    ``smartmocap/assets/keypoint_regressor.pt``)."""
    if path is None:
        path = DEFAULT_REGRESSOR
        if not path.is_file():
            raise InputError(path, "the shipped keypoint regressor weights are missing from the installation")
    return BodyRegressor.load(path, map_location)
