"""Benchmark of the learned priors (not a test): reconstruction and physical plausibility.

    python benchmarks/priors.py --data data/bandai_processed [--motion PATH] [--pose PATH] [--json out.json]

Defaults to the shipped weights (``smartmocap/assets/``). The held-out clips are the
validation split the priors were trained with (``val_fraction``/``split_seed`` stored in each
checkpoint's config). Reports:

- motion VAE, decode(mu) of every 25-frame window (``--stride``) of the held-out clips (and of
  the training clips, for the generalization gap): MPJPE (cm, 22 joints, canonical frame),
  global joint orientation error (degrees), root position error and root-relative MPJPE (cm);
- pose VAE, decode(mu) of every held-out frame: mean geodesic error (degrees, 21 joints);
- plausibility of the decoded zero latent and of ``--samples`` random latents, next to the same
  numbers for the real held-out windows: ground penetration (share of frames whose lowest foot
  joint is below the floor level seen in the data, and mean depth in cm), foot skating (mean
  horizontal speed, cm/s, of foot joints while in contact, i.e. within 3 cm of their typical
  ground height) and root travel.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch

from smartmocap.body.model import load_body_model
from smartmocap.body.skeleton import FOOT_JOINTS, JOINT_INDEX
from smartmocap.data.windows import MotionWindowDataset, split_clips
from smartmocap.geometry.motion import features_to_positions, unflatten_features
from smartmocap.priors import DEFAULT_MOTION_PRIOR, DEFAULT_POSE_PRIOR, MotionVAE, PoseVAE
from smartmocap.priors.losses import motion_errors, pose_errors_deg
from smartmocap.priors.train import PoseFrameDataset, find_clips

FPS = 30.0
TOES = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])


def windows_of(ds: MotionWindowDataset, stride: int) -> torch.Tensor:
    """Every window of every clip of ``ds``: ``(W, 25, 22, 9)``."""
    return torch.cat([unflatten_features(ds.all_windows(c, stride)) for c in range(len(ds.paths))])


@torch.no_grad()
def reconstruct(model: MotionVAE, x: torch.Tensor, batch: int = 512) -> dict[str, float]:
    """Errors of decode(mu(x)), ``x (W, 25, 22, 9)``: MPJPE (cm, canonical frame), orientation
    (deg), root position (cm) and root-relative MPJPE (cm)."""
    sums = torch.zeros(4, dtype=torch.float64)
    for i in range(0, x.shape[0], batch):
        xb = x[i:i + batch]
        xr = model.decode(model.mu(xb))
        p, a = motion_errors(xr, xb)
        pr, pt = features_to_positions(xr), features_to_positions(xb)
        root = (pr[..., 0, :] - pt[..., 0, :]).norm(dim=-1) * 100.0
        rel = ((pr - pr[..., :1, :]) - (pt - pt[..., :1, :])).norm(dim=-1) * 100.0
        sums += torch.stack([p.mean((-1, -2)).sum(), a.mean((-1, -2)).sum(), root.mean(-1).sum(),
                             rel.mean((-1, -2)).sum()]).double()
    v = (sums / x.shape[0]).tolist()
    return {"mpjpe_cm": v[0], "rot_deg": v[1], "root_cm": v[2], "rootrel_mpjpe_cm": v[3]}


def foot_levels(x_real: torch.Tensor) -> torch.Tensor:
    """Typical ground height of each foot joint (its 5th height percentile in real data). ``(4,)``."""
    z = features_to_positions(x_real)[..., list(FOOT_JOINTS), 2].reshape(-1, len(FOOT_JOINTS))
    return torch.quantile(z, 0.05, dim=0)


def plausibility(x: torch.Tensor, levels: torch.Tensor, contact_cm: float = 3.0) -> dict[str, float]:
    """Penetration, skating and travel of motions ``x (W, 25, 22, 9)`` (see the module doc)."""
    p = features_to_positions(x)
    feet = p[..., list(FOOT_JOINTS), :]  # (W, T, 4, 3)
    depth = (levels - feet[..., 2]).clamp_min(0)  # below each joint's ground level
    pen_frame = depth.amax(-1)  # (W, T)
    below = pen_frame > 0.01  # more than 1 cm below
    contact = feet[..., 2] < levels + contact_cm / 100.0  # (W, T, 4)
    v_xy = (feet[:, 1:, :, :2] - feet[:, :-1, :, :2]).norm(dim=-1) * FPS  # (W, T-1, 4) m/s
    c = contact[:, 1:] & contact[:, :-1]
    skate = float((v_xy * c).sum() / c.sum().clamp_min(1)) * 100.0
    root = p[..., 0, :]
    travel = float((root[:, -1, :2] - root[:, 0, :2]).norm(dim=-1).mean()) * 100.0
    return {
        "penetration_frames_pct": float(below.float().mean()) * 100.0,
        "penetration_depth_cm": float(pen_frame[below].mean()) * 100.0 if bool(below.any()) else 0.0,
        "foot_contact_pct": float(contact.float().mean()) * 100.0,
        "foot_skate_cm_s": skate,
        "root_travel_cm": travel,
        "root_height_cm": float(root[..., 2].mean()) * 100.0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="folder of processed .npz clips")
    ap.add_argument("--motion", type=Path, default=DEFAULT_MOTION_PRIOR, help="motion prior checkpoint")
    ap.add_argument("--pose", type=Path, default=DEFAULT_POSE_PRIOR, help="pose prior checkpoint")
    ap.add_argument("--stride", type=int, default=5, help="window start stride on the held-out clips")
    ap.add_argument("--samples", type=int, default=256, help="random latents to decode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    paths = find_clips(args.data)
    body_model = load_body_model("standin")
    out: dict[str, object] = {"data": str(args.data)}

    motion = MotionVAE.load(args.motion)
    tc = motion.train_config or {}
    train_p, val_p = split_clips(paths, float(tc.get("val_fraction", 0.2)), int(tc.get("split_seed", 0)))
    val_ds = MotionWindowDataset(val_p, body_model, window=motion.cfg.frames)
    train_ds = MotionWindowDataset(train_p, body_model, window=motion.cfg.frames)
    x_val, x_train = windows_of(val_ds, args.stride), windows_of(train_ds, args.stride * 2)
    rv, rt = reconstruct(motion, x_val), reconstruct(motion, x_train)
    out["motion"] = {"checkpoint": str(args.motion), "width": motion.cfg.width, "latent": motion.cfg.latent,
                     "val_clips": len(val_ds.paths), "val_windows": int(x_val.shape[0]),
                     **{f"val_{k}": v for k, v in rv.items()}, **{f"train_{k}": v for k, v in rt.items()}}
    levels = foot_levels(x_val)
    with torch.no_grad():
        zero = motion.decode(torch.zeros(1, motion.cfg.latent))
        samples = motion.sample(args.samples, torch.Generator().manual_seed(args.seed))
    out["plausibility"] = {"real held-out windows": plausibility(x_val, levels),
                           "decoded zero latent": plausibility(zero, levels),
                           f"{args.samples} random samples": plausibility(samples, levels)}

    pose = PoseVAE.load(args.pose)
    ptc = pose.train_config or {}
    _, pval_p = split_clips(paths, float(ptc.get("val_fraction", 0.2)), int(ptc.get("split_seed", 0)))
    frames = PoseFrameDataset.from_clips(pval_p).body_pose
    with torch.no_grad():
        err = pose_errors_deg(pose.decode_matrot(pose.mu(frames)), frames)
    out["pose"] = {"checkpoint": str(args.pose), "val_clips": len(pval_p), "val_frames": int(frames.shape[0]),
                   "val_rot_deg": float(err.mean()), "val_rot_deg_p95": float(torch.quantile(err.reshape(-1), 0.95))}

    m = out["motion"]
    print(f"motion VAE (D={m['width']}, L={m['latent']}): held-out {m['val_clips']} clips, {m['val_windows']} windows")
    for split in ("val", "train"):
        print(f"  {'held-out' if split == 'val' else 'training'} clips: MPJPE {m[f'{split}_mpjpe_cm']:.2f} cm, "
              f"orientation {m[f'{split}_rot_deg']:.2f} deg, root {m[f'{split}_root_cm']:.2f} cm, "
              f"root-relative MPJPE {m[f'{split}_rootrel_mpjpe_cm']:.2f} cm")
    p = out["pose"]
    print(f"pose VAE: held-out {p['val_clips']} clips, {p['val_frames']} frames: geodesic error "
          f"{p['val_rot_deg']:.2f} deg mean, {p['val_rot_deg_p95']:.2f} deg 95th percentile")
    cols = ["penetration_frames_pct", "penetration_depth_cm", "foot_contact_pct", "foot_skate_cm_s",
            "root_travel_cm", "root_height_cm"]
    print("| motion | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for name, d in out["plausibility"].items():  # type: ignore[union-attr]
        print(f"| {name} | " + " | ".join(f"{d[c]:.2f}" if math.isfinite(d[c]) else "nan" for c in cols) + " |")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
