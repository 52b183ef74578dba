"""Render a synthetic multi-camera scene with ground truth.

Writes a sequence folder in the input contract (cameras.yaml, keypoints/<cam>/*.json, optional
images/<cam>/*.png) plus gt.npz (the truth, result.npz schema, in the ground frame of the
subject's first frame) and synth_config.yaml (the resolved settings) into --out.

Motion: the built-in procedural walk (a few seconds of walking and turning), or any AMASS-layout
.npz (poses, trans, betas, mocap_framerate) given with --motion, resampled to --fps.

Rigs: static-ring (N static, --cameras), rich (7 static + 1 moving), phones (2 static + 2 handheld
along walls), drones (one hovering with drift, one orbiting from above), mono-static,
mono-moving (a handheld camera following the subject).

Detections: Gaussian pixel noise of std --noise-px / confidence, dropped keypoints (--drop),
outliers 50-200 px off (--outliers), keypoints behind the camera or off the image removed,
optionally a second person (--distractor). The same command gives byte-identical files.

Example:
  smartmocap synth --rig phones --out scenes/phones && smartmocap inspect scenes/phones
"""

from __future__ import annotations

import argparse

HELP = "render a synthetic multi-camera scene (keypoints + ground truth) from a motion"

_RIGS = ("static-ring", "rich", "phones", "drones", "mono-static", "mono-moving")
_FORMATS = ("BODY_25", "BODY_25B", "COCO_17", "COCO_18", "HALPE_26")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder (the sequence root)")
    p.add_argument("--rig", default="phones", help=f"camera rig: {', '.join(_RIGS)} (default: phones)")
    p.add_argument("--motion", default=None, help="AMASS-layout .npz motion (default: the built-in walk)")
    p.add_argument("--format", dest="keypoint_format", default="BODY_25",
                   help=f"keypoint format: {', '.join(_FORMATS)} (default: BODY_25)")
    p.add_argument("--frames", type=int, default=150, help="number of frames (default: 150)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default: 30)")
    p.add_argument("--noise-px", type=float, default=2.0,
                   help="pixel noise std of a confidence-1 keypoint, scaled by 1/confidence (default: 2)")
    p.add_argument("--drop", type=float, default=0.02, help="probability a visible keypoint is dropped (default: 0.02)")
    p.add_argument("--outliers", type=float, default=0.01,
                   help="probability a kept keypoint is an outlier 50-200 px off (default: 0.01)")
    p.add_argument("--distractor", action="store_true", help="add a second person walking elsewhere in the scene")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--images", action="store_true", help="also render simple images of the body per camera")
    p.add_argument("--cameras", dest="num_cameras", type=int, default=4,
                   help="number of cameras of the static-ring rig (default: 4)")
    p.add_argument("--body-model", default="standin", help="body model: standin or a model file/folder (default: standin)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing scene in --out")


def run(args: argparse.Namespace) -> int:
    from smartmocap.synth.scene import SynthConfig, make_scene

    cfg = SynthConfig(
        out=args.out, rig=args.rig, motion=args.motion, keypoint_format=args.keypoint_format,
        frames=args.frames, fps=args.fps, noise_px=args.noise_px, drop=args.drop, outliers=args.outliers,
        distractor=args.distractor, seed=args.seed, images=args.images, num_cameras=args.num_cameras,
        body_model=args.body_model, overwrite=args.overwrite,
    )
    summary = make_scene(cfg, progress=True)
    if cfg.motion is not None and summary.num_frames < cfg.frames:
        print(f"note: the motion has only {summary.num_frames} frames at {cfg.fps:g} fps; using all of them")
    print(f"wrote {summary.out} ({summary.num_frames} frames, rig {cfg.rig})")
    for name, moving, seen, det in zip(summary.camera_names, summary.moving, summary.seen_fraction,
                                       summary.detected_fraction):
        print(f"  {name}: {'moving' if moving else 'static'}, subject in view in {100 * seen:.0f}% of frames, "
              f"{100 * det:.0f}% of keypoints detected")
    print(f"truth: {summary.out / 'gt.npz'}; config: {summary.out / 'synth_config.yaml'}")
    return 0
