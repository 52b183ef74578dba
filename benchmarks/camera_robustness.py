"""Camera robustness benchmark of the fitter (not a test): can a user trust the cameras?

    python benchmarks/camera_robustness.py --data data/bandai2_processed [--clips 4] [--seeds 2] \
        [--include CLIP_STEM] [--frames 150] [--rigs rich phones drones mono-static mono-moving] [--swaps 0.01] \
        [--config configs/fit/default.yaml] [--workdir W] [--rescore] [--json out.json] [--md out.md]

Scenes: per ``--data`` folder ``--clips`` of its held-out clips (``benchmarks/fit.py``
``held_out``: the shipped motion prior's test split, else its validation split; a seeded
sample, plus any ``--include`` clips: an in-place motion, say), each filmed by every rig with
``--seeds`` draws of the rig and the detections (``smartmocap synth``: the real noise model,
BODY_25, plus left/right swaps in runs of 3-15 frames starting with probability ``--swaps`` per
camera and frame). Every draw is one fit of the default schedule.

Per fit (``smartmocap/eval/world.py``, one similarity over all frames' joints): the static
cameras' mean centre error (MCPE, cm) and orientation error (MCOE, rad), the moving cameras'
(cm, rad), W-MPJPE (cm). A fit FAILS when its cameras are wrong: MCPE > 30 cm or MCOE > 0.1 rad
(on a rig without a static camera, the moving cameras' mean errors against the same bounds).
Per rig: median and 90th percentile over the fits and the failure rate; overall, the failure
rate over every fit. The scenes' own per-clip draws are in the JSON (``fits``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit import DEFAULT_CONFIG, RIGS, fit_config, held_out, stamp, summarize_fit, write_outputs  # noqa: E402

from smartmocap.fitting.fit import fit  # noqa: E402
from smartmocap.io.results import load_result  # noqa: E402
from smartmocap.synth.scene import SynthConfig, make_scene  # noqa: E402

FAIL_CM, FAIL_RAD = 30.0, 0.1
"""A fit fails when its cameras are further than this (static ones where the rig has them)."""
KEYS = ("mcpe_cm", "mcoe_rad", "moving_cam_cm", "moving_cam_rad", "w_mpjpe_cm")


def failed(row: dict) -> bool:
    """MCPE > 30 cm or MCOE > 0.1 rad (the moving cameras' errors where no camera is static)."""
    cm, rad = row["mcpe_cm"], row["mcoe_rad"]
    if not np.isfinite(cm):
        cm, rad = row["moving_cam_cm"], row["moving_cam_rad"]
    return bool(cm > FAIL_CM or rad > FAIL_RAD)


def summarize(rows: list[dict]) -> dict:
    out: dict = {"fits": len(rows), "failure_rate": float(np.mean([failed(r) for r in rows])) if rows else float("nan")}
    for k in KEYS:
        v = np.array([r[k] for r in rows], float)
        v = v[np.isfinite(v)]
        if v.size:
            out[k] = {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}
    return out


def md_table(res: dict) -> str:
    heads = ("MCPE cm", "MCOE rad", "moving cam cm", "moving cam rad", "W-MPJPE cm")
    lines = ["| rig | fits | failures | " + " | ".join(heads) + " |", "|" + "---|" * (3 + len(heads))]
    digits = {"mcoe_rad": 3, "moving_cam_rad": 3}
    for rig, m in res["summary"].items():
        cells = []
        for k in KEYS:
            d = digits.get(k, 1)
            cells.append(f"{m[k]['median']:.{d}f} / {m[k]['p90']:.{d}f}" if k in m else "-")
        lines.append(f"| {rig} | {m['fits']} | {m['failure_rate'] * 100:.0f} % | " + " | ".join(cells) + " |")
    a = res["overall"]
    lines.append(f"| all | {a['fits']} | {a['failure_rate'] * 100:.0f} % | " + " | ".join("" for _ in KEYS) + " |")
    lines.append("")
    lines.append(f"Cells: median / 90th percentile over the fits. A failure: MCPE > {FAIL_CM:.0f} cm or MCOE > "
                 f"{FAIL_RAD} rad (moving cameras where no camera is static).")
    return "\n".join(lines)


ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0],
                             formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
ap.add_argument("--data", required=True, type=Path, action="append", help="an imported clip folder (repeatable)")
ap.add_argument("--clips", type=int, default=4, help="held-out clips per folder")
ap.add_argument("--include", action="append", default=[],
                help="a held-out clip (file stem) to add to the sample, e.g. an in-place motion (repeatable)")
ap.add_argument("--seeds", type=int, default=2, help="draws of rig and detections per clip and rig")
ap.add_argument("--frames", type=int, default=150)
ap.add_argument("--rigs", nargs="+", default=list(RIGS), choices=RIGS)
ap.add_argument("--swaps", type=float, default=0.01, help="left/right swap runs started per camera and frame")
ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the fit config")
ap.add_argument("--seed", type=int, default=0, help="seed of the clip sample")
ap.add_argument("--workdir", type=Path, default=None)
ap.add_argument("--rescore", action="store_true", help="score the fits already in --workdir instead of fitting")
ap.add_argument("--json", type=Path, default=None)
ap.add_argument("--md", type=Path, default=None)
ap.add_argument("--threads", type=int, default=2, help="torch threads (1 to run two benchmarks side by side on 2 cores)")


def main(argv: list[str] | None = None) -> int:
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    t_all = time.time()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_cameras_"))
    clips = []
    for folder in args.data:
        split, picked = held_out(folder, args.clips, args.seed)
        _, every = held_out(folder, 10**9, args.seed)
        picked += [c for c in every if c.stem in args.include and c not in picked]
        clips += [(f"{folder.name}:{split}", c) for c in picked]
    rows: list[dict] = []
    bar = tqdm(total=len(clips) * len(args.rigs) * args.seeds, desc="fits", unit="fit")
    for i, (set_name, clip) in enumerate(clips):
        for j, rig in enumerate(args.rigs):
            for s in range(args.seeds):
                scene = work / f"{i}_{rig}_{s}"
                out = work / f"{scene.name}_fit"
                if not (args.rescore and (scene / "gt.npz").exists()):
                    make_scene(SynthConfig(out=str(scene), rig=rig, motion=str(clip), frames=args.frames,
                                           seed=10_000 * s + 100 * i + j, overwrite=True, noise_model="real",
                                           swaps=args.swaps))
                t0 = time.time()
                if not (args.rescore and (out / "result.npz").exists()):
                    fit(fit_config("default", scene, out, args.config))
                secs = time.time() - t0
                gt = dict(np.load(scene / "gt.npz"))
                row = {"set": set_name, "clip": clip.stem, "rig": rig, "seed": s, "seconds": secs,
                       **summarize_fit(load_result(out / "result.npz"), gt)}
                row["failed"] = failed(row)
                rows.append(row)
                bar.update(1)
    bar.close()
    res = {"config": {"data": [str(d) for d in args.data], "clips": args.clips, "seeds": args.seeds,
                      "frames": args.frames, "rigs": args.rigs, "swaps": args.swaps, "config": str(args.config),
                      "clip_names": sorted({f"{r['set']}/{r['clip']}" for r in rows})},
           **stamp(), "summary": {rig: summarize([r for r in rows if r["rig"] == rig]) for rig in args.rigs},
           "overall": summarize(rows), "fits": rows, "runtime_s": time.time() - t_all}
    return write_outputs(res, md_table(res), args.json, args.md)


if __name__ == "__main__":
    sys.exit(main())
