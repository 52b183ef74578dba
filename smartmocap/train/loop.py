"""The training loop of the priors and the keypoint regressor: one flat loop.

What differs between the trainings (model, batch loss, validation metrics and their names) is a
task object (:class:`~smartmocap.train.task.TrainTask`); the loop's own settings are the fields
of :class:`LoopConfig`, which the run's config derives from (the priors' ``TrainConfig``, the
regressor's ``RegressorTrainConfig``: the loop's fields are YAML keys of theirs), so the run's
config is the loop's config. A training is two calls, with its data and task built in between::

    run = start_run(cfg, MotionTask, resume, overwrite)                   # the checks
    train_set, val_set = ...                                              # the data
    return train_loop(run, MotionTask(cfg, stats), train_set, val_set)    # the loop

Single process on CPU or one GPU (``device``), or DistributedDataParallel when launched by
``torchrun`` (``WORLD_SIZE > 1``): each process takes ``LOCAL_RANK``'s GPU (NCCL) or the CPU
(gloo), a ``DistributedSampler`` shards the data and only rank 0 writes files.

Run directory (``out``, :mod:`smartmocap.train.run_files`): ``config.yaml`` (resolved config),
``log.csv`` (one row per epoch), ``loss.png`` (curves), ``last.pt`` (every epoch), ``best.pt``
(best validation metric: the task's ``metric_names[0]``, e.g. MPJPE in cm for the motion prior,
mean geodesic error in degrees for the pose prior), ``weights.pt`` (``best.pt`` exported without
optimizer state, ``export_dtype`` weights), ``nonfinite_batch.pt`` (only when a step produced
NaN/inf, which stops training with epoch, step and batch).

Host syncs: a step only queues work on the device; the loss and its terms are summed there.
Every ``log_every`` steps and at the end of each epoch, one check reads back whether any loss
since the previous check was NaN/inf (and the running loss for the progress bar). The losses
and batches of the steps since the last check are kept, so a failed check names the first bad
step exactly (epoch, step, batch, clips), saves its batch to ``nonfinite_batch.pt`` and stops
before the epoch's checkpoint is written: ``last.pt`` never holds the diverged weights.

Determinism: the shuffle order of epoch ``e`` and the reparametrization noise are seeded by
``(seed, e, rank)``, so resuming from an epoch's ``last.pt`` continues exactly as an
uninterrupted run would (with data sets that do not resample windows themselves). A run
stopped by ``max_steps`` mid-epoch saves the model with the epoch counted as unfinished, so a
resume repeats that epoch.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from smartmocap import config
from smartmocap.errors import InputError
from smartmocap.train.checkpoint import export_weights, load_checkpoint, make_checkpoint, save_checkpoint
from smartmocap.train.run_files import append_log, plot_log, prepare_run_dir
from smartmocap.train.task import ModelT, TrainTask

__all__ = ["LoopConfig", "NonFiniteLossError", "Run", "evaluate", "learning_rate", "start_run", "train_loop"]


@dataclass
class LoopConfig:
    """The loop's own settings. A run's config derives from it (its fields are YAML keys of the
    run's config) and redeclares a field where its default differs."""

    out: str = "runs/train"
    """Run directory for checkpoints, log, plot and the resolved config."""
    epochs: int = 100
    """Number of epochs (one epoch = every training item once)."""
    batch_size: int = 30
    """Items per optimizer step and process."""
    lr: float = 3e-5
    """Peak AdamW learning rate."""
    min_lr: float = 3e-6
    """Final learning rate of the cosine schedule."""
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """``"constant"`` or ``"cosine"`` (linear warmup, cosine decay to ``min_lr``)."""
    warmup_steps: int = 0
    """Linear warmup steps (both schedules)."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    beta1: float = 0.9
    """AdamW beta1."""
    beta2: float = 0.999
    """AdamW beta2."""
    grad_clip: float = 0.0
    """Clip the gradient norm to this value (0: no clipping)."""
    val_every: int = 10
    """Validate every this many epochs (and after the last one)."""
    log_every: int = 50
    """Steps between the host syncs of the loop: the NaN/inf check of the losses and the
    progress bar's running loss (also at the end of every epoch)."""
    device: str = "cpu"
    """``"cpu"``, ``"cuda"`` or ``"cuda:N"`` (under torchrun: each rank's LOCAL_RANK GPU)."""
    num_threads: int = 2
    """torch CPU threads (0: leave torch's default)."""
    num_workers: int = 0
    """DataLoader worker processes."""
    seed: int = 0
    """Seed of shuffling, window sampling, initialization and the per-step generator
    (reparametrization noise, random views)."""
    max_steps: int = 0
    """Stop after this many optimizer steps in total (0: no limit; for smoke tests)."""
    export_dtype: Literal["float32", "float16"] = "float32"
    """Dtype of the weights in the exported ``weights.pt`` (``"float32"`` or ``"float16"``)."""
    progress: bool = True
    """Show a tqdm progress bar (rank 0)."""


class NonFiniteLossError(RuntimeError):
    """A training step produced a NaN/inf loss; names the epoch, step, batch and clips, and the
    window of steps that one finiteness check covered."""

    def __init__(self, epoch: int, step: int, batch: int, clips: list[int], detail: str,
                 window: tuple[int, int] | None = None):
        self.epoch, self.step, self.batch, self.clips, self.window = epoch, step, batch, clips, window
        checked = f"; found by the check of steps {window[0]}-{window[1]}" if window is not None else ""
        super().__init__(f"non-finite {detail} at epoch {epoch}, step {step}, batch {batch} "
                         f"(clips {clips}){checked}; training stopped")


@dataclass
class Run:
    """A started run (:func:`start_run`): where it runs, where it writes, what it resumes."""

    cfg: LoopConfig
    """The run's config (a :class:`LoopConfig` subclass): its loop fields drive the loop; the
    whole config is written to ``config.yaml`` and stored in the checkpoints."""
    world: int
    """Processes (``WORLD_SIZE``; 1 without torchrun)."""
    rank: int
    """This process's rank (0 writes the files)."""
    device: torch.device
    """This process's device."""
    run_dir: Path
    """The run directory (``cfg.out``)."""
    resume: str | Path | None
    """The checkpoint resumed from, as given (None: a new run)."""
    ckpt: dict | None
    """Its contents (:func:`smartmocap.train.checkpoint.load_checkpoint`)."""
    description: str
    """What the run trains, in words (the task's ``description``)."""

    @property
    def distributed(self) -> bool:
        """Whether the run is one of several DDP processes."""
        return self.world > 1


# ---- helpers of the loop ---------------------------------------------------------------------

def learning_rate(cfg: LoopConfig, step: int, total_steps: int) -> float:
    """nanoGPT-style schedule: linear warmup, then constant or cosine decay to ``min_lr``."""
    if cfg.warmup_steps > 0 and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return cfg.lr
    span = max(1, total_steps - cfg.warmup_steps)
    ratio = min(1.0, max(0.0, (step - cfg.warmup_steps) / span))
    return cfg.min_lr + 0.5 * (1.0 + math.cos(math.pi * ratio)) * (cfg.lr - cfg.min_lr)


def _resolve_device(cfg: LoopConfig, local_rank: int, distributed: bool) -> torch.device:
    if cfg.device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError(None, f"device {cfg.device!r} requested but CUDA is not available")
        if distributed:
            torch.cuda.set_device(local_rank)
            return torch.device("cuda", local_rank)
        return torch.device(cfg.device)
    return torch.device("cpu")


@torch.no_grad()
def evaluate(task: TrainTask[ModelT], model: ModelT, loader: DataLoader, device: torch.device) -> dict[str, float]:
    """The task's validation metrics (e.g. reconstruction of the encoder mean) on ``loader``: the
    task's per-batch sums, summed over batches and the process group, over the item count."""
    was_training = model.training
    model.eval()
    sums = torch.zeros(len(task.metric_names) + 1, dtype=torch.float64, device=device)  # metrics..., count
    for batch in loader:
        sums += task.eval_sums(model, batch, device)
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.all_reduce(sums)
    model.train(was_training)
    *totals, n = sums.tolist()
    return {name: s / max(n, 1.0) for name, s in zip(task.metric_names, totals)}


class _StepWindow:
    """The steps since the last finiteness check: their losses on the device (written without a
    host sync) and their ``(step, batch index, batch)``, so that a failed check can name and save
    the first bad step."""

    def __init__(self, size: int, device: torch.device):
        self.loss = torch.zeros(size, dtype=torch.float32, device=device)  # (log_every,)
        self.items: list[tuple[int, int, dict]] = []

    def record(self, loss: Tensor, step: int, batch_index: int, batch: dict) -> None:
        self.loss[len(self.items)] = loss.detach()  # a device copy, no sync
        self.items.append((step, batch_index, batch))

    def first_nonfinite(self, distributed: bool) -> tuple[bool, int | None]:
        """One host sync: ``(any process saw NaN/inf, index of this process's first bad step)``."""
        bad = ~torch.isfinite(self.loss[: len(self.items)])
        flag = bad.any().to(torch.int32)
        if distributed:
            torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        if not bool(flag):
            return False, None
        idx = torch.nonzero(bad).flatten().tolist()
        return True, (idx[0] if idx else None)

    def reset(self) -> None:
        self.items = []


def _stop_nonfinite(window: _StepWindow, first: int | None, epoch: int, rank: int, run_dir: Path) -> None:
    """Raise :class:`NonFiniteLossError` for the window's first bad step (rank 0 saves its batch)."""
    span = (window.items[0][0], window.items[-1][0])
    if first is None:  # another process's loss
        step, i, _ = window.items[0]
        raise NonFiniteLossError(epoch, step, i, [], "loss on another process", span)
    step, i, batch = window.items[first]
    value = float(window.loss[first])
    clips = [int(c) for c in torch.as_tensor(batch["clip"]).flatten().tolist()] if "clip" in batch else []
    bad_input = any(torch.is_tensor(v) and v.is_floating_point() and not bool(torch.isfinite(v).all())
                    for v in batch.values())
    if rank == 0:
        save_checkpoint(run_dir / "nonfinite_batch.pt", {"batch": dict(batch), "epoch": epoch, "step": step,
                                                         "batch_index": i, "loss": value, "clips": clips,
                                                         "window_steps": list(span)})
    detail = f"loss ({value})" + (" from NaN/inf in the input batch" if bad_input else "")
    raise NonFiniteLossError(epoch, step, i, clips, detail, span)


# ---- the run ---------------------------------------------------------------------------------

def start_run(cfg: LoopConfig, task_cls: type[TrainTask[Any]], resume: str | Path | None = None,
              overwrite: bool = False) -> Run:
    """The checks and set-up before a run's data is built (``cfg``: the run's config, e.g. a
    ``TrainConfig``): the process layout (torchrun's ``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``),
    the device, torch's CPU threads, the checkpoint ``resume`` (it must hold a
    ``task_cls.model_class``) and the run directory (rank 0 creates it; an earlier run in it
    needs ``overwrite`` unless resuming)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    distributed = world > 1
    rank = int(os.environ.get("RANK", "0")) if distributed else 0
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if distributed else 0
    device = _resolve_device(cfg, local_rank, distributed)
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)

    ckpt = load_checkpoint(resume) if resume is not None else None
    what = task_cls.description
    if ckpt is not None and ckpt["kind"] != task_cls.model_class.kind:
        raise InputError(resume, f"checkpoint holds a {ckpt['kind']} but the config trains the {what}")
    run_dir = Path(cfg.out)
    if rank == 0:
        prepare_run_dir(run_dir, overwrite, resume=ckpt is not None)
    return Run(cfg, world, rank, device, run_dir, resume, ckpt, what)


def _model_and_optimizer(run: Run, task: TrainTask[ModelT]
                         ) -> tuple[nn.Module, nn.Module, torch.optim.Optimizer, tuple[int, int, float]]:
    """The task's model (seeded, or the resumed checkpoint's weights) on the run's device, its AdamW
    optimizer and its DDP wrapper (the model itself in one process): ``(model, ddp_model,
    optimizer, (start_epoch, step, best_val))``."""
    cfg, device, ckpt = run.cfg, run.device, run.ckpt
    with torch.random.fork_rng(devices=[]):  # seeded initialization, global RNG untouched
        torch.manual_seed(cfg.seed)
        model = task.build_model()
    start_epoch, step, best_val = 0, 0, math.inf
    if ckpt is not None:
        if ckpt["model_config"] != model.model_config():
            raise InputError(run.resume, f"checkpoint model {ckpt['model_config']} differs from the config's "
                             f"{model.model_config()}")
        model.load_state_dict(ckpt["model_state"])
        start_epoch, step, best_val = int(ckpt["epoch"]), int(ckpt["step"]), float(ckpt["best_val"])
    model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=(cfg.beta1, cfg.beta2),
                                  weight_decay=cfg.weight_decay)
    if ckpt is not None and ckpt.get("optimizer_state") is not None:
        optimizer.load_state_dict(ckpt["optimizer_state"])

    if run.distributed:
        backend = "nccl" if device.type == "cuda" else "gloo"
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend)
        ddp_model: nn.Module = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)
    else:
        ddp_model = model
    return model, ddp_model, optimizer, (start_epoch, step, best_val)


def _loaders(run: Run, train_set: Dataset, val_set: Dataset | None
             ) -> tuple[DistributedSampler, DataLoader, DataLoader | None]:
    """The training set's sampler (sharded over the processes, reshuffled per epoch) and loader,
    and the validation loader (None without validation items)."""
    cfg, world, rank, device = run.cfg, run.world, run.rank, run.device
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True)
    loader = DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler, drop_last=True,
                        num_workers=cfg.num_workers, pin_memory=device.type == "cuda")
    val_loader = None
    if val_set is not None and len(val_set) > 0:
        val_sampler = DistributedSampler(val_set, num_replicas=world, rank=rank, shuffle=False)
        val_loader = DataLoader(val_set, batch_size=max(cfg.batch_size, 256), sampler=val_sampler,
                                num_workers=cfg.num_workers)
    return sampler, loader, val_loader


@dataclass
class _EpochRecord:
    """What one epoch of :func:`train_loop` leaves to log and checkpoint."""

    epoch: int
    done_epochs: int
    step: int
    lr: float
    w_kl: float
    means: list[float]
    """(1 + terms,) the epoch's mean loss, then its terms."""
    seconds: float
    val_metrics: dict[str, float]
    metrics: dict[str, float]
    """The last validation metrics (stored in the checkpoint)."""
    last: bool
    no_validation: bool


