"""The SmartMocap motion prior: a convolutional VAE over 25-frame motion windows.

Input ``x (B, 25, 22, 9)``: canonical motion features (per joint ``[6D global orientation,
position]``, see ``smartmocap.body.motion``), flattened joint-major to ``(B, 25, 198)``,
z-normalized with the dataset mean/std stored in the model (buffers ``feat_mean``,
``feat_std``, shape ``(198,)``) and transposed to ``(B, 198, 25)`` for ``Conv1d``.

Architecture (paper section III-B; docs/DECISIONS.md), width ``D`` and latent ``L``:

- encoder ``enc``: ``conv_in`` Conv1d(198, D, k3, p1) + GELU; ``blocks.{0..3}`` residual blocks
  ``h + conv2(GELU(conv1(h)))`` with ``conv1`` Conv1d(D, D, k3, p1, no bias) and ``conv2``
  Conv1d(D, D, k1, no bias), each followed by GELU; flatten ``(D*25)`` (channel-major) and two
  heads ``mu``, ``logvar``: Linear(25D, L).
- decoder ``dec``: ``fc`` Linear(L, 25D), reshape ``(D, 25)``; ``blocks.{0..3}`` as above, each
  followed by GELU; ``deconv_out`` ConvTranspose1d(D, 198, k3, p1). No temporal striding.

The paper size is ``D = L = 1024``. ``encode`` returns ``Normal(mu, exp(0.5 * logvar))``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from smartmocap.body.skeleton import NUM_BODY_JOINTS
from smartmocap.train.checkpoint import Checkpointable

FEATURES_PER_JOINT = 9  # 6D global orientation + 3D position


LOGVAR_MIN, LOGVAR_MAX = -12.0, 6.0
"""Range of the encoder's log-variance (:meth:`MotionVAE.encode_normalized`)."""


@dataclass
class MotionVAEConfig:
    """Shape of a :class:`MotionVAE`."""

    width: int = 1024
    """D: channels of every convolution (paper: 1024)."""
    latent: int = 1024
    """L: size of the latent code (paper: 1024)."""
    frames: int = 25
    """Window length in frames (30 fps; paper: 25)."""
    joints: int = NUM_BODY_JOINTS
    """Body joints per frame (22: pelvis + 21, no hands)."""
    num_blocks: int = 4
    """Residual blocks in the encoder and in the decoder (paper: 4)."""
    dropout: float = 0.0
    """Dropout on the flattened encoder output and the decoder's first layer, training only
    (paper: none). Parameter-free, so checkpoints keep the paper layout."""

    @property
    def features(self) -> int:
        """Features per frame (198 = 22 joints x 9)."""
        return self.joints * FEATURES_PER_JOINT


class ResBlock1d(nn.Module):
    """``h + conv2(GELU(conv1(h)))``; conv1 k3 p1, conv2 k1, no biases. ``(B, D, T) -> (B, D, T)``."""

    def __init__(self, width: int):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=1, bias=False)
        self.conv2 = nn.Conv1d(width, width, 1, bias=False)

    def forward(self, h: Tensor) -> Tensor:
        return h + self.conv2(F.gelu(self.conv1(h)))


class MotionEncoder(nn.Module):
    """``(B, 198, T)`` normalized features -> ``mu (B, L)``, ``logvar (B, L)``."""

    def __init__(self, cfg: MotionVAEConfig):
        super().__init__()
        D = cfg.width
        self.conv_in = nn.Conv1d(cfg.features, D, 3, padding=1)
        self.blocks = nn.ModuleList(ResBlock1d(D) for _ in range(cfg.num_blocks))
        self.mu = nn.Linear(D * cfg.frames, cfg.latent)
        self.logvar = nn.Linear(D * cfg.frames, cfg.latent)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        h = F.gelu(self.conv_in(x))
        for block in self.blocks:
            h = F.gelu(block(h))
        h = self.drop(h.flatten(1))  # (B, D*T)
        return self.mu(h), self.logvar(h)


class MotionDecoder(nn.Module):
    """``z (B, L)`` -> ``(B, 198, T)`` normalized features."""

    def __init__(self, cfg: MotionVAEConfig):
        super().__init__()
        D = cfg.width
        self.width, self.frames = D, cfg.frames
        self.fc = nn.Linear(cfg.latent, D * cfg.frames)
        self.blocks = nn.ModuleList(ResBlock1d(D) for _ in range(cfg.num_blocks))
        self.deconv_out = nn.ConvTranspose1d(D, cfg.features, 3, padding=1)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, z: Tensor) -> Tensor:
        h = self.drop(self.fc(z)).view(z.shape[0], self.width, self.frames)  # (B, D, T)
        for block in self.blocks:
            h = F.gelu(block(h))
        return self.deconv_out(h)


