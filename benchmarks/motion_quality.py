"""Motion-quality benchmark of the fitter (not a test): is the motion one would ship?

    python benchmarks/motion_quality.py --data data/bandai2_processed [--data data/bandai_processed] \
        [--clips 2] [--seeds 1] [--frames 150] [--rigs rich phones drones mono-static mono-moving] \
        [--variants default no_prior] [--config configs/fit/default.yaml] [--json out.json] [--md out.md]

Scenes: per ``--data`` folder ``--clips`` of its held-out clips (the shipped motion prior's test
split, else its validation split: ``benchmarks/fit.py`` ``held_out``), each filmed by every rig
with ``--seeds`` draws of rig and noise (``smartmocap synth``, the real noise model, BODY_25).
Each fit is read in its own world (``smartmocap/eval/motion_quality.py``): jerk and root angular
speed against the truth's, the largest root rotation in one frame where the truth turns < 3 deg,
foot height, foot pitch (heel against toe, against the truth's) and skate in the truth's contact
frames, the tilt of the fitted vertical, the 95th
percentile of the joint error against its median, W-MPJPE, seconds per frame. Per rig and variant
the median and 90th percentile over scenes, and the share of scenes that miss each target
(issue 19's targets, ``TARGETS`` below).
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
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit import DEFAULT_CONFIG, fit_config, held_out, stamp, write_outputs  # noqa: E402  (the sibling benchmark's helpers)

from smartmocap.body.model import load_body_model  # noqa: E402
from smartmocap.eval.motion_quality import motion_report  # noqa: E402
from smartmocap.fitting.fit import fit  # noqa: E402
from smartmocap.io.results import load_result  # noqa: E402
from smartmocap.synth.scene import SynthConfig, make_scene  # noqa: E402

RIGS = ("rich", "phones", "drones", "mono-static", "mono-moving")
MULTI_VIEW = ("rich", "phones", "drones")
KEYS = ("jerk_ratio", "root_speed_ratio", "root_pop_deg", "contact_height_cm_median", "contact_height_cm_p90",
        "foot_pitch_err_cm", "skate_ratio", "tilt_deg", "joint_err_p95_ratio", "w_mpjpe_cm", "s_per_frame")


def targets(rig: str) -> dict[str, float]:
    """Issue 19's upper bounds per scene (the root pop only where the truth is calm: built into the metric)."""
    return {"jerk_ratio": 1.5, "root_speed_ratio": 1.3, "root_pop_deg": 10.0, "contact_height_cm_median": 2.0,
            "contact_height_cm_p90": 5.0, "skate_ratio": 1.5, "tilt_deg": 1.0 if rig in MULTI_VIEW else 2.0,
            "joint_err_p95_ratio": 2.0}


def summarize(rows: list[dict], rig: str) -> dict:
    out = {"scenes": len(rows)}
    tg = targets(rig)
    for k in KEYS:
        v = np.array([r[k] for r in rows if k in r], float)
        v = v[np.isfinite(v)]
        if not v.size:
            continue
        out[k] = {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}
        if k in tg:
            out[k]["miss"] = float((v > tg[k]).mean())
    return out


def md_table(res: dict) -> str:
    cols = ("jerk_ratio", "root_speed_ratio", "root_pop_deg", "contact_height_cm_median", "contact_height_cm_p90",
            "foot_pitch_err_cm", "skate_ratio", "tilt_deg", "joint_err_p95_ratio", "w_mpjpe_cm", "s_per_frame")
    heads = ("jerk x", "root speed x", "root pop deg", "contact height cm", "contact height p90 cm", "foot pitch err cm", "skate x",
             "tilt deg", "p95/median", "W-MPJPE cm", "s/frame")
    lines = ["| rig | variant | scenes | " + " | ".join(heads) + " |", "|" + "---|" * (3 + len(cols))]
    for rig, variants in res["summary"].items():
        for var, m in variants.items():
            cells = []
            for k in cols:
                if k not in m:
                    cells.append("-")
                    continue
                c = f"{m[k]['median']:.2f} / {m[k]['p90']:.2f}"
                if "miss" in m[k]:
                    c += f" ({m[k]['miss'] * 100:.0f} %)"
                cells.append(c)
            lines.append(f"| {rig} | {var} | {m['scenes']} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Cells: median / 90th percentile over scenes (share of scenes missing the target).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, action="append")
    ap.add_argument("--clips", type=int, default=2, help="held-out clips per folder")
    ap.add_argument("--seeds", type=int, default=1, help="draws of rig and noise per clip and rig")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--rigs", nargs="+", default=list(RIGS), choices=RIGS)
    ap.add_argument("--variants", nargs="+", default=["default"], choices=["default", "no_prior"])
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the fit config")
    ap.add_argument("--seed", type=int, default=0, help="seed of the clip sample")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--rescore", action="store_true",
                    help="reuse the scenes and fits already in --workdir (time from their summary.json)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (1: two runs side by side on 2 cores)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    t_all = time.time()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_motion_"))
    body_model = load_body_model("standin")
    clips = []
    for folder in args.data:
        split, picked = held_out(folder, args.clips, args.seed)
        clips += [(f"{folder.name}:{split}", c) for c in picked]
    rows: list[dict] = []
    bar = tqdm(total=len(clips) * len(args.rigs) * args.seeds * len(args.variants), desc="fits", unit="fit")
    for i, (set_name, clip) in enumerate(clips):
        for j, rig in enumerate(args.rigs):
            for s in range(args.seeds):
                scene = work / f"{i}_{rig}_{s}"
                if not (args.rescore and (scene / "gt.npz").exists()):
                    make_scene(SynthConfig(out=str(scene), rig=rig, motion=str(clip), frames=args.frames,
                                           seed=10_000 * s + 100 * i + j, overwrite=True, noise_model="real"))
                gt = dict(np.load(scene / "gt.npz"))
                for var in args.variants:
                    out = work / f"{scene.name}_fit_{var}"
                    if args.rescore and (out / "result.npz").exists():
                        secs = float(json.loads((out / "summary.json").read_text())["total_s"])
                    else:
                        t0 = time.time()
                        fit(fit_config(var, scene, out, args.config))
                        secs = time.time() - t0
                    m = motion_report(load_result(out / "result.npz"), gt, body_model)
                    m["s_per_frame"] = secs / len(gt["frame_ids"])
                    rows.append({"set": set_name, "clip": clip.stem, "rig": rig, "seed": s, "variant": var, **m})
                    bar.update(1)
    bar.close()
    summary = {rig: {var: summarize([r for r in rows if r["rig"] == rig and r["variant"] == var], rig)
                     for var in args.variants} for rig in args.rigs}
    res = {"config": {"data": [str(d) for d in args.data], "clips": args.clips, "seeds": args.seeds,
                      "frames": args.frames, "rigs": args.rigs, "variants": args.variants, "config": str(args.config),
                      "clip_names": sorted({f"{r['set']}/{r['clip']}" for r in rows})},
           **stamp(), "summary": summary, "scenes": rows, "runtime_s": time.time() - t_all}
    return write_outputs(res, md_table(res), args.json, args.md)


if __name__ == "__main__":
    sys.exit(main())