def _record_epoch(run: Run, task: TrainTask[ModelT], model: nn.Module, optimizer: torch.optim.Optimizer,
                  log_csv: Path, columns: list[str], resolved: dict, pbar, rec: _EpochRecord, best_val: float) -> float:
    """Rank 0's end of an epoch: a ``log.csv`` row, ``last.pt`` (and ``best.pt`` when the first
    validation metric improved, or at the end without validation), the plot; returns ``best_val``."""
    epoch, step, lr, w_kl, means, val_metrics = rec.epoch, rec.step, rec.lr, rec.w_kl, rec.means, rec.val_metrics
    run_dir = run.run_dir
    row = {"epoch": epoch + 1, "step": step, "lr": f"{lr:.3g}", "w_kl": f"{w_kl:.4g}",
           "train_loss": f"{means[0]:.6g}", "epoch_time_s": f"{rec.seconds:.1f}"}
    row.update({f"train_{t}": f"{m:.6g}" for t, m in zip(task.terms, means[1:])})
    row.update({k: f"{v:.5g}" for k, v in val_metrics.items()})
    append_log(log_csv, columns, row)
    key = task.metric_names[0]
    improved = key in val_metrics and val_metrics[key] < best_val
    if improved:
        best_val = val_metrics[key]
    ck = make_checkpoint(model, optimizer, resolved, rec.done_epochs, step, best_val, rec.metrics)
    save_checkpoint(run_dir / "last.pt", ck)
    if improved or (rec.no_validation and rec.last):
        save_checkpoint(run_dir / "best.pt", ck)
    plot_log(log_csv, run_dir / "loss.png")
    if pbar is not None and val_metrics:
        pbar.write(f"epoch {epoch + 1}: " + ", ".join(f"{k} {v:.3f}" for k, v in val_metrics.items()))
    return best_val


