"""Body model tools.

  smartmocap body-model generate --out standin_neutral.npz   regenerate the stand-in
                                                             (--config, --set, --help-config)
  smartmocap body-model render --out body.png [--betas B0 B1 ...] [--pose tpose|apose|walk]
  smartmocap body-model info [--model standin|PATH]          vertex/joint counts, rest joints,
                                                             the stand-in's shape components

Each command that writes a file also writes its resolved config as ``<out stem>.yaml`` beside
it, and refuses to overwrite existing outputs without ``--overwrite``. ``generate``'s is a
GenerateConfig, which ``--config`` reads back (the stand-in's facts under ``_standin``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from smartmocap.body.standin import StandinConfig

HELP = "generate, render or describe the body model (stand-in or SMPL)"
POSES = ("tpose", "apose", "walk")


@dataclass(kw_only=True)
class GenerateConfig(StandinConfig):
    """``body-model generate``: where to write the stand-in, plus the generator's
    :class:`~smartmocap.body.standin.StandinConfig` settings."""

    out: str
    """Output ``.npz`` path; the resolved config goes beside it as ``<out stem>.yaml``."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="<action>", required=True)
    from smartmocap import config

    g = sub.add_parser("generate", help="regenerate the stand-in body model (.npz)")
    config.add_arguments(g, GenerateConfig, config_help="YAML config (GenerateConfig keys; e.g. the <out stem>.yaml "
                                                        "of an earlier generate)")
    config.add_field_argument(g, GenerateConfig, "out", "--out", help="output .npz path")
    g.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    for name, h in (("render", "render front and side views to an image"),
                    ("info", "print vertex/joint counts, rest joints and the shape space")):
        q = sub.add_parser(name, help=h)
        q.add_argument("--model", default="standin", help="'standin' or a SMPL/SMPL+H file or folder")
        q.add_argument("--gender", default="neutral", help="neutral | male | female")
        q.add_argument("--betas", type=float, nargs="*", default=[], help="shape coefficients")
        if name == "render":
            q.add_argument("--out", required=True, type=Path, help="output image (.png/.jpg)")
            q.add_argument("--pose", default="tpose", choices=POSES, help="body pose to show")
            q.add_argument("--size", type=int, default=700, help="height of each view in pixels")
            q.add_argument("--keypoints", default=None,
                           help="also draw this keypoint format (e.g. BODY_25) on the views")
            q.add_argument("--overwrite", action="store_true", help="replace existing outputs")


def _check_out(out: Path, overwrite: bool) -> Path:
    from smartmocap.errors import InputError

    cfg = out.with_suffix(".yaml")
    for f in (out, cfg):
        if f.exists() and not overwrite:
            raise InputError(f, "exists; pass --overwrite to replace it")
    return cfg


def _write_config(path: Path, cfg: dict) -> None:
    import yaml

    path.write_text(yaml.safe_dump(cfg, sort_keys=False))


def named_pose(name: str):
    """``(global_orient (3,3), body_pose (21,3,3))`` torch tensors for a named pose (body frame)."""
    import torch

    from smartmocap.body.skeleton import JOINT_INDEX
    from smartmocap.geometry.rotations import axis_angle_to_matrix

    if name not in POSES:
        raise ValueError(f"unknown pose {name!r}; expected one of {', '.join(POSES)}")
    aa = torch.zeros(22, 3, dtype=torch.float64)
    ji = JOINT_INDEX
    if name in ("apose", "walk"):
        down = math.radians(45 if name == "apose" else 70)
        aa[ji["left_shoulder"]] = torch.tensor([0.0, 0.0, -down])
        aa[ji["right_shoulder"]] = torch.tensor([0.0, 0.0, down])
    if name == "walk":
        aa[ji["left_hip"]] = torch.tensor([-0.45, 0.0, 0.0])  # forward
        aa[ji["right_hip"]] = torch.tensor([0.35, 0.0, 0.0])  # back
        aa[ji["right_knee"]] = torch.tensor([0.6, 0.0, 0.0])
        aa[ji["left_knee"]] = torch.tensor([0.1, 0.0, 0.0])
        aa[ji["left_ankle"]] = torch.tensor([0.15, 0.0, 0.0])
        aa[ji["left_shoulder"]] += torch.tensor([0.0, 0.35, 0.0])  # arm swings back
        aa[ji["right_shoulder"]] += torch.tensor([0.0, 0.35, 0.0])  # arm swings forward
        aa[ji["left_elbow"]] = torch.tensor([0.0, -0.3, 0.0])
        aa[ji["right_elbow"]] = torch.tensor([0.0, -0.4, 0.0])
    R = axis_angle_to_matrix(aa).float()
    return R[0], R[1:]


