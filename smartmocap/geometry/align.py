"""Rigid and similarity alignment of point sets (for PA-MPJPE and root-aligned errors).

``procrustes(pred (..., N, 3), target (..., N, 3), weights (..., N) | None, scale=True)`` returns
the similarity transform ``(s, R, t)`` minimizing ``sum_n w_n |s R pred_n + t - target_n|^2``
(Umeyama 1991: SVD of the weighted cross-covariance, with the reflection fixed so ``det R = +1``)
and :func:`procrustes_align` applies it. Any leading batch dims.
"""

from __future__ import annotations

import torch
from torch import Tensor


def procrustes(pred: Tensor, target: Tensor, weights: Tensor | None = None, scale: bool = True
               ) -> tuple[Tensor, Tensor, Tensor]:
    """``(s (...,), R (..., 3, 3), t (..., 3))`` with ``target ~ s R pred + t`` (module docstring)."""
    if weights is None:
        weights = torch.ones(pred.shape[:-1], dtype=pred.dtype, device=pred.device)
    w = weights / weights.sum(-1, keepdim=True).clamp_min(1e-12)  # (..., N)
    mu_p = (w[..., None] * pred).sum(-2)
    mu_t = (w[..., None] * target).sum(-2)
    p = pred - mu_p[..., None, :]
    q = target - mu_t[..., None, :]
    cov = torch.einsum("...n,...ni,...nj->...ij", w, q, p)  # (..., 3, 3) target x pred
    U, S, Vh = torch.linalg.svd(cov)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.ones_like(S)
    D[..., -1] = d
    R = U @ (D[..., None] * Vh)
    if scale:
        var_p = (w * (p ** 2).sum(-1)).sum(-1)
        s = (S * D).sum(-1) / var_p.clamp_min(1e-12)
    else:
        s = torch.ones_like(S[..., 0])
    t = mu_t - s[..., None] * torch.einsum("...ij,...j->...i", R, mu_p)
    return s, R, t


def procrustes_align(pred: Tensor, target: Tensor, weights: Tensor | None = None, scale: bool = True) -> Tensor:
    """``pred`` moved onto ``target`` by :func:`procrustes`. ``(..., N, 3)``."""
    s, R, t = procrustes(pred, target, weights, scale)
    return s[..., None, None] * torch.einsum("...ij,...nj->...ni", R, pred) + t[..., None, :]
