"""Training of the motion and pose priors (``smartmocap train-prior``): one flat loop.

Single process on CPU or one GPU (``device``), or DistributedDataParallel when launched by
``torchrun`` (``WORLD_SIZE > 1``): each process takes ``LOCAL_RANK``'s GPU (NCCL) or the CPU
(gloo), a ``DistributedSampler`` shards the data and only rank 0 writes files.

Run directory (``out``): ``config.yaml`` (resolved config), ``log.csv`` (one row per epoch),
``loss.png`` (curves), ``last.pt`` (every epoch), ``best.pt`` (best validation error: MPJPE in
cm for the motion prior, mean geodesic error in degrees for the pose prior), ``weights.pt``
(``best.pt`` exported without optimizer state, ``export_dtype`` weights), ``nonfinite_batch.pt``
(only when a step produced NaN/inf, which stops training with epoch, step and batch).

Determinism: the shuffle order of epoch ``e`` and the reparametrization noise are seeded by
``(seed, e, rank)``, so resuming from an epoch's ``last.pt`` continues exactly as an
uninterrupted run would (with data sets that do not resample windows themselves). A run
stopped by ``max_steps`` mid-epoch saves the model with the epoch counted as unfinished, so a
resume repeats that epoch.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from smartmocap.errors import InputError
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors import augment, losses
from smartmocap.priors.checkpoint import (export_weights, load_checkpoint, make_checkpoint,
                                          save_checkpoint)
from smartmocap.priors.motion_vae import MotionVAE, MotionVAEConfig
from smartmocap.priors.pose_vae import PoseVAE, PoseVAEConfig

RUN_FILES = ("config.yaml", "log.csv", "loss.png", "last.pt", "best.pt", "weights.pt", "nonfinite_batch.pt")


@dataclass
class TrainConfig:
    """Everything a prior training run needs; ``configs/prior/*.yaml`` set these keys."""

    prior: str = "motion"
    """Which prior: ``"motion"`` (motion VAE over 25-frame windows) or ``"pose"`` (VPoser-style)."""
    data: str = ""
    """Folder of processed AMASS-layout clips (``*.npz``, searched recursively)."""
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
    lr_schedule: str = "constant"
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
    export_dtype: str = "float32"
    """Dtype of the weights in the exported ``weights.pt`` (``"float32"`` or ``"float16"``)."""
    progress: bool = True
    """Show a tqdm progress bar (rank 0)."""

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`InputError` on impossible values."""
        def bad(msg: str) -> None:
            raise InputError(source, msg)

        if self.prior not in ("motion", "pose"):
            bad(f"prior must be 'motion' or 'pose', got {self.prior!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            bad(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.export_dtype not in ("float32", "float16"):
            bad(f"export_dtype must be 'float32' or 'float16', got {self.export_dtype!r}")
        if not 0.0 <= self.dropout < 1.0:
            bad(f"dropout must be in [0, 1), got {self.dropout}")
        for name in ("width", "latent", "pose_hidden", "pose_latent", "window", "windows_per_clip",
                     "val_windows_per_clip", "pose_frame_stride", "epochs", "batch_size", "val_every"):
            if getattr(self, name) < 1:
                bad(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.val_fraction < 1.0:
            bad(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            bad(f"lr must be positive, got {self.lr}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            bad(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a YAML config (flat keys of :class:`TrainConfig`), apply ``overrides`` (None values
    are ignored) and validate. Unknown keys and wrong types raise :class:`InputError`."""
    raw: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise InputError(path, "config file not found")
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise InputError(path, f"invalid YAML: {e}") from None
        if not isinstance(raw, dict):
            raise InputError(path, "config must be a mapping of TrainConfig keys")
    raw.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return config_from_dict(raw, path)


def config_from_dict(raw: dict[str, Any], source: str | Path | None = None) -> TrainConfig:
    """Build a validated :class:`TrainConfig` from a dict, casting simple types."""
    raw = {k: v for k, v in raw.items() if not str(k).startswith("_")}  # "_run": metadata of a run
    known = {f.name: f for f in fields(TrainConfig)}
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise InputError(source, f"unknown config key(s) {unknown}; known keys: {sorted(known)}")
    kwargs: dict[str, Any] = {}
    defaults = TrainConfig()
    for k, v in raw.items():
        if k == "speed_range":
            ok = v is None or (isinstance(v, (list, tuple)) and len(v) == 2
                               and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in v)
                               and 0 < v[0] <= v[1])
            if not ok:
                raise InputError(source, f"config key 'speed_range' must be null or [lo, hi] with 0 < lo <= hi, got {v!r}")
            kwargs[k] = None if v is None else [float(a) for a in v]
            continue
        typ = type(getattr(defaults, k))
        ok = (isinstance(v, bool) if typ is bool else
              isinstance(v, int) and not isinstance(v, bool) if typ is int else
              isinstance(v, (int, float)) and not isinstance(v, bool) if typ is float else
              isinstance(v, str))
        if not ok:
            raise InputError(source, f"config key {k!r} must be a {typ.__name__}, got {v!r}")
        kwargs[k] = typ(v)
    cfg = TrainConfig(**kwargs)
    cfg.validate(source)
    return cfg


class NonFiniteLossError(RuntimeError):
    """A training step produced a NaN/inf loss; names the epoch, step, batch and clips."""

    def __init__(self, epoch: int, step: int, batch: int, clips: list[int], detail: str):
        self.epoch, self.step, self.batch, self.clips = epoch, step, batch, clips
        super().__init__(f"non-finite {detail} at epoch {epoch}, step {step}, batch {batch} "
                         f"(clips {clips}); training stopped")


# ---- data -----------------------------------------------------------------------------------

class PoseFrameDataset(Dataset):
    """Individual frames' body poses. Items ``{"body_pose": (21, 3) float32, "clip": int}``."""

    def __init__(self, body_poses: Sequence[np.ndarray | Tensor], stride: int = 1):
        """``body_poses``: per clip ``(N_i, 21, 3)`` or ``(N_i, 63)`` axis-angle."""
        chunks, clip_ids = [], []
        for i, bp in enumerate(body_poses):
            bp = torch.as_tensor(np.asarray(bp, dtype=np.float32)).reshape(-1, 21, 3)[::stride]
            chunks.append(bp)
            clip_ids.append(torch.full((bp.shape[0],), i, dtype=torch.int64))
        self.body_pose = torch.cat(chunks) if chunks else torch.zeros(0, 21, 3)
        self.clip = torch.cat(clip_ids) if clip_ids else torch.zeros(0, dtype=torch.int64)

    @classmethod
    def from_clips(cls, paths: Sequence[str | Path], stride: int = 1) -> "PoseFrameDataset":
        """Body poses (``poses[:, 3:66]``) of AMASS-layout ``.npz`` clips (:func:`read_amass`)."""
        from smartmocap.data.amass import read_amass

        return cls([read_amass(p).poses[:, 3:66] for p in paths], stride)

    def __len__(self) -> int:
        return int(self.body_pose.shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor | int]:
        return {"body_pose": self.body_pose[i], "clip": int(self.clip[i])}


def find_clips(data: str | Path) -> list[Path]:
    """Sorted clip files under ``data`` (:func:`smartmocap.data.amass.find_clips`); raises
    :class:`InputError` when the folder is missing or holds none."""
    from smartmocap.data import amass

    root = Path(data)
    if not str(data):
        raise InputError(None, "no training data given (--data FOLDER of processed .npz clips)")
    if not root.is_dir():
        raise InputError(root, "data folder not found")
    paths = amass.find_clips(root)
    if not paths:
        raise InputError(root, "no .npz clips in the data folder")
    return paths


def build_datasets(cfg: TrainConfig) -> tuple[Dataset, Dataset | None, tuple[Tensor, Tensor] | None, Tensor | None]:
    """Datasets of ``cfg.data`` -> ``(train, val | None, feature stats | None, rest joints (22, 3))``.

    The split is by file (``split_clips``); the motion prior's stats come from the training set.
    """
    paths = find_clips(cfg.data)
    from smartmocap.body.model import load_body_model
    from smartmocap.data.windows import MotionWindowDataset, feature_stats, split_clips

    if cfg.val_fraction > 0:
        train_paths, val_paths = split_clips(paths, val_fraction=cfg.val_fraction, seed=cfg.split_seed)
    else:
        train_paths, val_paths = list(paths), []
    if not train_paths:
        raise InputError(cfg.data, f"no training clips left after holding out {cfg.val_fraction:.0%}")
    body_model = load_body_model(cfg.body_model)
    rest = body_model.rest_joints(torch.zeros(1, 10))[0, :22].float()
    if cfg.prior == "pose":
        train = PoseFrameDataset.from_clips(train_paths, cfg.pose_frame_stride)
        val = PoseFrameDataset.from_clips(val_paths, cfg.pose_frame_stride) if val_paths else None
        return train, val, None, rest
    train = MotionWindowDataset(train_paths, body_model, window=cfg.window, windows_per_clip=cfg.windows_per_clip,
                                generator=torch.Generator().manual_seed(cfg.seed),
                                speed_range=None if cfg.speed_range is None else tuple(cfg.speed_range))
    val = None
    if val_paths:
        val = MotionWindowDataset(val_paths, body_model, window=cfg.window, windows_per_clip=cfg.val_windows_per_clip,
                                  generator=torch.Generator().manual_seed(cfg.seed + 7919))
    mean, std = feature_stats(train)
    return train, val, (torch.as_tensor(mean), torch.as_tensor(std)), rest


def build_model(cfg: TrainConfig) -> nn.Module:
    """An untrained prior of the configured kind and size."""
    if cfg.prior == "motion":
        return MotionVAE(MotionVAEConfig(width=cfg.width, latent=cfg.latent, frames=cfg.window,
                                          dropout=cfg.dropout))
    return PoseVAE(PoseVAEConfig(hidden=cfg.pose_hidden, latent=cfg.pose_latent))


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


def _batch_loss(cfg: TrainConfig, model: nn.Module, batch: dict, device: torch.device, gen: torch.Generator,
                w_kl: float, rest: Tensor | None) -> tuple[Tensor, dict[str, Tensor], Tensor]:
    """Loss of one batch -> ``(loss, terms, input)``."""
    if cfg.prior == "motion":
        x = batch["x"].to(device, torch.float32, non_blocking=True)
        if cfg.mirror:
            x = augment.random_mirror(x, gen, augment.mirror_features)
        xn_rec, xn, mu, logvar = model(x, gen)
        loss, rec, kl = losses.motion_vae_loss(xn_rec, xn, mu, logvar, w_kl, cfg.rec_weight)
        return loss, {"rec": rec, "kl": kl}, x
    bp = batch["body_pose"].to(device, torch.float32, non_blocking=True)
    if cfg.mirror:
        bp = augment.random_mirror(bp, gen, augment.mirror_body_pose)
    R_rec, mu, scale = model(bp, gen)
    w = losses.PoseLossWeights(cfg.pose_w_rot, cfg.pose_w_jpos, cfg.pose_w_kl)
    loss, terms = losses.pose_vae_loss(R_rec, axis_angle_to_matrix(bp), mu, scale, w, rest)
    return loss, terms, bp


TERMS = {"motion": ("rec", "kl"), "pose": ("rot", "jpos", "kl")}
VAL_METRICS = {"motion": ("val_mpjpe_cm", "val_rot_deg", "val_rec"), "pose": ("val_rot_deg", "val_mpjpe_cm")}


@torch.no_grad()
def validate(cfg: TrainConfig, model: nn.Module, loader: DataLoader, device: torch.device,
             rest: Tensor | None) -> dict[str, float]:
    """Reconstruction of the encoder mean on ``loader``, summed over the process group.

    Motion: MPJPE (cm, 22 joints, all frames), global orientation error (deg), normalized MSE.
    Pose: mean geodesic error (deg, 21 joints), MPJPE (cm) of the posed joints.
    """
    was_training = model.training
    model.eval()
    sums = torch.zeros(3, dtype=torch.float64, device=device)  # err_a, err_b, count
    rec_sum = torch.zeros((), dtype=torch.float64, device=device)
    for batch in loader:
        if cfg.prior == "motion":
            x = batch["x"].to(device, torch.float32)
            mu, _ = model.encode_normalized(model.normalize(x))
            xn_rec = model.decode_normalized(mu)
            pos_cm, rot_deg = losses.motion_errors(model.denormalize(xn_rec), x)
            rec_sum += ((xn_rec - model.normalize(x)) ** 2).mean((-1, -2)).sum().double()
            sums += torch.stack([pos_cm.mean((-1, -2)).sum(), rot_deg.mean((-1, -2)).sum(),
                                 torch.tensor(float(x.shape[0]), device=device)]).double()
        else:
            bp = batch["body_pose"].to(device, torch.float32)
            R_rec = model.decode_matrot(model.encode(bp).loc)
            rot_deg = losses.pose_errors_deg(R_rec, bp).mean(-1)
            if rest is not None:
                j_rec = losses.pose_joints(R_rec, rest)
                j_true = losses.pose_joints(axis_angle_to_matrix(bp), rest)
                pos_cm = ((j_rec - j_true).norm(dim=-1) * 100.0).mean(-1)
            else:
                pos_cm = torch.full_like(rot_deg, float("nan"))
            sums += torch.stack([rot_deg.sum(), pos_cm.sum(), torch.tensor(float(bp.shape[0]), device=device)]).double()
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.all_reduce(sums)
        torch.distributed.all_reduce(rec_sum)
    model.train(was_training)
    n = max(float(sums[2]), 1.0)
    if cfg.prior == "motion":
        return {"val_mpjpe_cm": float(sums[0]) / n, "val_rot_deg": float(sums[1]) / n, "val_rec": float(rec_sum) / n}
    return {"val_rot_deg": float(sums[0]) / n, "val_mpjpe_cm": float(sums[1]) / n}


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
                             "pass --overwrite to replace it or --resume to continue it")
        for f in existing:
            (out / f).unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


# ---- the loop --------------------------------------------------------------------------------

def train_prior(cfg: TrainConfig, resume: str | Path | None = None, overwrite: bool = False,
                datasets: tuple[Dataset, Dataset | None] | None = None,
                stats: tuple[Tensor, Tensor] | None = None, rest_joints: Tensor | None = None) -> Path:
    """Train a prior; returns the run directory.

    ``datasets`` (train, val) replace ``cfg.data`` (tests, custom data); then ``stats`` (motion
    feature mean/std, 198 values each; computed with ``windows.feature_stats`` when None) and
    ``rest_joints (22, 3)`` (pose prior joint term; off when None) come with them.
    ``resume``: a ``last.pt`` to continue from (its model, optimizer, stats, epoch and step).
    """
    cfg.validate()
    world = int(os.environ.get("WORLD_SIZE", "1"))
    distributed = world > 1
    rank = int(os.environ.get("RANK", "0")) if distributed else 0
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if distributed else 0
    device = _resolve_device(cfg, local_rank, distributed)
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)

    ckpt = load_checkpoint(resume) if resume is not None else None
    if ckpt is not None and ckpt["kind"] != ("motion_vae" if cfg.prior == "motion" else "pose_vae"):
        raise InputError(resume, f"checkpoint holds a {ckpt['kind']} but the config trains the {cfg.prior} prior")
    run_dir = Path(cfg.out)
    if rank == 0:
        prepare_run_dir(run_dir, overwrite, resume=ckpt is not None)

    # data (all input checks happen here, before any training work)
    if datasets is None:
        train_set, val_set, data_stats, rest_joints = build_datasets(cfg)
        stats = stats if stats is not None else data_stats
    else:
        train_set, val_set = datasets
        if stats is None and cfg.prior == "motion" and ckpt is None:
            from smartmocap.data.windows import feature_stats

            mean, std = feature_stats(train_set)
            stats = (torch.as_tensor(mean), torch.as_tensor(std))
    if len(train_set) < cfg.batch_size * world:
        raise InputError(cfg.data or None, f"{len(train_set)} training items are fewer than one batch "
                         f"({cfg.batch_size} x {world} processes)")

    with torch.random.fork_rng(devices=[]):  # seeded initialization, global RNG untouched
        torch.manual_seed(cfg.seed)
        model = build_model(cfg)
    start_epoch, step, best_val = 0, 0, math.inf
    if ckpt is not None:
        if ckpt["model_config"] != model.model_config():
            raise InputError(resume, f"checkpoint model {ckpt['model_config']} differs from the config's "
                             f"{model.model_config()}")
        model.load_state_dict(ckpt["model_state"])
        start_epoch, step, best_val = int(ckpt["epoch"]), int(ckpt["step"]), float(ckpt["best_val"])
    elif cfg.prior == "motion":
        if stats is None:
            raise ValueError("the motion prior needs feature stats")
        model.set_stats(*stats)
    model.to(device)
    rest = rest_joints.to(device) if rest_joints is not None else None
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
    columns += [f"train_{t}" for t in TERMS[cfg.prior]] + list(VAL_METRICS[cfg.prior]) + ["epoch_time_s"]
    resolved = dataclasses.asdict(cfg)
    if rank == 0:
        meta = {"world_size": world, "resumed_from": str(resume) if resume else None,
                "steps_per_epoch": steps_per_epoch, "torch": str(torch.__version__)}
        (run_dir / "config.yaml").write_text(yaml.safe_dump({**resolved, "_run": meta}, sort_keys=False))

    pbar = None
    if rank == 0 and cfg.progress:
        from tqdm import tqdm

        pbar = tqdm(total=total_steps, initial=min(step, total_steps), desc=f"train {cfg.prior} prior",
                    unit="step", dynamic_ncols=True, mininterval=2.0)
    metrics: dict[str, float] = {}
    try:
        for epoch in range(start_epoch, cfg.epochs):
            sampler.set_epoch(epoch)
            if hasattr(train_set, "set_epoch"):
                train_set.set_epoch(epoch)
            gen = torch.Generator(device=device).manual_seed(cfg.seed * 1_000_003 + epoch * 1009 + rank)
            ddp_model.train()
            t0 = time.time()
            sums = torch.zeros(1 + len(TERMS[cfg.prior]), dtype=torch.float64)
            n_batches, stopped = 0, False
            lr, w_kl = cfg.lr, 0.0
            for i, batch in enumerate(loader):
                lr = learning_rate(cfg, step, total_steps)
                for g in optimizer.param_groups:
                    g["lr"] = lr
                w_kl = losses.kl_weight(epoch + i / steps_per_epoch, cfg.kl_cycle_epochs,
                                        cfg.kl_ramp_epochs, cfg.kl_max) if cfg.prior == "motion" else cfg.pose_w_kl
                loss, terms, inp = _batch_loss(cfg, ddp_model, batch, device, gen, w_kl, rest)
                if not bool(torch.isfinite(loss)):
                    clips = [int(c) for c in torch.as_tensor(batch["clip"]).tolist()] if "clip" in batch else []
                    bad_input = not bool(torch.isfinite(inp).all())
                    if rank == 0:
                        save_checkpoint(run_dir / "nonfinite_batch.pt", {"batch": {k: v for k, v in batch.items()},
                                                                         "epoch": epoch, "step": step, "batch_index": i})
                    detail = f"loss ({loss.item()})" + (" from NaN/inf in the input batch" if bad_input else "")
                    raise NonFiniteLossError(epoch, step, i, clips, detail)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip > 0:
                    nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                step += 1
                n_batches += 1
                sums += torch.tensor([loss.item()] + [terms[t].item() for t in TERMS[cfg.prior]], dtype=torch.float64)
                if pbar is not None:
                    pbar.update(1)
                    if step % 10 == 0:
                        pbar.set_postfix(epoch=epoch, loss=f"{float(loss):.4f}", w_kl=f"{w_kl:.2f}", refresh=False)
                if cfg.max_steps and step >= cfg.max_steps:
                    stopped = i + 1 < steps_per_epoch
                    break
            if distributed:
                t = torch.cat([sums, torch.tensor([float(n_batches)], dtype=torch.float64)]).to(device)
                torch.distributed.all_reduce(t)
                sums, n_batches = t[:-1].cpu() / world, int(t[-1].item()) // world
            means = (sums / max(n_batches, 1)).tolist()
            done_epochs = epoch if stopped else epoch + 1
            last = (done_epochs >= cfg.epochs) or bool(cfg.max_steps and step >= cfg.max_steps)
            val_metrics: dict[str, float] = {}
            if val_loader is not None and (((epoch + 1) % cfg.val_every == 0 and not stopped) or last):
                val_metrics = validate(cfg, model, val_loader, device, rest)
                metrics = val_metrics
            if rank == 0:
                row = {"epoch": epoch + 1, "step": step, "lr": f"{lr:.3g}", "w_kl": f"{w_kl:.4g}",
                       "train_loss": f"{means[0]:.6g}", "epoch_time_s": f"{time.time() - t0:.1f}"}
                row.update({f"train_{t}": f"{m:.6g}" for t, m in zip(TERMS[cfg.prior], means[1:])})
                row.update({k: f"{v:.5g}" for k, v in val_metrics.items()})
                _append_log(log_csv, columns, row)
                key = VAL_METRICS[cfg.prior][0]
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