def _look_at(center, target):
    import numpy as np

    c = np.asarray(center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    y = np.array([0.0, -1.0, 0.0])  # body frame is Y-up; image y is down
    y -= (y @ z) * z
    y /= np.linalg.norm(y)
    R = np.stack([np.cross(y, z), y, z])
    return R, -R @ c


def _render(args: argparse.Namespace, model, betas) -> None:
    import cv2
    import numpy as np
    import torch

    from smartmocap.render.painter import draw_keypoints, render_mesh

    go, bp = named_pose(args.pose)
    out = model(betas, go, bp, torch.zeros(3))
    v = out.vertices.numpy()
    f = model.faces.numpy()
    lo, hi = v.min(0), v.max(0)
    mid = 0.5 * (lo + hi)
    size = max(hi[1] - lo[1], 0.5)
    h = int(args.size)
    w = h
    focal = 0.85 * h * 6.0  # camera 6 body-heights away: the body fills ~85% of the image
    K = np.array([[focal, 0, w / 2], [0, focal, h / 2], [0, 0, 1.0]])
    views = []
    fmt_reg = None
    if args.keypoints:
        from smartmocap.body.keypoints import KeypointRegressor

        fmt_reg = KeypointRegressor(model, args.keypoints)
    for eye in (mid + np.array([0, 0, 6.0 * size]), mid + np.array([6.0 * size, 0, 0])):
        R, t = _look_at(eye, mid)
        img = render_mesh(v, f, K, (w, h), R, t)
        if fmt_reg is not None:
            ids = torch.as_tensor(fmt_reg.vertex_ids)
            kp = fmt_reg(out.joints, out.vertices[ids]).numpy()
            pc = kp @ R.T + t
            uv = pc @ K.T
            kp2d = np.concatenate([uv[:, :2] / uv[:, 2:], np.isfinite(uv[:, :1]).astype(float)], 1)
            img = draw_keypoints(img, np.nan_to_num(kp2d), fmt_reg.format, radius=3)
        views.append(img)
    image = np.concatenate(views, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        from smartmocap.errors import InputError

        raise InputError(args.out, "could not write the image (unknown extension?)")


def run(args: argparse.Namespace) -> int:
    from smartmocap.errors import InputError

    if args.action == "generate":
        from tqdm import tqdm

        from smartmocap import config
        from smartmocap.body import standin

        cfg = config.resolve(args)  # GenerateConfig: --config < --out < --set
        cfg.validate()
        out = Path(cfg.out)
        if out.suffix != ".npz":
            raise InputError(out, "the stand-in is written as .npz")
        cfg_path = _check_out(out, args.overwrite)
        with tqdm(total=2, desc="stand-in", leave=False) as bar:
            arrays = standin.generate_standin(step=cfg.step)
            bar.update()
            out.parent.mkdir(parents=True, exist_ok=True)
            standin.write_standin(out, arrays)
            bar.update()
        facts = {"shape_space": "PCA of independent Gaussian factors (linearized, exact)",
                 "factors": [{"name": n, "mean": m, "std": s} for n, m, s in standin.FACTORS],
                 "floor_y": standin.FLOOR_Y}
        config.dump(cfg, cfg_path, extra={"_command": "body-model generate", "_standin": facts})
        print(f"wrote {out} ({len(arrays['v_template'])} vertices, {len(arrays['f'])} faces)")
        return 0

    import torch

    from smartmocap.body.model import load_body_model

    if args.action == "render":
        cfg_path = _check_out(args.out, args.overwrite)
        if args.size < 64:
            raise InputError(None, f"--size must be at least 64 (got {args.size})")
    model = load_body_model(args.model, gender=args.gender)
    if len(args.betas) > model.num_betas:
        raise InputError(None, f"--betas has {len(args.betas)} values; the model has {model.num_betas}")
    betas = torch.tensor(list(args.betas) + [0.0] * (model.num_betas - len(args.betas)))

    if args.action == "render":
        _render(args, model, betas)
        _write_config(cfg_path, {"command": "body-model render", "model": str(args.model),
                                 "gender": args.gender, "betas": list(args.betas), "pose": args.pose,
                                 "size": args.size, "keypoints": args.keypoints, "out": str(args.out)})
        print(f"wrote {args.out}")
        return 0

    from smartmocap.body.skeleton import JOINT_NAMES

    J = model.rest_joints(betas).numpy()
    v = model.v_template.numpy()
    print(f"model: {args.model} ({model.kind}, {args.gender})")
    print(f"vertices: {model.num_vertices}  faces: {len(model.faces)}  joints: {len(J)}  "
          f"betas: {model.num_betas}")
    print(f"template extent (m): x {v[:, 0].min():.3f}..{v[:, 0].max():.3f}  "
          f"y {v[:, 1].min():.3f}..{v[:, 1].max():.3f}  z {v[:, 2].min():.3f}..{v[:, 2].max():.3f}")
    print("rest joints (body frame: Y up, facing +Z, left +X):")
    for name, p in zip(JOINT_NAMES, J):
        print(f"  {name:<15s} {p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}")
    if model.landmarks:
        print("landmarks: " + ", ".join(f"{k}={i}" for k, i in model.landmarks.items()))
    for line in shape_space_lines(args.model):
        print(line)
    return 0


def shape_space_lines(spec: str | Path) -> list[str]:
    """Description of a stand-in file's shape space (empty for files without one, e.g. SMPL)."""
    import zipfile

    import numpy as np

    from smartmocap.body.model import STANDIN_PATH

    path = STANDIN_PATH if str(spec) == "standin" else Path(spec)
    if path.suffix != ".npz" or not path.is_file():
        return []
    try:
        with np.load(path, allow_pickle=False) as z:
            if not {"component_factors", "factor_names", "factor_mean", "factor_std"} <= set(z.files):
                return []
            W, names = z["component_factors"], z["factor_names"].astype(str)
            mean, std = z["factor_mean"], z["factor_std"]
    except (OSError, ValueError, zipfile.BadZipFile):
        return []
    lines = ["shape space: PCA of bodies whose factors are independent Gaussians "
             "(mean, sd): " + ", ".join(f"{n} ({m:g}, {s:g})" for n, m, s in zip(names, mean, std)),
             ("  betas ~ N(0, I) reproduce that distribution; beta_k = +1 moves the factors by "
              "(in their sd, loadings >= 0.2 shown):")]
    for k, row in enumerate(W):
        big = [i for i in np.argsort(-np.abs(row)) if abs(row[i]) >= 0.2]
        lines.append(f"  beta_{k}: " + " ".join(f"{row[i]:+.2f} {names[i]}" for i in big))
    return lines