class MotionVAE(Checkpointable):
    """Motion VAE with its feature normalization. Raw features in, raw features out.

    Public methods take any leading batch dims ``...``:
    ``encode(x (..., 25, 22, 9)) -> Normal`` over ``(..., L)``; ``mu(x) -> (..., L)``;
    ``decode(z (..., L)) -> (..., 25, 22, 9)``; ``sample(n, generator) -> (n, 25, 22, 9)``.
    ``forward`` is the training step's computation (normalized space).
    ``MotionVAE.load(path)`` restores model, normalization stats and training config from a
    checkpoint (training checkpoints and exported weights alike; :mod:`smartmocap.train.checkpoint`).
    """

    kind: ClassVar[str] = "motion_vae"

    def __init__(self, cfg: MotionVAEConfig | None = None):
        super().__init__()
        self.cfg = cfg or MotionVAEConfig()
        F_ = self.cfg.features
        self.enc = MotionEncoder(self.cfg)
        self.dec = MotionDecoder(self.cfg)
        self.register_buffer("feat_mean", torch.zeros(F_))
        self.register_buffer("feat_std", torch.ones(F_))
        self.train_config: dict | None = None  # filled by load()

    # ---- normalization ------------------------------------------------------------------
    def set_stats(self, mean: Tensor, std: Tensor, min_std: float = 1e-4) -> None:
        """Store feature stats, any shape with 198 elements (e.g. ``(22, 9)`` or ``(198,)``)."""
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        if mean.numel() != self.cfg.features or std.numel() != self.cfg.features:
            raise ValueError(f"stats must have {self.cfg.features} elements, got {mean.numel()}, {std.numel()}")
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all()):
            raise ValueError("feature stats contain NaN or inf")
        self.feat_mean.copy_(mean)
        self.feat_std.copy_(std.clamp_min(min_std))

    def normalize(self, x: Tensor) -> Tensor:
        """``(..., T, 22, 9)`` raw -> ``(..., T, 198)`` normalized (joint-major flattening)."""
        x = x.reshape(x.shape[:-2] + (self.cfg.features,))
        return (x - self.feat_mean) / self.feat_std

    def denormalize(self, xn: Tensor) -> Tensor:
        """``(..., T, 198)`` normalized -> ``(..., T, 22, 9)`` raw."""
        x = xn * self.feat_std + self.feat_mean
        return x.reshape(x.shape[:-1] + (self.cfg.joints, FEATURES_PER_JOINT))

    # ---- normalized-space primitives (B, T, 198) ------------------------------------------
    def encode_normalized(self, xn: Tensor) -> tuple[Tensor, Tensor]:
        """``xn (..., T, 198)`` -> ``mu (..., L)``, ``logvar (..., L)``.

        ``logvar`` is clamped to ``[LOGVAR_MIN, LOGVAR_MAX]`` (std 0.0025 to 20): a large
        log-variance from one unusual window made ``exp(logvar)`` and the sampled decoder output
        explode (a training loss of 1e11 in one batch, measured); inside the range it is the
        head's output unchanged."""
        lead = xn.shape[:-2]
        mu, logvar = self.enc(xn.reshape((-1,) + xn.shape[-2:]).transpose(1, 2))
        logvar = logvar.clamp(LOGVAR_MIN, LOGVAR_MAX)
        return mu.reshape(lead + mu.shape[-1:]), logvar.reshape(lead + logvar.shape[-1:])

    def decode_normalized(self, z: Tensor) -> Tensor:
        """``z (..., L)`` -> ``xn (..., T, 198)``."""
        lead = z.shape[:-1]
        out = self.dec(z.reshape(-1, z.shape[-1])).transpose(1, 2)
        return out.reshape(lead + out.shape[-2:])

    # ---- public API -----------------------------------------------------------------------
    def encode(self, x: Tensor) -> torch.distributions.Normal:
        """``x (..., 25, 22, 9)`` -> ``Normal(mu, exp(0.5 logvar))`` over ``(..., L)``."""
        mu, logvar = self.encode_normalized(self.normalize(x))
        return torch.distributions.Normal(mu, torch.exp(0.5 * logvar), validate_args=False)  # no host sync

    def mu(self, x: Tensor) -> Tensor:
        """Encoder mean, the fitter's ``E_m`` input. ``(..., 25, 22, 9) -> (..., L)``."""
        return self.encode_normalized(self.normalize(x))[0]

    def decode(self, z: Tensor) -> Tensor:
        """``z (..., L)`` -> raw features ``(..., 25, 22, 9)``."""
        return self.denormalize(self.decode_normalized(z))

    def sample(self, n: int, generator: torch.Generator | None = None, temperature: float = 1.0) -> Tensor:
        """Decode ``n`` latents drawn from ``N(0, temperature^2 I)``. ``-> (n, 25, 22, 9)``.

        Deterministic given ``generator`` (which must live on the model's device).
        """
        z = torch.randn((n, self.cfg.latent), generator=generator, device=self.feat_mean.device,
                        dtype=self.feat_mean.dtype)
        return self.decode(z * temperature)

    def forward(self, x: Tensor, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Training pass. ``x (B, 25, 22, 9)`` raw -> ``(xn_rec, xn, mu, logvar)``.

        ``xn``/``xn_rec``: ``(B, 25, 198)`` normalized target and reconstruction from a
        reparametrized sample ``z = mu + exp(0.5 logvar) * eps``, ``eps`` drawn with ``generator``.
        """
        xn = self.normalize(x)
        mu, logvar = self.encode_normalized(xn)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        z = mu + torch.exp(0.5 * logvar) * eps
        return self.decode_normalized(z), xn, mu, logvar

    # ---- persistence ----------------------------------------------------------------------
    def model_config(self) -> dict:
        """The constructor arguments as a plain dict (stored in checkpoints)."""
        return asdict(self.cfg)

    @classmethod
    def from_model_config(cls, d: dict) -> "MotionVAE":
        """Build an (untrained) model from :meth:`model_config`'s dict."""
        return cls(MotionVAEConfig(**d))

    def checkpoint_stats(self) -> dict[str, Tensor]:
        """The checkpoint's ``stats``: the feature mean and std, ``(198,)`` each."""
        return {"mean": self.feat_mean.detach().cpu().clone(), "std": self.feat_std.detach().cpu().clone()}
