"""Training of the motion and pose priors (``smartmocap train-prior``): one flat loop.

The loop is the same for both priors; what differs (model, batch loss, validation metrics and
their names, data) is a task object of :mod:`smartmocap.priors.tasks` chosen by ``prior``.

Single process on CPU or one GPU (``device``), or DistributedDataParallel when launched by
``torchrun`` (``WORLD_SIZE > 1``): each process takes ``LOCAL_RANK``'s GPU (NCCL) or the CPU
(gloo), a ``DistributedSampler`` shards the data and only rank 0 writes files.

Run directory (``out``): ``config.yaml`` (resolved config), ``log.csv`` (one row per epoch),
``loss.png`` (curves), ``last.pt`` (every epoch), ``best.pt`` (best validation error: MPJPE in
cm for the motion prior, mean geodesic error in degrees for the pose prior), ``weights.pt``
(``best.pt`` exported without optimizer state, ``export_dtype`` weights), ``nonfinite_batch.pt``
(only when a step produced NaN/inf, which stops training with epoch, step and batch).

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

import csv
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from smartmocap import config
from smartmocap.data.poses import PoseFrameDataset
from smartmocap.errors import InputError
from smartmocap.priors.checkpoint import export_weights, load_checkpoint, make_checkpoint, save_checkpoint
from smartmocap.priors.tasks import TASKS, PriorTask, make_task

__all__ = ["RUN_FILES", "NonFiniteLossError", "PoseFrameDataset", "TrainConfig", "build_datasets", "build_model",
           "config_from_dict", "evaluate", "find_clips", "learning_rate", "load_config", "plot_log",
           "prepare_run_dir", "train_prior"]

RUN_FILES = ("config.yaml", "log.csv", "loss.png", "last.pt", "best.pt", "weights.pt", "nonfinite_batch.pt")


@dataclass
class TrainConfig:
    """Everything a prior training run needs; ``configs/prior/*.yaml`` set these keys."""

    prior: Literal["motion", "pose"] = "motion"
    """Which prior: ``"motion"`` (motion VAE over 25-frame windows) or ``"pose"`` (VPoser-style)."""
    data: list[str] = field(default_factory=list)
    """Folder(s) of processed AMASS-layout clips (``*.npz``, searched recursively); one folder
    may be given as a string."""
    out: str = "runs/prior"
    """Run directory for checkpoints, log, plot and the resolved config."""
    body_model: str = "standin"
    """Body model for joint positions (``"standin"`` or a SMPL/SMPL+H file); mean shape is used."""
    width: int = 1024
    """Motion VAE channel width D (paper: 1024)."""
    latent: int = 1024
    """Motion VAE latent size L (paper: 1024)."""
    pose_hidden: int = 512
    """Pose VAE hidden width (VPoser v2: 512)."""
    pose_latent: int = 32
    """Pose VAE latent size (VPoser: 32)."""
    window: int = 25
    """Motion window length in frames (paper: 25 at 30 fps)."""
    val_fraction: float = 0.2
    """Fraction of clips (whole files) held out for validation (paper: 20 %)."""
    split_seed: int = 0
    """Seed of the train/validation split of the clips."""
    val_pool: list[str] = field(default_factory=lambda: ["*"])
    """Glob patterns (clip file stems) of the clips the validation split is drawn from
    (``val_fraction`` of them); clips outside the pool all train (data/windows.py ``assign_splits``)."""
    oversample: dict[str, int] = field(default_factory=dict)
    """Training clips whose stem matches a pattern are used this many times per epoch (e.g.
    ``{"dataset-1_*": 6}``: the 138 dataset-1 clips weigh as ~830 among dataset-2's 2700)."""
    test_clips: list[str] = field(default_factory=list)
    """Glob patterns (clip file stems) of a test split: never trained or validated on
    (e.g. ``dataset-2_*_00[123]``, the Bandai-Namco dataset-2 test takes)."""
    windows_per_clip: int = 1
    """Random windows drawn per training clip per epoch (paper: 1; small data sets need more)."""
    val_windows_per_clip: int = 8
    """Fixed windows per validation clip."""
    pose_frame_stride: int = 1
    """Pose prior: use every k-th frame of each clip."""
    mirror: bool = False
    """Augment: mirror each training item left-right with probability 0.5 (priors/augment.py)."""
    dropout: float = 0.0
    """Motion prior: dropout on the encoder's flattened output and the decoder's first layer
    (paper: 0; parameter-free, the checkpoint layout is unchanged)."""
    refloor: bool = True
    """Motion prior: put the mean-shape body's floor at z = 0 in every training window
    (``MotionWindowDataset(refloor=...)``); weights trained before this existed used False."""
    speed_range: list[float] | None = None
    """Augment (motion prior): play each training window at a random speed in ``[lo, hi]``
    (log-uniform; data/windows.py); ``None`` keeps the clips' own speed."""
    epochs: int = 100
    """Number of epochs (one epoch = every training item once)."""
    batch_size: int = 30
    """Items per optimizer step and process (paper: 30)."""
    lr: float = 3e-5
    """Peak AdamW learning rate (paper: 3e-5)."""
    min_lr: float = 3e-6
    """Final learning rate of the cosine schedule."""
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """``"constant"`` (paper) or ``"cosine"`` (linear warmup, cosine decay to ``min_lr``)."""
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
    rec_weight: float = 5.0
    """Motion VAE: weight of the reconstruction MSE (paper: 5)."""
    kl_max: float = 1.0
    """Motion VAE: KL weight at the top of each annealing cycle (paper: 1)."""
    kl_cycle_epochs: float = 20.0
    """Motion VAE: length of the cyclic KL annealing cycle in epochs (paper: 20; 0: constant)."""
    kl_ramp_epochs: float = 10.0
    """Motion VAE: epochs of the linear 0 -> kl_max ramp at the start of each cycle (paper: 10)."""
    pose_w_rot: float = 0.5
    """Pose VAE: weight of the rotation-matrix reconstruction term (see priors/losses.py)."""
    pose_w_jpos: float = 10.0
    """Pose VAE: weight of the joint-position reconstruction term (m^2)."""
    pose_w_kl: float = 0.005
    """Pose VAE: weight of the KL term (VPoser v2: 0.005)."""
    val_every: int = 10
    """Validate every this many epochs (and after the last one; paper: 10)."""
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
    """Seed of shuffling, window sampling and reparametrization noise."""
    max_steps: int = 0
    """Stop after this many optimizer steps in total (0: no limit; for smoke tests)."""
    export_dtype: Literal["float32", "float16"] = "float32"
    """Dtype of the weights in the exported ``weights.pt`` (``"float32"`` or ``"float16"``)."""
    progress: bool = True
    """Show a tqdm progress bar (rank 0)."""

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`InputError` on impossible values (naming the config field)."""
        def bad(msg: str) -> None:
            raise InputError(source, msg)

        if self.prior not in TASKS:
            bad(f"prior must be one of {', '.join(map(repr, TASKS))}, got {self.prior!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            bad(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.export_dtype not in ("float32", "float16"):
            bad(f"export_dtype must be 'float32' or 'float16', got {self.export_dtype!r}")
        if not 0.0 <= self.dropout < 1.0:
            bad(f"dropout must be in [0, 1), got {self.dropout}")
        for name in ("width", "latent", "pose_hidden", "pose_latent", "window", "windows_per_clip",
                     "val_windows_per_clip", "pose_frame_stride", "epochs", "batch_size", "val_every", "log_every"):
            if getattr(self, name) < 1:
                bad(f"{name} must be >= 1, got {getattr(self, name)}")
        bad_factors = {k: v for k, v in self.oversample.items() if int(v) < 1}
        if bad_factors:
            bad(f"oversample factors must be >= 1, got {bad_factors}")
        if not 0.0 <= self.val_fraction < 1.0:
            bad(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            bad(f"lr must be positive, got {self.lr}")
        sr = self.speed_range
        if sr is not None and not (len(sr) == 2 and 0 < sr[0] <= sr[1] and math.isfinite(sr[1])):
            bad(f"speed_range must be null or [lo, hi] with 0 < lo <= hi, got {list(sr)}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            bad(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None,
                sets: Sequence[str] = ()) -> TrainConfig:
    """Read a YAML config (keys of :class:`TrainConfig`), apply ``overrides`` (None values
    are ignored), then ``sets`` (``"key=value"`` strings), and validate. Unknown keys and wrong
    types raise :class:`InputError` (:mod:`smartmocap.config`)."""
    cfg = config.load(TrainConfig, path, overrides=overrides, sets=sets)
    cfg.validate(path)
    return cfg


def config_from_dict(raw: dict[str, Any], source: str | Path | None = None) -> TrainConfig:
    """A validated :class:`TrainConfig` from a dict (e.g. a checkpoint's ``config``); keys
    starting with ``_`` (a run's metadata) are skipped."""
    cfg = config.from_dict(TrainConfig, raw, source)
    cfg.validate(source)
    return cfg


class NonFiniteLossError(RuntimeError):
    """A training step produced a NaN/inf loss; names the epoch, step, batch and clips, and the
    window of steps that one finiteness check covered."""

    def __init__(self, epoch: int, step: int, batch: int, clips: list[int], detail: str,
                 window: tuple[int, int] | None = None):
        self.epoch, self.step, self.batch, self.clips, self.window = epoch, step, batch, clips, window
        checked = f"; found by the check of steps {window[0]}-{window[1]}" if window is not None else ""
        super().__init__(f"non-finite {detail} at epoch {epoch}, step {step}, batch {batch} "
                         f"(clips {clips}){checked}; training stopped")


# ---- data -----------------------------------------------------------------------------------

def find_clips(data: str | Path | Sequence[str | Path]) -> list[Path]:
    """Sorted clip files under the folder(s) ``data`` (:func:`smartmocap.data.amass.find_clips`);
    raises :class:`InputError` when a folder is missing or holds none, or two clips share a name
    (splits are by file stem)."""
    from smartmocap.data import amass

    roots = [data] if isinstance(data, (str, Path)) else list(data)
    roots = [r for r in roots if str(r)]
    if not roots:
        raise InputError(None, "no training data given (config field 'data': folder(s) of processed .npz clips)")
    paths: list[Path] = []
    for r in roots:
        root = Path(r)
        if not root.is_dir():
            raise InputError(root, "data folder not found")
        found = amass.find_clips(root)
        if not found:
            raise InputError(root, "no .npz clips in the data folder")
        paths += found
    stems: dict[str, Path] = {}
    for p in paths:
        if p.stem in stems and stems[p.stem] != p:
            raise InputError(p, f"clip name also used by {stems[p.stem]} (splits go by file name)")
        stems[p.stem] = p
    return sorted(paths)


def oversample(paths: Sequence[Path], factors: dict[str, int]) -> list[Path]:
    """Each training clip repeated ``factors[pattern]`` times when its stem matches ``pattern``
    (the first matching pattern counts; others once), so a small data set mixed into a large one
    is seen as often as wanted. A repeated clip draws its own random windows."""
    from smartmocap.data.windows import matches

    out: list[Path] = []
    for p in paths:
        k = next((int(f) for pat, f in factors.items() if matches(p, [pat])), 1)
        out += [Path(p)] * k
    return out


def build_datasets(cfg: TrainConfig) -> tuple[Dataset, Dataset | None, tuple[Tensor, Tensor] | None, Tensor | None]:
    """Datasets of ``cfg.data`` -> ``(train, val | None, feature stats | None, rest joints (22, 3))``.

    The split is by file (``assign_splits``: ``val_pool``, ``test_clips``); the task of
    ``cfg.prior`` makes the datasets and the stats (the motion prior's come from the training set).
    """
    paths = find_clips(cfg.data)
    from smartmocap.body.model import load_body_model
    from smartmocap.data.windows import assign_splits

    split = assign_splits(paths, cfg.val_fraction, cfg.split_seed, cfg.val_pool, cfg.test_clips)
    train_paths, val_paths = split["train"], split["val"]
    if not train_paths:
        raise InputError(", ".join(cfg.data), "no training clips left after the validation and test splits "
                         "(config fields val_fraction, val_pool, test_clips)")
    train_paths = oversample(train_paths, cfg.oversample)
    body_model = load_body_model(cfg.body_model)
    rest = body_model.rest_joints(torch.zeros(1, 10))[0, :22].float()
    task = TASKS[cfg.prior]
    train, val = task.datasets(cfg, train_paths, val_paths, body_model)
    return train, val, task.data_stats(train), rest


def build_model(cfg: TrainConfig) -> nn.Module:
    """An untrained prior of the configured kind and size."""
    return make_task(cfg).build_model()


# ---- helpers of the loop ---------------------------------------------------------------------

def learning_rate(cfg: TrainConfig, step: int, total_steps: int) -> float:
    """nanoGPT-style schedule: linear warmup, then constant or cosine decay to ``min_lr``."""
    if cfg.warmup_steps > 0 and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return cfg.lr
    span = max(1, total_steps - cfg.warmup_steps)
    ratio = min(1.0, max(0.0, (step - cfg.warmup_steps) / span))
    return cfg.min_lr + 0.5 * (1.0 + math.cos(math.pi * ratio)) * (cfg.lr - cfg.min_lr)


def _resolve_device(cfg: TrainConfig, local_rank: int, distributed: bool) -> torch.device:
    if cfg.device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError(None, f"device {cfg.device!r} requested but CUDA is not available")
        if distributed:
            torch.cuda.set_device(local_rank)
            return torch.device("cuda", local_rank)
        return torch.device(cfg.device)
    return torch.device("cpu")


@torch.no_grad()
def evaluate(task: PriorTask, model: nn.Module, loader: DataLoader, device: torch.device) -> dict[str, float]:
    """The task's validation metrics (reconstruction of the encoder mean) on ``loader``: the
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


def _read_log(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _append_log(path: Path, columns: list[str], row: dict[str, Any]) -> None:
    new = not path.is_file()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        if new:
            w.writeheader()
        w.writerow({k: ("" if row.get(k) is None else row[k]) for k in columns})


def plot_log(log_csv: str | Path, png: str | Path) -> None:
    """Loss curves (train total and terms, log scale) and validation errors per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _read_log(Path(log_csv))
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for k in [c for c in rows[0] if c.startswith("train_")]:
        vals = [float(r[k]) if r[k] not in ("", None) else float("nan") for r in rows]
        if any(v > 0 for v in vals if math.isfinite(v)):
            a1.plot(ep, vals, label=k)
    a1.set_yscale("log")
    a1.set_xlabel("epoch")
    a1.set_title("training loss")
    a1.legend(fontsize=8)
    for k in [c for c in rows[0] if c.startswith("val_")]:
        pts = [(e, float(r[k])) for e, r in zip(ep, rows) if r[k] not in ("", None)]
        if pts:
            a2.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=k)
    a2.set_xlabel("epoch")
    a2.set_title("validation (encoder mean)")
    if a2.lines:
        a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def prepare_run_dir(out: str | Path, overwrite: bool, resume: bool) -> Path:
    """Create ``out``; refuse to clobber an earlier run unless ``overwrite`` (or resuming)."""
    out = Path(out)
    existing = [f for f in RUN_FILES if (out / f).exists()]
    if existing and not resume:
        if not overwrite:
            raise InputError(out, f"already holds a training run ({', '.join(existing)}); "
                             "train with overwrite to replace it, or resume from its last.pt to continue it")
        for f in existing:
            (out / f).unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


# ---- the loop --------------------------------------------------------------------------------

def train_prior(cfg: TrainConfig, resume: str | Path | None = None, overwrite: bool = False,
                datasets: tuple[Dataset, Dataset | None] | None = None,
                stats: tuple[Tensor, Tensor] | None = None, rest_joints: Tensor | None = None,
                task: PriorTask | None = None) -> Path:
    """Train a prior (or any model a task object describes); returns the run directory.

    ``datasets`` (train, val) replace ``cfg.data`` (tests, custom data); then ``stats`` (motion
    feature mean/std, 198 values each; computed from the training set when None) and
    ``rest_joints (22, 3)`` (pose prior joint term; off when None) come with them.
    ``resume``: a ``last.pt`` to continue from (its model, optimizer, stats, epoch and step).
    ``task``: a task object of another kind than ``cfg.prior``'s (the keypoint regressor's,
    ``smartmocap/regressor/task.py``) with its ``datasets``; ``cfg`` then only needs the loop's
    fields (epochs, batch_size, lr..., out, device, seed, log_every, val_every, max_steps).
    """
    cfg.validate()
    if task is not None and datasets is None:
        raise ValueError("a custom task needs its datasets")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    distributed = world > 1
    rank = int(os.environ.get("RANK", "0")) if distributed else 0
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if distributed else 0
    device = _resolve_device(cfg, local_rank, distributed)
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)

    ckpt = load_checkpoint(resume) if resume is not None else None
    task_cls = type(task) if task is not None else TASKS[cfg.prior]
    what = getattr(task, "description", None) or f"{cfg.prior} prior"
    if ckpt is not None and ckpt["kind"] != task_cls.checkpoint_kind:
        raise InputError(resume, f"checkpoint holds a {ckpt['kind']} but the config trains the {what}")
    run_dir = Path(cfg.out)
    if rank == 0:
        prepare_run_dir(run_dir, overwrite, resume=ckpt is not None)

    # data (all input checks happen here, before any training work)
    if datasets is None:
        train_set, val_set, data_stats, rest_joints = build_datasets(cfg)
        stats = stats if stats is not None else data_stats
    else:
        train_set, val_set = datasets
        if stats is None and ckpt is None and task is None:
            stats = task_cls.data_stats(train_set)
    if len(train_set) < cfg.batch_size * world:
        raise InputError(", ".join(cfg.data) or None, f"{len(train_set)} training items are fewer than one batch "
                         f"(batch_size {cfg.batch_size} x {world} processes)")

    task = (task if task is not None else make_task(cfg, stats=stats, rest_joints=rest_joints)).to(device)
    with torch.random.fork_rng(devices=[]):  # seeded initialization, global RNG untouched
        torch.manual_seed(cfg.seed)
        model = task.build_model()
    start_epoch, step, best_val = 0, 0, math.inf
    if ckpt is not None:
        if ckpt["model_config"] != model.model_config():
            raise InputError(resume, f"checkpoint model {ckpt['model_config']} differs from the config's "
                             f"{model.model_config()}")
        model.load_state_dict(ckpt["model_state"])
        start_epoch, step, best_val = int(ckpt["epoch"]), int(ckpt["step"]), float(ckpt["best_val"])
    model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=(cfg.beta1, cfg.beta2),
                                  weight_decay=cfg.weight_decay)
    if ckpt is not None and ckpt.get("optimizer_state") is not None:
        optimizer.load_state_dict(ckpt["optimizer_state"])

    if distributed:
        backend = "nccl" if device.type == "cuda" else "gloo"
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend)
        ddp_model: nn.Module = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)
    else:
        ddp_model = model

    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=cfg.seed, drop_last=True)
    loader = DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler, drop_last=True,
                        num_workers=cfg.num_workers, pin_memory=device.type == "cuda")
    val_loader = None
    if val_set is not None and len(val_set) > 0:
        val_sampler = DistributedSampler(val_set, num_replicas=world, rank=rank, shuffle=False)
        val_loader = DataLoader(val_set, batch_size=max(cfg.batch_size, 256), sampler=val_sampler,
                                num_workers=cfg.num_workers)
    steps_per_epoch = len(loader)
    total_steps = cfg.epochs * steps_per_epoch

    log_csv, columns = run_dir / "log.csv", ["epoch", "step", "lr", "w_kl", "train_loss"]
    columns += [f"train_{t}" for t in task.terms] + list(task.metric_names) + ["epoch_time_s"]
    resolved = config.to_dict(cfg)
    if rank == 0:
        meta = {"world_size": world, "resumed_from": str(resume) if resume else None,
                "steps_per_epoch": steps_per_epoch, "torch": str(torch.__version__)}
        config.dump(cfg, run_dir / "config.yaml", extra={"_run": meta})

    pbar = None
    if rank == 0 and cfg.progress:
        from tqdm import tqdm

        pbar = tqdm(total=total_steps, initial=min(step, total_steps), desc=f"train {what}",
                    unit="step", dynamic_ncols=True, mininterval=2.0)
    metrics: dict[str, float] = {}
    window = _StepWindow(cfg.log_every, device)
    try:
        for epoch in range(start_epoch, cfg.epochs):
            sampler.set_epoch(epoch)
            if hasattr(train_set, "set_epoch"):
                train_set.set_epoch(epoch)
            gen = torch.Generator(device=device).manual_seed(cfg.seed * 1_000_003 + epoch * 1009 + rank)
            ddp_model.train()
            t0 = time.time()
            sums = torch.zeros(1 + len(task.terms), dtype=torch.float64, device=device)  # loss, terms...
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
            if distributed:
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
                row = {"epoch": epoch + 1, "step": step, "lr": f"{lr:.3g}", "w_kl": f"{w_kl:.4g}",
                       "train_loss": f"{means[0]:.6g}", "epoch_time_s": f"{time.time() - t0:.1f}"}
                row.update({f"train_{t}": f"{m:.6g}" for t, m in zip(task.terms, means[1:])})
                row.update({k: f"{v:.5g}" for k, v in val_metrics.items()})
                _append_log(log_csv, columns, row)
                key = task.metric_names[0]
                improved = key in val_metrics and val_metrics[key] < best_val
                if improved:
                    best_val = val_metrics[key]
                ck = make_checkpoint(model, optimizer, resolved, done_epochs, step, best_val, metrics)
                save_checkpoint(run_dir / "last.pt", ck)
                if improved or (val_loader is None and last):
                    save_checkpoint(run_dir / "best.pt", ck)
                plot_log(log_csv, run_dir / "loss.png")
                if pbar is not None and val_metrics:
                    pbar.write(f"epoch {epoch + 1}: " + ", ".join(f"{k} {v:.3f}" for k, v in val_metrics.items()))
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
