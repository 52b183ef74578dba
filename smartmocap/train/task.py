"""The training loop's task interface: what differs between the trainings (:class:`TrainTask`).

The loop of :mod:`smartmocap.train.loop` calls only this interface; the motion and pose priors
(``smartmocap/priors/tasks.py``) and the keypoint regressor (``smartmocap/regressor/task.py``)
implement it:

- ``model_class``, ``description``: the model trained (its ``kind`` is the checkpoints') and how
  the run names it (progress bar, errors);
- ``to(device)``: move the task's own tensors (e.g. the pose task's rest joints);
- ``build_model()``: an untrained model of the configured size;
- ``kl_weight(epoch)``: the KL weight at a (fractional) epoch (0 for a model that is no VAE);
- ``loss(model, batch, device, generator, w_kl) -> (loss, terms)``: the batch loss and its
  unweighted terms (0-d tensors, named by ``terms``), on the device, no host sync; ``model`` is
  the (possibly DDP-wrapped) model being trained;
- ``eval_sums(model, batch, device) -> (len(metric_names) + 1,) float64``: per-metric sums over
  the batch's items and the item count (the loop sums them over batches and processes and
  divides); ``metric_names[0]`` (lower is better) selects ``best.pt``.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, TypeVar

import torch
from torch import Tensor, nn

from smartmocap.train.checkpoint import Checkpointable

ModelT = TypeVar("ModelT", bound=Checkpointable)


class TrainTask(Protocol[ModelT]):
    """The interface the training loop uses (module docstring); ``ModelT``: the model class."""

    model_class: ClassVar[type[Checkpointable]]
    """The model class trained; its ``kind`` names the checkpoints (:mod:`smartmocap.train.checkpoint`)."""
    description: ClassVar[str]
    """What the run trains, in words (e.g. ``"motion prior"``)."""
    terms: ClassVar[tuple[str, ...]]
    """Names of the loss terms, logged as ``train_<term>``."""
    metric_names: ClassVar[tuple[str, ...]]
    """Validation metrics (lower is better); the first one selects ``best.pt``."""

    def to(self, device: torch.device) -> TrainTask[ModelT]: ...

    def build_model(self) -> ModelT: ...

    def kl_weight(self, epoch: float) -> float: ...

    def loss(self, model: nn.Module, batch: dict[str, Any], device: torch.device, generator: torch.Generator,
             w_kl: float) -> tuple[Tensor, dict[str, Tensor]]: ...

    def eval_sums(self, model: ModelT, batch: dict[str, Any], device: torch.device) -> Tensor: ...
