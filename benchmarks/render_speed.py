"""Wall time of rendering a 300-frame, 4-camera result: overlays for every camera + the scene video (not a test).

    OMP_NUM_THREADS=1 python benchmarks/render_speed.py [--frames 300] [--cores 2] [--workdir DIR] [--json FILE]

Makes one ``smartmocap synth`` scene (built-in walk, ``phones`` rig: 4 cameras at 1920 x 1080, no
images, so the overlays are drawn over the neutral canvas) and uses its gt.npz as the result (it is
in the result.npz schema; no fit needed). The process is pinned to ``--cores`` CPU cores (where the
OS allows it). Then it times, with the commands' defaults:

1. the rasterizer alone: ``raster.rasterize`` + ``raster.shade`` of the body seen by each camera
   (median over frames, milliseconds per picture);
2. ``smartmocap render overlay``: full-size PNG + MP4 for all 4 cameras (workers = cores);
3. ``smartmocap render scene --gt``: 1280 x 720 orbit, mesh, PNG + MP4;

and prints a table (seconds, pictures per second) and the load average (other jobs on the machine
slow it down). The target of issue 11: (2) + (3) under 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np


def _cpu() -> float:
    """CPU seconds (user + system) of this process and its finished children."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--cores", type=int, default=2, help="pin the process (and its workers) to this many cores")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, allowed[:args.cores])
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from smartmocap.render import raster
    from smartmocap.synth.scene import SynthConfig, make_scene
    from smartmocap.viz.overlay import OverlayConfig, body_vertices, load_context, render_overlays, usable_cores
    from smartmocap.viz.scene3d import SceneConfig, render_scene

    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_render_speed_"))
    scene = work / "scene"
    if not (scene / "gt.npz").is_file():
        make_scene(SynthConfig(out=str(scene), rig="phones", frames=args.frames, overwrite=True), progress=False)
    gt = scene / "gt.npz"
    cores = usable_cores()
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3

    # 1. the rasterizer alone
    ctx = load_context(gt)
    r = ctx.result
    T = len(r["frame_ids"])
    rows = list(range(0, T, max(1, T // 40)))
    verts, faces = body_vertices(r, ctx.body_model, rows)
    per, per_cpu = [], []
    for c in range(len(ctx.names)):
        for i, t in enumerate(rows):
            vc = verts[i].astype(np.float64) @ r["R_w2c"][c, t].T + r["t_w2c"][c, t]
            t0, c0 = time.perf_counter(), time.process_time()
            frag = raster.rasterize(vc, faces, r["K"][c], tuple(ctx.image_sizes[c]))
            raster.shade(frag, vc, faces, (0.95, 0.55, 0.25))
            per.append(time.perf_counter() - t0)
            per_cpu.append(time.process_time() - c0)
    raster_ms = 1e3 * float(np.median(per))
    raster_max = 1e3 * float(np.max(per))
    raster_cpu_ms = 1e3 * float(np.median(per_cpu))

    # 2. overlays, 3. the scene video
    c0, t0 = _cpu(), time.time()
    ov = render_overlays(OverlayConfig(result=str(gt), out=str(work / "overlay"), overwrite=True, progress=False))
    t_overlay, cpu_overlay = time.time() - t0, _cpu() - c0
    c0, t0 = _cpu(), time.time()
    sc = render_scene(SceneConfig(result=str(gt), gt=str(scene), out=str(work / "scene_render"), overwrite=True,
                                  progress=False))
    t_scene, cpu_scene = time.time() - t0, _cpu() - c0
    load1 = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    n_ov = ov["frames"] * len(ov["cameras"])
    res = {
        "frames": T, "cameras": len(ctx.names), "cores": cores, "faces": int(len(faces)),
        "raster_shade_ms_median": round(raster_ms, 1), "raster_shade_ms_max": round(raster_max, 1),
        "raster_shade_cpu_ms_median": round(raster_cpu_ms, 1),
        "overlay_s": round(t_overlay, 1), "overlay_cpu_s": round(cpu_overlay, 1), "overlay_pictures": n_ov,
        "scene_s": round(t_scene, 1), "scene_cpu_s": round(cpu_scene, 1),
        "scene_pictures": sc["frames"], "total_s": round(t_overlay + t_scene, 1),
        "load_average_before": [round(x, 2) for x in load0], "load_average_after": [round(x, 2) for x in load1],
        "cpu": platform.processor() or platform.machine(), "workdir": str(work),
    }
    print(f"| step | wall s | CPU s | pictures | pictures/s |\n|---|---|---|---|---|\n"
          f"| rasterize + shade, one 1080p camera view ({len(faces)} faces, back faces culled) | "
          f"{raster_ms / 1e3:.3f} (median; max {raster_max / 1e3:.3f}) | {raster_cpu_ms / 1e3:.3f} | {len(per)} | "
          f"{1e3 / raster_ms:.0f} |\n"
          f"| render overlay: {len(ctx.names)} cameras x {ov['frames']} frames, 1920 x 1080 PNG + MP4 | "
          f"{t_overlay:.1f} | {cpu_overlay:.1f} | {n_ov} | {n_ov / t_overlay:.1f} |\n"
          f"| render scene --gt: {sc['frames']} frames, 1280 x 720 PNG + MP4 | {t_scene:.1f} | {cpu_scene:.1f} | "
          f"{sc['frames']} | {sc['frames'] / t_scene:.1f} |\n"
          f"| **overlays + scene** | **{t_overlay + t_scene:.1f}** | {cpu_overlay + cpu_scene:.1f} | "
          f"{n_ov + sc['frames']} | |")
    print(f"{cores} cores; load average before {load0[0]:.2f}, after {load1[0]:.2f}; outputs in {work}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
