"""Prior checkpoints: one dict format for training checkpoints and shipped weights.

Keys: ``format`` ("smartmocap-prior-1"), ``kind`` ("motion_vae" | "pose_vae" | "keypoint_regressor"),
``model_config`` (constructor dict), ``model_state``, ``optimizer_state`` (None in exported
weights), ``config`` (the resolved ``TrainConfig`` as a dict), ``stats`` (``{"mean", "std"}``
feature stats of the motion prior, ``(198,)`` float32; None for the pose prior, whose input
normalization is its first BatchNorm), ``epoch`` (completed epochs), ``step`` (optimizer
steps), ``best_val`` (best validation metric so far), ``metrics`` (last validation metrics).

Exported weights (:func:`export_weights`) drop the optimizer and may store the floating-point
weights as float16 to keep shipped files small; loading casts them back to float32.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from smartmocap.errors import InputError

FORMAT = "smartmocap-prior-1"
KINDS = ("motion_vae", "pose_vae", "keypoint_regressor")


def _model_class(kind: str) -> type[nn.Module]:
    if kind == "motion_vae":
        from smartmocap.priors.motion_vae import MotionVAE

        return MotionVAE
    if kind == "pose_vae":
        from smartmocap.priors.pose_vae import PoseVAE

        return PoseVAE
    if kind == "keypoint_regressor":
        from smartmocap.regressor.model import BodyRegressor

        return BodyRegressor
    raise ValueError(f"unknown prior kind {kind!r}; expected one of {KINDS}")


def model_kind(model: nn.Module) -> str:
    """``"motion_vae"`` or ``"pose_vae"`` for a (possibly DDP-wrapped) prior model."""
    model = getattr(model, "module", model)
    name = type(model).__name__
    return {"MotionVAE": "motion_vae", "PoseVAE": "pose_vae", "BodyRegressor": "keypoint_regressor"}[name]


def make_checkpoint(model: nn.Module, optimizer: torch.optim.Optimizer | None, config: dict,
                    epoch: int, step: int, best_val: float, metrics: dict | None = None) -> dict:
    """Assemble the checkpoint dict of a (possibly DDP-wrapped) model."""
    model = getattr(model, "module", model)
    stats = None
    if hasattr(model, "feat_mean"):
        stats = {"mean": model.feat_mean.detach().cpu().clone(), "std": model.feat_std.detach().cpu().clone()}
    return {
        "format": FORMAT,
        "kind": model_kind(model),
        "model_config": model.model_config(),
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer_state": None if optimizer is None else optimizer.state_dict(),
        "config": dict(config),
        "stats": stats,
        "epoch": int(epoch),
        "step": int(step),
        "best_val": float(best_val),
        "metrics": dict(metrics or {}),
    }


def save_checkpoint(path: str | Path, ckpt: dict) -> None:
    """Write atomically (temporary file + rename) so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read and validate a checkpoint dict; bad files raise :class:`InputError`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "checkpoint file not found")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        raise InputError(path, f"not a readable torch checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise InputError(path, f"not a smartmocap prior checkpoint (expected format {FORMAT!r})")
    missing = [k for k in ("kind", "model_config", "model_state", "config", "epoch") if k not in ckpt]
    if missing:
        raise InputError(path, f"checkpoint lacks keys {missing}")
    return ckpt


def model_from_checkpoint(ckpt: dict) -> nn.Module:
    """Build the model of a checkpoint dict and load its weights (float32, train mode)."""
    cls = _model_class(ckpt["kind"])
    model = cls.from_model_config(ckpt["model_config"])  # type: ignore[attr-defined]
    model.load_state_dict(ckpt["model_state"])  # copies (and casts) into float32 params
    model.train_config = dict(ckpt["config"])  # type: ignore[assignment]
    return model


def load_model_checkpoint(path: str | Path, kind: str, map_location: str | torch.device = "cpu") -> nn.Module:
    """Load a prior of the given kind from ``path``, in eval mode on ``map_location``."""
    ckpt = load_checkpoint(path, "cpu")
    if ckpt["kind"] != kind:
        raise InputError(path, f"checkpoint holds a {ckpt['kind']}, not a {kind}")
    return model_from_checkpoint(ckpt).to(map_location).eval()


def export_weights(src: str | Path, dst: str | Path, dtype: torch.dtype = torch.float16) -> Path:
    """Strip a training checkpoint to shippable weights (no optimizer; floats as ``dtype``)."""
    ckpt = load_checkpoint(src)
    out: dict[str, Any] = dict(ckpt)
    out["optimizer_state"] = None
    out["model_state"] = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in ckpt["model_state"].items()}
    out["weights_dtype"] = str(dtype).removeprefix("torch.")
    save_checkpoint(dst, out)
    return Path(dst)
