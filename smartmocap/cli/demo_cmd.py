"""The whole method end to end on a synthetic scene, with a report (no licensed asset, no network).

  smartmocap demo                                  # into demo_output/ (about a minute on a laptop CPU)
  smartmocap demo --out D --frames 120 --rig rich --seed 3 --overwrite
  smartmocap demo --images                         # draw over the scene's rendered images
  smartmocap demo --set fit_iters_scale=0.2        # a quicker, rougher fit

Steps (one progress bar each): 1 synthesize a multi-camera scene with ground truth (default: the
phones rig, 2 static + 2 handheld moving cameras, 150 frames of the built-in walk, detector-like
noise) into OUT/scene; 2 fit it with the default schedule, the shipped priors and the stand-in
body into OUT/fit (as `smartmocap fit`); 3 evaluate against the truth (as `smartmocap evaluate`:
MCPE, MCOE, MPE, MOE, RA-MPJPE, MPVPE, W-MPJPE, PA-MPJPE, jitter, foot skating) into
OUT/metrics.md and OUT/metrics.json; 4 draw per camera a few frames with the fitted mesh and the
detected and reprojected keypoints, and a plot of the trajectories, into OUT/pictures. Then
OUT/report.md and OUT/report.html (images embedded) hold the metric table, the timings, the
command and the machine; OUT/demo_config.yaml the resolved settings (--config reads it back).

An existing, non-empty OUT is refused unless --overwrite, which replaces only the demo's own files
there (demo_config.yaml, scene/, fit/, pictures/, metrics.*, report.*).
"""

from __future__ import annotations

import argparse

HELP = "synthesize a scene, fit it, evaluate it against the truth and write a report (start here)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config
    from smartmocap.demo import DemoConfig
    from smartmocap.synth.rigs import RIGS

    config.add_arguments(p, DemoConfig, config_help="YAML config (DemoConfig keys; e.g. a demo's demo_config.yaml)")
    field = config.add_field_argument
    field(p, DemoConfig, "out", "--out", metavar="DIR", help="output folder")
    field(p, DemoConfig, "frames", "--frames", metavar="N", help="frames of the built-in walk (30 fps)")
    field(p, DemoConfig, "rig", "--rig", help=f"camera rig: {', '.join(RIGS)}")
    field(p, DemoConfig, "seed", "--seed", metavar="S", help="seed of the scene and the fit")
    field(p, DemoConfig, "images", "--images", const=True, help="render the scene's images and draw over them")
    field(p, DemoConfig, "overwrite", "--overwrite", const=True, help="replace the demo's files in an existing --out")
    field(p, DemoConfig, "progress", "--no-progress", const=False, help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from smartmocap import config
    from smartmocap.demo import run_demo

    cfg = config.resolve(args)
    out = run_demo(cfg)
    print(f"wrote {out / 'report.md'} and {out / 'report.html'}")
    print((out / "metrics.md").read_text().rstrip())
    return 0
