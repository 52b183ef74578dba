"""Linear baseline for the motion prior (not a test): PCA of the canonical motion windows.

    python benchmarks/pca_baseline.py --data data/bandai_processed [--data ...] [--stride 2]

Fits PCA (``smartmocap.priors.evaluate.PCACode``) on the z-normalized 25-frame windows of the
training clips and reports the MPJPE (cm) of reconstructing training and held-out windows from
k components. The split is the one the priors train with (``assign_splits``: 80/20 by file,
``--split-seed`` 0, validation drawn from ``--val-pool``, ``--test-clips`` never trained on;
held-out = the test clips when there are any, else the validation clips). It tells how much of
the motion VAE's held-out error is the representation (a linear code of the same size) and how
much is the network generalizing from few clips. ``benchmarks/priors.py`` reports the same code
beside the VAE (discrimination, denoising).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from smartmocap.body.model import load_body_model
from smartmocap.body.motion import features_to_positions, unflatten_features
from smartmocap.data.clips import find_clips
from smartmocap.data.windows import MotionWindowDataset, assign_splits
from smartmocap.priors.evaluate import PCACode, mpjpe_cm


def windows(ds: MotionWindowDataset, stride: int, max_windows: int, generator: torch.Generator) -> torch.Tensor:
    """Every ``stride``-th window of every clip (a seeded subsample of ``max_windows``; 0: all):
    ``(W, 25, 22, 9)``."""
    x = torch.cat([unflatten_features(ds.all_windows(c, stride)) for c in range(len(ds.paths))])
    if max_windows and x.shape[0] > max_windows:
        x = x[torch.randperm(x.shape[0], generator=generator)[:max_windows].sort().values]
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, action="append", help="folder of processed clips (repeatable)")
    ap.add_argument("--stride", type=int, default=2, help="window start stride")
    ap.add_argument("--components", type=int, nargs="+", default=[16, 64, 128, 256, 512])
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--split-seed", type=int, default=0)
    ap.add_argument("--val-pool", action="append", default=None,
                    help="glob of clip stems the validation split is drawn from")
    ap.add_argument("--test-clips", action="append", default=[], help="glob of test clip stems")
    ap.add_argument("--max-windows", type=int, default=0, help="seeded subsample of windows per split (0: all)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    body = load_body_model("standin")
    sp = assign_splits(find_clips(args.data), args.val_fraction, args.split_seed, args.val_pool or ["*"],
                       args.test_clips)
    held = sp["test"] or sp["val"]
    g = torch.Generator().manual_seed(0)
    with tqdm(total=3 + len(args.components), desc="pca baseline", file=sys.stderr) as bar:
        x_tr = windows(MotionWindowDataset(sp["train"], body), args.stride, args.max_windows, g)
        bar.update(1)
        x_va = windows(MotionWindowDataset(held, body), args.stride, args.max_windows, g)
        bar.update(1)
        full = PCACode.fit(x_tr, max(args.components))
        bar.update(1)
        rows = []
        for k in args.components:
            pca = full.truncated(k)
            errs = [float(mpjpe_cm(features_to_positions(pca.reconstruct(x)), features_to_positions(x)).mean())
                    for x in (x_tr, x_va)]
            rows.append((k, *errs))
            bar.update(1)
    print(f"{len(sp['train'])} training clips ({x_tr.shape[0]} windows), "
          f"{len(held)} held-out clips ({x_va.shape[0]} windows, {'test' if sp['test'] else 'validation'} split)")
    print("| components | training MPJPE cm | held-out MPJPE cm |")
    print("|---|---|---|")
    for k, a, b in rows:
        print(f"| {k} | {a:.2f} | {b:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
