"""Linear baseline for the motion prior (not a test): PCA of the canonical motion windows.

    python benchmarks/pca_baseline.py --data data/bandai_processed [--stride 2]

Fits PCA on the z-normalized 25-frame windows of the training clips (the same 80/20 split by
file as the priors, ``split_seed`` 0) and reports the MPJPE (cm) of reconstructing training and
held-out windows from k components. It tells how much of the motion VAE's held-out error is the
representation (a linear code of the same size) and how much is the network generalizing from
few clips.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from smartmocap.body.model import load_body_model
from smartmocap.data.windows import MotionWindowDataset, split_clips


def windows(ds: MotionWindowDataset, stride: int) -> torch.Tensor:
    """Every window of every clip, flattened: ``(W, 25 * 198)`` float64."""
    x = torch.cat([ds.all_windows(c, stride) for c in range(len(ds.paths))])  # (W, 25, 198)
    return x.reshape(x.shape[0], -1).double()


def mpjpe_cm(x_rec: torch.Tensor, x: torch.Tensor) -> float:
    """Mean joint position error of flattened windows ``(W, 25 * 198)``."""
    p = x_rec.reshape(-1, 25, 22, 9)[..., 6:]
    q = x.reshape(-1, 25, 22, 9)[..., 6:]
    return float((p - q).norm(dim=-1).mean()) * 100.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="folder of processed clips")
    ap.add_argument("--stride", type=int, default=2, help="window start stride")
    ap.add_argument("--components", type=int, nargs="+", default=[16, 64, 128, 256, 512])
    args = ap.parse_args()
    torch.set_num_threads(2)
    body = load_body_model("standin")
    train_paths, val_paths = split_clips(sorted(args.data.rglob("*.npz")), 0.2, 0)
    x_tr = windows(MotionWindowDataset(train_paths, body), args.stride)
    x_va = windows(MotionWindowDataset(val_paths, body), args.stride)
    mean, std = x_tr.mean(0), x_tr.std(0).clamp_min(1e-4)
    z_tr, z_va = (x_tr - mean) / std, (x_va - mean) / std
    _, _, Vh = torch.linalg.svd(z_tr, full_matrices=False)
    print(f"{len(train_paths)} training clips ({x_tr.shape[0]} windows), "
          f"{len(val_paths)} held-out clips ({x_va.shape[0]} windows)")
    print("| components | training MPJPE cm | held-out MPJPE cm |")
    print("|---|---|---|")
    for k in args.components:
        V = Vh[:k]  # (k, 4950)
        rec = [((z @ V.T) @ V) * std + mean for z in (z_tr, z_va)]
        print(f"| {k} | {mpjpe_cm(rec[0], x_tr):.2f} | {mpjpe_cm(rec[1], x_va):.2f} |")


if __name__ == "__main__":
    main()
