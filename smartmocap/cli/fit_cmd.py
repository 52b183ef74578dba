"""Fit SMPL motion and every camera's pose to a sequence folder's 2D keypoints.

  smartmocap synth --rig phones --out S && smartmocap fit S --out R
  smartmocap fit SEQ --out DIR --config configs/fit/authors.yaml --cameras cam1,cam8 --frames 0:300
  smartmocap fit SEQ --out DIR --set final.phases.0.iters=500 --device cuda

Stages (docs/ARCHITECTURE.md): 1 initialize from the keypoint regressor (or PARE outputs in
regressor/<camera>/), 2 optimize 25-frame chunks (all batched), 3 stitch neighbouring chunks and
optimize, repeated until one sequence remains, 4 optimize the whole sequence. Writes DIR/result.npz
(docs/FORMATS.md section 3), DIR/config.yaml (the resolved settings), DIR/stages/<k>_<name>.npz
(the result after every stage) and DIR/summary.json (energies, timings, initializer, rollbacks).
--known-cameras takes the cameras from cameras.yaml's extrinsics and keeps them fixed (the
calibrated oracle). The default settings are configs/fit/default.yaml.
"""

from __future__ import annotations

import argparse

HELP = "fit SMPL motion and the cameras' poses to a sequence folder's keypoints"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config
    from smartmocap.fitting.config import FitConfig

    p.add_argument("sequence_arg", metavar="SEQ", nargs="?", help="sequence folder (cameras.yaml + keypoints/)")
    config.add_arguments(p, FitConfig, config_help="YAML config (default: the shipped default.yaml; configs/fit/*.yaml)")
    field = config.add_field_argument
    field(p, FitConfig, "out", "--out", help="output folder")
    p.add_argument("--cameras", dest="cameras_arg", metavar="A,B", help="camera subset by name, comma-separated")
    field(p, FitConfig, "frames", "--frames", help="frame range A:B of the sequence's frame axis", show_default=False)
    field(p, FitConfig, "device", "--device", help="cpu | cuda | cuda:N")
    field(p, FitConfig, "seed", "--seed")
    field(p, FitConfig, "known_cameras", "--known-cameras", const=True, help="cameras from cameras.yaml extrinsics, fixed")
    field(p, FitConfig, "refine_focal", "--refine-focal", const=True, help="refine each camera's focal length")
    field(p, FitConfig, "resume", "--resume", const=True, help="continue from the last completed stage")
    field(p, FitConfig, "overwrite", "--overwrite", const=True, help="replace an existing result")
    field(p, FitConfig, "progress", "--no-progress", const=False, help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from smartmocap import config
    from smartmocap.fitting.config import DEFAULT_CONFIG_FILE
    from smartmocap.fitting.fit import fit

    implied = {"sequence": args.sequence_arg}
    if args.cameras_arg:
        implied["cameras"] = [c.strip() for c in args.cameras_arg.split(",") if c.strip()]
    if args.config is None:
        args.config = DEFAULT_CONFIG_FILE
    cfg = config.resolve(args, implied=implied)
    cfg.validate(args.config)
    out = fit(cfg)
    print(f"wrote {out / 'result.npz'} (stages: {out / 'stages'}, summary: {out / 'summary.json'})")
    return 0
