"""Retarget BVH motion capture onto the body model and write AMASS-layout clips.

Every BVH (a file, or all *.bvh under a folder) is fitted with the body model: shape from the
bone lengths, then per-frame joint rotations and root translation from the BVH joint positions
(joint mapping from a preset or a YAML file, see smartmocap/data/presets/). Writes per clip
<out>/<name>.npz (poses (N,72), trans, betas, gender, mocap_framerate, retarget_residual_cm,
body_model), plus import_report.csv (per-clip residuals) and config.yaml (resolved settings).

In folder mode a bad or too-short clip is skipped with a warning; for a single file it is an error.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import asdict
from pathlib import Path

HELP = "retarget BVH files onto the body model (AMASS-layout .npz clips)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, help="a .bvh file or a folder searched for *.bvh")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", default=None, help="joint mapping preset: bandai | cmu (default bandai)")
    g.add_argument("--mapping", type=Path, default=None, help="joint mapping YAML (see the presets)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--body-model", default="standin", help="'standin' (default) or a SMPL/SMPL+H model path")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    p.add_argument("--min-frames", type=int, default=25,
                   help="clips shorter than this (after resampling) are skipped (default 25, one window)")
    p.add_argument("--pose-iters", type=int, default=None, help="pose-fit iterations (default 250)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")


def _find(input_path: Path) -> tuple[list[Path], bool]:
    from smartmocap.errors import InputError

    if input_path.is_file():
        return [input_path], False
    if input_path.is_dir():
        files = sorted(input_path.rglob("*.bvh")) + sorted(input_path.rglob("*.BVH"))
        if not files:
            raise InputError(input_path, "no .bvh files in this folder")
        return sorted(set(files)), True
    raise InputError(input_path, "no such file or folder")


def _write_report(path: Path, rows: list[dict]) -> None:
    cols = ["clip", "status", "frames", "residual_cm_mean", "residual_cm_max", "direction_deg_mean"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    import yaml
    from tqdm import tqdm

    from smartmocap.body.model import load_body_model
    from smartmocap.data.amass import write_clip
    from smartmocap.data.bvh import read_bvh
    from smartmocap.data.retarget import RetargetConfig, load_mapping, mapping_to_dict, retarget
    from smartmocap.errors import InputError

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.fps <= 0:
        raise InputError(None, f"--fps must be positive (got {args.fps})")
    mapping = load_mapping(args.mapping if args.mapping is not None else (args.preset or "bandai"))
    files, batch = _find(args.input)
    body_model = load_body_model(args.body_model)
    cfg = RetargetConfig(fps=args.fps)
    if args.pose_iters is not None:
        cfg.pose_iters = args.pose_iters

    out: Path = args.out
    targets = {f: out / (f.stem + ".npz") for f in files}
    stems = [f.stem for f in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputError(args.input, f"several BVH files share the name(s) {', '.join(dup[:5])}")
    existing = [p for p in list(targets.values()) + [out / "import_report.csv", out / "config.yaml"] if p.exists()]
    if existing and not args.overwrite:
        raise InputError(out, f"{len(existing)} output file(s) exist (e.g. {existing[0].name}); "
                              "pass --overwrite to replace them")

    # Validate every file before any fitting.
    clips, skipped = [], []
    for f in files:
        try:
            bvh = read_bvh(f)
            mapping.check(bvh, f)
            n_out = int(np.floor((bvh.num_frames - 1) * cfg.fps / bvh.fps + 1e-6)) + 1
            if n_out < args.min_frames:
                raise InputError(f, f"clip has {n_out} frames at {cfg.fps:g} fps, fewer than "
                                    f"--min-frames {args.min_frames}")
        except InputError as e:
            if not batch:
                raise
            print(f"warning: skipping {e}", file=sys.stderr)
            skipped.append((f, e.problem))
            continue
        clips.append((f, bvh))
    if not clips:
        raise InputError(args.input, "no usable BVH clip (all were skipped)")

    out.mkdir(parents=True, exist_ok=True)
    resolved = {
        "command": "import-bvh", "input": str(args.input), "out": str(out),
        "body_model": args.body_model, "min_frames": args.min_frames,
        "mapping": mapping_to_dict(mapping), "mapping_source": mapping.source,
        "retarget": asdict(cfg),
    }
    (out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))

    rows = [{"clip": f.name, "status": f"skipped: {why}", "frames": "", "residual_cm_mean": "",
             "residual_cm_max": "", "direction_deg_mean": ""} for f, why in skipped]
    all_res = []
    bar = tqdm(clips, desc="import-bvh", unit="clip", file=sys.stderr)
    for f, bvh in bar:
        try:
            res = retarget(bvh, mapping, body_model, cfg, f)
        except InputError as e:
            if not batch:
                raise
            print(f"warning: skipping {e}", file=sys.stderr)
            rows.append({"clip": f.name, "status": f"failed: {e.problem}", "frames": "",
                         "residual_cm_mean": "", "residual_cm_max": "", "direction_deg_mean": ""})
            continue
        write_clip(targets[f], res.clip)
        r = res.residual_cm
        all_res.append(r)
        rows.append({"clip": f.name, "status": "ok", "frames": len(r), "residual_cm_mean": f"{r.mean():.3f}",
                     "residual_cm_max": f"{r.max():.3f}", "direction_deg_mean": f"{res.direction_deg.mean():.3f}"})
        tqdm.write(f"{f.name}: {len(r)} frames, residual {r.mean():.2f} cm (max {r.max():.2f}), "
                   f"bone directions {res.direction_deg.mean():.2f} deg", file=sys.stderr)
        _write_report(out / "import_report.csv", rows)
    _write_report(out / "import_report.csv", rows)
    if all_res:
        cat = np.concatenate(all_res)
        print(f"imported {len(all_res)} clip(s), skipped {len(files) - len(all_res)}; "
              f"mean residual {cat.mean():.2f} cm over {len(cat)} frames -> {out}")
    return 0 if all_res else 2
