"""The pose prior: a VAE over the 21 body joints' rotations, in VPoser v2's layout.

The module tree and parameter names follow VPoser v2 (docs/DECISIONS.md, Priors) so that official
``V02_05`` weights map onto it by name (:meth:`PoseVAE.from_vposer_state_dict`):

``encoder_net``: 0 Flatten, 1 BatchNorm1d(63), 2 Linear(63, 512), 3 LeakyReLU,
4 BatchNorm1d(512), 5 Dropout(0.1), 6 Linear(512, 512), 7 Linear(512, 512),
8 head (``mu``: Linear(512, 32), ``logvar``: Linear(512, 32); scale = softplus(logvar)).

``decoder_net``: 0 Linear(32, 512), 1 LeakyReLU, 2 Dropout(0.1), 3 Linear(512, 512),
4 LeakyReLU, 5 Linear(512, 126) -> per joint 6D, read as the (3, 2) block of the first two
columns (:func:`smartmocap.geometry.rotations.rot6d_to_matrix`, VPoser's layout).

The input normalization is the first BatchNorm's running statistics (part of the state dict).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from smartmocap.body.skeleton import NUM_POSE_JOINTS
from smartmocap.geometry.rotations import matrix_to_axis_angle, rot6d_to_matrix
from smartmocap.train.checkpoint import Checkpointable


@dataclass
class PoseVAEConfig:
    """Shape of a :class:`PoseVAE`."""

    hidden: int = 512
    """Width of the hidden layers (VPoser v2: 512)."""
    latent: int = 32
    """Latent size (VPoser: 32)."""
    joints: int = NUM_POSE_JOINTS
    """Body joints modelled (21: SMPL body_pose, no root, no hands)."""
    dropout: float = 0.1
    """Dropout probability in encoder and decoder (VPoser: 0.1)."""


class PoseDecoded(NamedTuple):
    """Decoder output: ``matrot (..., 21, 3, 3)`` and ``body_pose (..., 21, 3)`` axis-angle."""

    matrot: Tensor
    body_pose: Tensor


class NormalHead(nn.Module):
    """``(B, H) -> Normal(mu (B, Z), softplus(logvar) (B, Z))`` (VPoser's NormalDistDecoder)."""

    def __init__(self, hidden: int, latent: int):
        super().__init__()
        self.mu = nn.Linear(hidden, latent)
        self.logvar = nn.Linear(hidden, latent)

    def forward(self, h: Tensor) -> torch.distributions.Normal:
        # validate_args=False: argument validation reads the tensors back (a host sync per call)
        return torch.distributions.Normal(self.mu(h), F.softplus(self.logvar(h)), validate_args=False)


class PoseVAE(Checkpointable):
    """VPoser-v2-layout pose VAE. Methods take any leading batch dims ``...``.

    ``encode(body_pose (..., 21, 3) | (..., 63)) -> Normal`` over ``(..., 32)``;
    ``decode(z (..., 32)) -> PoseDecoded(matrot (..., 21, 3, 3), body_pose (..., 21, 3))``;
    ``sample(n, generator) -> PoseDecoded`` with leading dim ``n``.
    ``PoseVAE.load(path)`` restores model (with its BatchNorm normalization) and training config
    from a checkpoint (:mod:`smartmocap.train.checkpoint`).
    """

    kind: ClassVar[str] = "pose_vae"

    def __init__(self, cfg: PoseVAEConfig | None = None):
        super().__init__()
        self.cfg = cfg or PoseVAEConfig()
        H, Z, n_in = self.cfg.hidden, self.cfg.latent, self.cfg.joints * 3
        self.encoder_net = nn.Sequential(
            nn.Flatten(),
            nn.BatchNorm1d(n_in),
            nn.Linear(n_in, H),
            nn.LeakyReLU(),
            nn.BatchNorm1d(H),
            nn.Dropout(self.cfg.dropout),
            nn.Linear(H, H),
            nn.Linear(H, H),
            NormalHead(H, Z),
        )
        self.decoder_net = nn.Sequential(
            nn.Linear(Z, H),
            nn.LeakyReLU(),
            nn.Dropout(self.cfg.dropout),
            nn.Linear(H, H),
            nn.LeakyReLU(),
            nn.Linear(H, self.cfg.joints * 6),
        )
        self.train_config: dict | None = None  # filled by load()

    def encode(self, body_pose: Tensor) -> torch.distributions.Normal:
        """``(..., 21, 3)`` or ``(..., 63)`` axis-angle -> ``Normal`` over ``(..., 32)``.

        In train mode the BatchNorms use batch statistics (needs a batch of > 1 pose).
        """
        n_in = self.cfg.joints * 3
        lead = body_pose.shape[:-2] if body_pose.shape[-2:] == (self.cfg.joints, 3) else body_pose.shape[:-1]
        q = self.encoder_net(body_pose.reshape(-1, n_in))
        return torch.distributions.Normal(q.loc.reshape(lead + q.loc.shape[-1:]),
                                          q.scale.reshape(lead + q.scale.shape[-1:]), validate_args=False)

    def mu(self, body_pose: Tensor) -> Tensor:
        """Encoder mean. ``(..., 21, 3) -> (..., 32)``."""
        return self.encode(body_pose).loc

    def decode_matrot(self, z: Tensor) -> Tensor:
        """``z (..., 32) -> (..., 21, 3, 3)`` rotation matrices (differentiable)."""
        d6 = self.decoder_net(z.reshape(-1, z.shape[-1]))
        R = rot6d_to_matrix(d6.reshape(-1, self.cfg.joints, 6))
        return R.reshape(z.shape[:-1] + (self.cfg.joints, 3, 3))

    def decode(self, z: Tensor) -> PoseDecoded:
        """``z (..., 32)`` -> ``PoseDecoded(matrot (..., 21, 3, 3), body_pose (..., 21, 3))``."""
        R = self.decode_matrot(z)
        return PoseDecoded(R, matrix_to_axis_angle(R))

    def sample(self, n: int, generator: torch.Generator | None = None, temperature: float = 1.0) -> PoseDecoded:
        """Decode ``n`` latents from ``N(0, temperature^2 I)``; deterministic given ``generator``."""
        p = next(self.parameters())
        z = torch.randn((n, self.cfg.latent), generator=generator, device=p.device, dtype=p.dtype)
        return self.decode(z * temperature)

    def forward(self, body_pose: Tensor, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Training pass. ``body_pose (B, 21, 3)`` -> ``(matrot_rec (B, 21, 3, 3), mu (B, Z), scale (B, Z))``.

        The reconstruction decodes a reparametrized sample drawn with ``generator``.
        """
        q = self.encode(body_pose)
        eps = torch.randn(q.loc.shape, generator=generator, device=q.loc.device, dtype=q.loc.dtype)
        return self.decode_matrot(q.loc + q.scale * eps), q.loc, q.scale

    # ---- persistence ----------------------------------------------------------------------
    def model_config(self) -> dict:
        """The constructor arguments as a plain dict (stored in checkpoints)."""
        return asdict(self.cfg)

    @classmethod
    def from_model_config(cls, d: dict) -> "PoseVAE":
        """Build an (untrained) model from :meth:`model_config`'s dict."""
        return cls(PoseVAEConfig(**d))

    @classmethod
    def from_vposer_state_dict(cls, state: dict[str, Tensor]) -> "PoseVAE":
        """Map a VPoser v2 state dict (keys ``[vp_model.]encoder_net.*``/``decoder_net.*``)."""
        sd = {k.removeprefix("vp_model.").removeprefix("model."): v for k, v in state.items()}
        sd = {k: v for k, v in sd.items() if k.startswith(("encoder_net.", "decoder_net."))}
        hidden, n_in = sd["encoder_net.2.weight"].shape
        model = cls(PoseVAEConfig(hidden=hidden, latent=sd["encoder_net.8.mu.weight"].shape[0],
                                  joints=n_in // 3))
        model.load_state_dict(sd)
        return model.eval()
