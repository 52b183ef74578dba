"""Wall time and accuracy of fit schedules side by side on one scene (not a test).

    python benchmarks/fit_speed.py --frames 300 --configs default authors [--rig phones] [--motion CLIP.npz]

Makes one ``smartmocap synth`` scene (default: the built-in walk, ``phones`` rig, 4 cameras) and
fits it with each config (``default`` = smartmocap/fitting/default.yaml, ``authors`` =
configs/fit/authors.yaml, or a path), one after the other in this process, and prints seconds,
seconds per frame, the process's peak memory so far, W-MPJPE, PA-MPJPE, scale, and mean static /
moving camera errors (``smartmocap/eval/world.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from smartmocap import config
from smartmocap.eval.world import world_errors
from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
from smartmocap.fitting.fit import fit
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene

ROOT = Path(__file__).resolve().parent.parent
NAMED = {"default": DEFAULT_CONFIG_FILE, "authors": ROOT / "configs" / "fit" / "authors.yaml"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rig", default="phones")
    ap.add_argument("--motion", default=None, help="AMASS-layout clip (default: the built-in walk)")
    ap.add_argument("--configs", nargs="+", default=["default", "authors"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_fit_speed_"))
    scene = work / "scene"
    make_scene(SynthConfig(out=str(scene), rig=args.rig, motion=args.motion, frames=args.frames, seed=args.seed,
                           overwrite=True))
    gt = np.load(scene / "gt.npz")
    moving = np.asarray(gt["moving"], dtype=bool)
    T = len(gt["frame_ids"])
    rows = {}
    for name in args.configs:
        path = NAMED.get(name, Path(name))
        cfg = config.load(FitConfig, path, overrides={"sequence": str(scene), "out": str(work / f"fit_{Path(name).stem}"),
                                                      "overwrite": True, "progress": False})
        t0 = time.time()
        fit(cfg)
        secs = time.time() - t0
        e = world_errors(load_result(work / f"fit_{Path(name).stem}" / "result.npz"), gt)
        cp, co = np.asarray(e["camera_position_cm"]), np.asarray(e["camera_orientation_rad"])
        import resource

        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB
        rows[name] = {"seconds": secs, "s_per_frame": secs / T, "peak_rss_mb_so_far": peak_mb, "w_mpjpe_cm": e["w_mpjpe_cm"],
                      "pa_mpjpe_cm": e["pa_mpjpe_cm"], "scale": e["scale"],
                      "static_cam_cm": float(cp[~moving].mean()) if (~moving).any() else None,
                      "static_cam_rad": float(co[~moving].mean()) if (~moving).any() else None,
                      "moving_cam_cm": float(cp[moving].mean()) if moving.any() else None}
        print(name, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in rows[name].items()}, flush=True)
    if len(rows) > 1:
        names = list(rows)
        print(f"speed-up of {names[0]} over {names[1]}: {rows[names[1]]['seconds'] / rows[names[0]]['seconds']:.1f}x")
    if args.json:
        args.json.write_text(json.dumps({"frames": T, "rig": args.rig, "motion": args.motion, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
