"""The motion prior's energy ``E_m``: how implausible a 25-frame motion window is.

One function, :func:`motion_energy`, which the fitter adds as ``w_m * E_m(motion)``. It is
differentiable with respect to the features (no ``no_grad``, nothing in place), takes windows
``(..., 25, 22, 9)`` or flattened ``(..., 25, 198)`` raw features (``smartmocap.body.motion``)
and returns one energy per window ``(...,)`` (or its mean / sum).

Notation: ``xn (T, F)`` are the z-normalized features (``MotionVAE.normalize``; T = 25 frames,
F = 198), ``mu, logvar (L,)`` the encoder's outputs, ``xr = decode_normalized(mu)`` the
reconstruction of the encoder mean, ``KL = sum_l KL(N(mu_l, exp(logvar_l)) || N(0, 1))``.

Kinds (``kind``), all per window:

- ``"mu2"``: ``||mu||^2``, the paper's E_m (eq. 4).
- ``"kl"``: ``KL``, the KL term of the negative ELBO (``||mu||^2`` plus the posterior-variance
  terms ``exp(logvar) - 1 - logvar``).
- ``"rec"``: ``||xr - xn||^2``, how far the motion is from what the decoder can produce.
- ``"elbo"``: the negative ELBO at the training loss's scale with ``z = mu``:
  ``rec_weight * ||xr - xn||^2 + kl_weight * KL`` (the training loss ``5 * MSE + w_kl * KL``);
  ``rec_weight`` and ``kl_weight`` default to the checkpoint's ``rec_weight`` and ``kl_max``.
- ``"rec_pos"``: ``||xr - xn||^2`` over the position features only (the 22 x 3 joint
  coordinates of each frame), in the same normalized space; it ignores the 6D orientations, which
  the decoder reproduces less well and which the corruptions of the benchmark barely change.
- ``"rec_mu2"``: ``||xr - xn||^2 + ||mu||^2`` (each normalized by its own count, see below).

Scale (``normalize``, default True): every sum over latent dims becomes a mean over the ``L``
latent dims and every sum over features a mean over the features summed (``T * F`` window
features; ``T * 22 * 3`` positions for ``rec_pos``), so ``rec`` is the reconstruction MSE,
``mu2`` the mean squared latent and ``elbo`` exactly the training loss at ``z = mu``; a weight
then does not depend on the latent size. With ``normalize=False`` the sums are returned
(``"mu2"`` is then exactly the paper's ``||mu||^2``).

Typical values (median over real windows, normalized; :data:`TYPICAL_VALUES`), measured by
``benchmarks/priors.py`` on the shipped weights (D = L = 256, kl_max 0.1, re-floored windows)::

    kind      dataset-1 held-out   dataset-2 test
    mu2       0.624                0.382
    kl        0.908                0.55
    rec       0.0782               0.0151
    rec_pos   0.0322               0.00494
    elbo      0.484                0.128
    rec_mu2   0.721                0.397

Ranking (shipped weights, 512 windows per set, benchmarks/RESULTS.md): ``rec_pos`` ranks corrupted
windows above real ones best (paired share 1.0 for jitter, float and sink, 0.98-1.0 for a 1 m/s
slide, 0.97 for 3x speed, 0.84-0.89 for a 10-frame freeze and 0.94-1.0 over the windows a
freeze moves; AUC 0.70-1.0), so it is :data:`DEFAULT_ENERGY`; ``mu2`` and ``kl`` rank a freeze
no higher than real motion and barely see jitter. As a denoiser (3 cm jitter + 0.5 m/s slide)
none does much: a few per cent over the features or the body parameters.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors.losses import kl_standard_normal

ENERGY_KINDS: tuple[str, ...] = ("mu2", "kl", "rec", "rec_pos", "elbo", "rec_mu2")
DEFAULT_ENERGY = "rec_pos"
"""The kind :func:`motion_energy` uses unless told otherwise: the one that ranked corrupted
motion above real motion best in ``benchmarks/priors.py`` (benchmarks/RESULTS.md)."""
REDUCTIONS: tuple[str, ...] = ("none", "mean", "sum")

TYPICAL_VALUES: dict[str, float] = {"mu2": 0.624, "kl": 0.908, "rec": 0.0782, "rec_pos": 0.0322, "elbo": 0.484, "rec_mu2": 0.721}
"""Median normalized energy of real dataset-1 held-out windows per kind under the shipped
motion prior (see the module docstring); a weight ``w`` makes a real window cost about
``w * TYPICAL_VALUES[kind]``. Other weights give other values: re-measure with
``benchmarks/priors.py`` (``motion.typical_energy``)."""


def _normalized(features: Tensor, model: Any) -> Tensor:
    """Raw features ``(..., T, 22, 9)`` or ``(..., T, 198)`` -> normalized ``(..., T, 198)``."""
    F_ = model.cfg.features
    if features.shape[-1] == F_:
        flat = features
    elif features.dim() >= 3 and features.shape[-2:] == (model.cfg.joints, F_ // model.cfg.joints):
        flat = features.reshape(features.shape[:-2] + (F_,))
    else:
        raise ValueError(f"features must be (..., {model.cfg.frames}, {model.cfg.joints}, "
                         f"{F_ // model.cfg.joints}) or (..., {model.cfg.frames}, {F_}); got {tuple(features.shape)}")
    if flat.dim() < 2 or flat.shape[-2] != model.cfg.frames:
        raise ValueError(f"windows must have {model.cfg.frames} frames; got {tuple(features.shape)}")
    return (flat - model.feat_mean.to(flat)) / model.feat_std.to(flat)


def _reduce(e: Tensor, reduction: str) -> Tensor:
    if reduction == "none":
        return e
    if reduction == "mean":
        return e.mean()
    if reduction == "sum":
        return e.sum()
    raise ValueError(f"unknown reduction {reduction!r}; expected one of {REDUCTIONS}")


def motion_energy(features: Tensor, model: Any, kind: str = DEFAULT_ENERGY, reduction: str = "none",
                  normalize: bool = True, rec_weight: float | None = None,
                  kl_weight: float | None = None) -> Tensor:
    """Energy of motion windows under a :class:`~smartmocap.priors.motion_vae.MotionVAE`.

    ``features (..., 25, 22, 9)`` or ``(..., 25, 198)`` raw (un-normalized) canonical motion
    features -> ``(...,)`` per window (``reduction="none"``) or a scalar (``"mean"``, ``"sum"``).
    ``kind``: one of :data:`ENERGY_KINDS` (see the module docstring); ``normalize``: means over
    latent dims / window features instead of sums. ``rec_weight``, ``kl_weight``: weights of the
    ``"elbo"`` kind (default: the model's training config ``rec_weight`` (5) and ``kl_max`` (1)).
    Differentiable w.r.t. ``features``; the model's mode is not changed (use ``model.eval()``).
    """
    if kind not in ENERGY_KINDS:
        raise ValueError(f"unknown energy kind {kind!r}; expected one of {ENERGY_KINDS}")
    e = motion_energies(features, model, (kind,), normalize, rec_weight, kl_weight)[kind]
    return _reduce(e, reduction)


def motion_energies(features: Tensor, model: Any, kinds: tuple[str, ...] | list[str] = ENERGY_KINDS,
                    normalize: bool = True, rec_weight: float | None = None,
                    kl_weight: float | None = None) -> dict[str, Tensor]:
    """Several kinds of :func:`motion_energy` at once (one encoder and at most one decoder
    pass): ``{kind: (...,)}``. Same arguments as :func:`motion_energy`."""
    bad = [k for k in kinds if k not in ENERGY_KINDS]
    if bad:
        raise ValueError(f"unknown energy kind(s) {bad}; expected some of {ENERGY_KINDS}")
    xn = _normalized(features, model)
    mu, logvar = model.encode_normalized(xn)  # (..., L)
    n_lat = mu.shape[-1] if normalize else 1
    J = model.cfg.joints
    terms: dict[str, Tensor] = {}
    if any(k in ("mu2", "rec_mu2") for k in kinds):
        terms["mu2"] = (mu * mu).sum(-1) / n_lat
    if any(k in ("kl", "elbo") for k in kinds):
        terms["kl"] = kl_standard_normal(mu, logvar).sum(-1) / n_lat
    if any(k in ("rec", "rec_pos", "elbo", "rec_mu2") for k in kinds):
        d = model.decode_normalized(mu) - xn  # (..., T, 198), joint-major [6D, xyz] per joint
        d2 = d * d
        terms["rec"] = d2.sum((-1, -2)) / (d.shape[-1] * d.shape[-2] if normalize else 1)
        p2 = d2.reshape(d2.shape[:-1] + (J, d2.shape[-1] // J))[..., 6:9]
        terms["rec_pos"] = p2.sum((-1, -2, -3)) / (p2.shape[-1] * p2.shape[-2] * p2.shape[-3] if normalize else 1)
    out: dict[str, Tensor] = {}
    for k in kinds:
        if k == "rec_mu2":
            out[k] = terms["rec"] + terms["mu2"]
        elif k == "elbo":
            tc = getattr(model, "train_config", None) or {}
            rw = float(tc.get("rec_weight", 5.0)) if rec_weight is None else float(rec_weight)
            kw = float(tc.get("kl_max", 1.0)) if kl_weight is None else float(kl_weight)
            out[k] = rw * terms["rec"] + kw * terms["kl"]
        else:
            out[k] = terms[k]
    return out


POSE_ENERGY_KINDS: tuple[str, ...] = ("mu2", "kl", "rec", "elbo")


def pose_energy(body_pose: Tensor, model: Any, kind: str = "mu2", reduction: str = "none",
                normalize: bool = True, w_rot: float | None = None, w_kl: float | None = None) -> Tensor:
    """Energy of body poses under a :class:`~smartmocap.priors.pose_vae.PoseVAE` (eval mode).

    ``body_pose (..., 21, 3)`` axis-angle -> ``(...,)`` (or the ``reduction``). Kinds, with
    ``q = encode(body_pose)`` and ``R_rec = decode_matrot(q.mean)``: ``"mu2"`` = ``||mu||^2``
    (VPoser's pose prior term); ``"kl"`` = ``KL(q || N(0, I))``; ``"rec"`` =
    ``sum_j ||R_rec_j - R_j||_F^2``; ``"elbo"`` = ``w_rot * rec + w_kl * KL`` (the training
    loss's rotation and KL terms; defaults: the checkpoint's ``pose_w_rot`` (0.5) and
    ``pose_w_kl`` (0.005)). ``normalize``: latent sums become means over the latent dims and
    ``rec`` a mean over the ``21 * 9`` matrix entries. Differentiable w.r.t. ``body_pose``.
    """
    if kind not in POSE_ENERGY_KINDS:
        raise ValueError(f"unknown pose energy kind {kind!r}; expected one of {POSE_ENERGY_KINDS}")
    q = model.encode(body_pose)
    mu, scale = q.loc, q.scale
    n_lat = mu.shape[-1] if normalize else 1

    def rec() -> Tensor:
        R = axis_angle_to_matrix(body_pose.reshape(body_pose.shape[:-1] + (-1, 3))
                                 if body_pose.shape[-1] != 3 else body_pose)
        d = model.decode_matrot(mu) - R
        return (d * d).sum((-1, -2, -3)) / (d.shape[-1] * d.shape[-2] * d.shape[-3] if normalize else 1)

    if kind == "mu2":
        e = (mu * mu).sum(-1) / n_lat
    elif kind == "kl":
        e = kl_standard_normal(mu, 2.0 * torch.log(scale)).sum(-1) / n_lat
    elif kind == "rec":
        e = rec()
    else:
        tc = getattr(model, "train_config", None) or {}
        wr = float(tc.get("pose_w_rot", 0.5)) if w_rot is None else float(w_rot)
        wk = float(tc.get("pose_w_kl", 0.005)) if w_kl is None else float(w_kl)
        e = wr * rec() + wk * kl_standard_normal(mu, 2.0 * torch.log(scale)).sum(-1) / n_lat
    return _reduce(e, reduction)