def train_loop(run: Run, task: TrainTask[ModelT], train_set: Dataset, val_set: Dataset | None,
               data_source: str | None = None) -> Path:
    """Train the task's model on ``train_set`` (validating on ``val_set``); returns the run directory.

    ``run``: from :func:`start_run` (resuming: the model, optimizer, epoch and step of its
    checkpoint; ``run.cfg``, the run's whole config, is written to ``config.yaml`` and stored in
    the checkpoints); ``data_source``: the data folder(s), for the message when the training set
    is smaller than one batch.
    """
    cfg, world, rank, device, run_dir = run.cfg, run.world, run.rank, run.device, run.run_dir
    distributed = run.distributed
    if len(train_set) < cfg.batch_size * world:
        raise InputError(data_source, f"{len(train_set)} training items are fewer than one batch "
                         f"(batch_size {cfg.batch_size} x {world} processes)")

    task = task.to(device)
    model, ddp_model, optimizer, (start_epoch, step, best_val) = _model_and_optimizer(run, task)
    sampler, loader, val_loader = _loaders(run, train_set, val_set)
    steps_per_epoch = len(loader)
    total_steps = cfg.epochs * steps_per_epoch

    log_csv, columns = run_dir / "log.csv", ["epoch", "step", "lr", "w_kl", "train_loss"]
    columns += [f"train_{t}" for t in task.terms] + list(task.metric_names) + ["epoch_time_s"]
    resolved = config.to_dict(cfg)
    if rank == 0:
        meta = {"world_size": world, "resumed_from": str(run.resume) if run.resume else None,
                "steps_per_epoch": steps_per_epoch, "torch": str(torch.__version__)}
        config.dump(cfg, run_dir / "config.yaml", extra={"_run": meta})

    pbar = None
    if rank == 0 and cfg.progress:
        from tqdm import tqdm

        pbar = tqdm(total=total_steps, initial=min(step, total_steps), desc=f"train {run.description}",
                    unit="step", dynamic_ncols=True, mininterval=2.0)
    metrics: dict[str, float] = {}
    window = _StepWindow(cfg.log_every, device)
    try:
        for epoch in range(start_epoch, cfg.epochs):
            sampler.set_epoch(epoch)
            if hasattr(train_set, "set_epoch"):  # data sets that draw new windows every epoch
                train_set.set_epoch(epoch)
            gen = torch.Generator(device=device).manual_seed(cfg.seed * 1_000_003 + epoch * 1009 + rank)
            ddp_model.train()
            t0 = time.time()
            sums = torch.zeros(1 + len(task.terms), dtype=torch.float64, device=device)  # (1 + terms,) loss, terms...
            n_batches, stopped = 0, False
            lr, w_kl = cfg.lr, 0.0
            for i, batch in enumerate(loader):
                lr = learning_rate(cfg, step, total_steps)
                for g in optimizer.param_groups:
                    g["lr"] = lr
                w_kl = task.kl_weight(epoch + i / steps_per_epoch)
                loss, terms = task.loss(ddp_model, batch, device, gen, w_kl)
                window.record(loss, step, i, batch)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip > 0:
                    nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                step += 1
                n_batches += 1
                sums += torch.stack([loss.detach()] + [terms[t].detach() for t in task.terms]).double()
                if pbar is not None:
                    pbar.update(1)
                if step % cfg.log_every == 0:  # the only host syncs of the step loop
                    bad, first = window.first_nonfinite(distributed)
                    if bad:
                        _stop_nonfinite(window, first, epoch, rank, run_dir)
                    window.reset()
                    if pbar is not None:
                        pbar.set_postfix(epoch=epoch, loss=f"{float(sums[0]) / n_batches:.4f}", w_kl=f"{w_kl:.2f}",
                                         refresh=False)
                if cfg.max_steps and step >= cfg.max_steps:
                    stopped = i + 1 < steps_per_epoch
                    break
            bad, first = window.first_nonfinite(distributed)  # the epoch's last steps
            if bad:
                _stop_nonfinite(window, first, epoch, rank, run_dir)
            window.reset()
            if distributed:  # (1 + terms + 1,): the sums and the batch count of every process
                t = torch.cat([sums, torch.tensor([float(n_batches)], dtype=torch.float64, device=device)])
                torch.distributed.all_reduce(t)
                sums, n_batches = t[:-1] / world, int(t[-1].item()) // world
            means = (sums / max(n_batches, 1)).tolist()
            done_epochs = epoch if stopped else epoch + 1
            last = (done_epochs >= cfg.epochs) or bool(cfg.max_steps and step >= cfg.max_steps)
            val_metrics: dict[str, float] = {}
            if val_loader is not None and (((epoch + 1) % cfg.val_every == 0 and not stopped) or last):
                val_metrics = evaluate(task, model, val_loader, device)
                metrics = val_metrics
            if rank == 0:
                best_val = _record_epoch(run, task, model, optimizer, log_csv, columns, resolved, pbar,
                                         _EpochRecord(epoch, done_epochs, step, lr, w_kl, means, time.time() - t0,
                                                      val_metrics, metrics, last, val_loader is None), best_val)
            if last:
                break
        if rank == 0:
            src = run_dir / "best.pt" if (run_dir / "best.pt").is_file() else run_dir / "last.pt"
            if src.is_file():
                export_weights(src, run_dir / "weights.pt", getattr(torch, cfg.export_dtype))
        if distributed:
            torch.distributed.barrier()  # rank 0 has written everything
    finally:
        if pbar is not None:
            pbar.close()
        if distributed and torch.distributed.is_initialized():
            ddp_model = model  # drop the DDP wrapper (and its reducer) before the process group
            del loader, val_loader
            torch.distributed.destroy_process_group()
    return run_dir
