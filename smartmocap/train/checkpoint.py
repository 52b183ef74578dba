"""Model checkpoints: one dict format for training checkpoints and shipped weights.

Keys: ``format`` ("smartmocap-prior-1"), ``kind`` (the model class's :attr:`Checkpointable.kind`:
"motion_vae", "pose_vae", "keypoint_regressor"), ``model_config`` (constructor dict),
``model_state``, ``optimizer_state`` (None in exported weights), ``config`` (the run's resolved
training config as a dict), ``stats`` (``{"mean", "std"}`` feature stats of the motion prior,
``(198,)`` float32; None for the other models, see :meth:`Checkpointable.checkpoint_stats`),
``epoch`` (completed epochs), ``step`` (optimizer steps), ``best_val`` (best validation metric so
far), ``metrics`` (last validation metrics).

Class-based: a model class derives from :class:`Checkpointable` and says how it is saved
(``kind``, :meth:`~Checkpointable.model_config`) and rebuilt
(:meth:`~Checkpointable.from_model_config`); loading names the class
(``MotionVAE.load(path)``, or :func:`load_model_checkpoint` ``(path, MotionVAE)``), so no module
keeps a registry of all model classes.

Exported weights (:func:`export_weights`) drop the optimizer and may store the floating-point
weights as float16 to keep shipped files small; loading casts them back to float32.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import torch
from torch import Tensor, nn

from smartmocap.errors import InputError

FORMAT = "smartmocap-prior-1"

M = TypeVar("M", bound="Checkpointable")


class Checkpointable(nn.Module):
    """Base of the models stored as checkpoints (module docstring). Parameter-free: a subclass's
    state dict is its own."""

    kind: ClassVar[str]
    """The checkpoint's ``kind`` string of the class (e.g. ``"motion_vae"``)."""
    train_config: dict | None = None
    """The ``config`` of the checkpoint the model was loaded from (None for a new model)."""

    def model_config(self) -> dict:
        """The constructor arguments as a plain dict (stored in checkpoints)."""
        raise NotImplementedError

    @classmethod
    def from_model_config(cls: type[M], d: dict) -> M:
        """Build an (untrained) model from :meth:`model_config`'s dict."""
        raise NotImplementedError

    def checkpoint_stats(self) -> dict[str, Tensor] | None:
        """The checkpoint's ``stats`` entry (None: the model has no separate data stats)."""
        return None

    @classmethod
    def load(cls: type[M], path: str | Path, map_location: str | torch.device = "cpu") -> M:
        """Restore model and training config from a checkpoint of this class; eval mode.

        Reads training checkpoints (``last.pt``/``best.pt``) and exported weights alike."""
        return load_model_checkpoint(path, cls, map_location)

    def save(self, path: str | Path, config: dict | None = None) -> None:
        """Write the model as a checkpoint without optimizer state (``config``: the training
        config to store; epoch and step 0)."""
        save_checkpoint(path, make_checkpoint(self, None, config or {}, 0, 0, math.inf))


def make_checkpoint(model: Checkpointable, optimizer: torch.optim.Optimizer | None, config: dict,
                    epoch: int, step: int, best_val: float, metrics: dict | None = None) -> dict:
    """Assemble the checkpoint dict of a model (the plain one, not its DDP wrapper)."""
    return {
        "format": FORMAT,
        "kind": type(model).kind,
        "model_config": model.model_config(),
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer_state": None if optimizer is None else optimizer.state_dict(),
        "config": dict(config),
        "stats": model.checkpoint_stats(),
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


def model_from_checkpoint(ckpt: dict, cls: type[M]) -> M:
    """Build the ``cls`` model of a checkpoint dict and load its weights (float32, train mode)."""
    model = cls.from_model_config(ckpt["model_config"])
    model.load_state_dict(ckpt["model_state"])  # copies (and casts) into float32 params
    model.train_config = dict(ckpt["config"])
    return model


def load_model_checkpoint(path: str | Path, cls: type[M], map_location: str | torch.device = "cpu") -> M:
    """Load a ``cls`` model from ``path``, in eval mode on ``map_location``; a checkpoint of
    another kind raises :class:`InputError`."""
    ckpt = load_checkpoint(path, "cpu")
    if ckpt["kind"] != cls.kind:
        raise InputError(path, f"checkpoint holds a {ckpt['kind']}, not a {cls.kind}")
    return model_from_checkpoint(ckpt, cls).to(map_location).eval()


def export_weights(src: str | Path, dst: str | Path, dtype: torch.dtype = torch.float16) -> Path:
    """Strip a training checkpoint to shippable weights (no optimizer; floats as ``dtype``)."""
    ckpt = load_checkpoint(src)
    out: dict[str, Any] = dict(ckpt)
    out["optimizer_state"] = None
    out["model_state"] = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in ckpt["model_state"].items()}
    out["weights_dtype"] = str(dtype).removeprefix("torch.")
    save_checkpoint(dst, out)
    return Path(dst)
