"""Preprocess AMASS clips (HuMoR-style) into training clips.

Reads every AMASS .npz under <amass_root> (poses (N,156) SMPL+H or (N,72) SMPL, trans, betas,
gender, mocap_framerate), then: resample to 30 fps (slerp), drop the first and last 10 % and
clips under 1 s, put the floor at z = 0 from the resting toe heights, reject clips on raised
terrain, and skip the treadmill and skating subsets (--exclude patterns, matched against the
path relative to the root). Writes <out>/<relative path>.npz (AMASS layout, poses (N,72)), a
report import_report.csv and config.yaml. Corrupt clips are skipped with a warning.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

HELP = "preprocess AMASS .npz clips (30 fps, trimmed, floor at z = 0, filtered)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap.data.amass import DEFAULT_EXCLUDE

    p.add_argument("amass_root", type=Path, help="AMASS folder (searched recursively) or one .npz")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--body-model", default="standin",
                   help="body model for the floor's toe joints: 'standin' (default) or a SMPL+H/SMPL path")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (default 30)")
    p.add_argument("--trim", type=float, default=0.1, help="fraction dropped at each end (default 0.1)")
    p.add_argument("--min-seconds", type=float, default=1.0, help="shortest clip kept after trimming (default 1)")
    p.add_argument("--exclude", nargs="*", default=list(DEFAULT_EXCLUDE),
                   help="glob patterns on the lower-case relative path that skip a clip "
                        f"(default: {' '.join(DEFAULT_EXCLUDE)}); give none to keep everything")
    p.add_argument("--terrain-height", type=float, default=0.1,
                   help="resting toes this far (m) above the floor count as raised terrain (default 0.1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")


def run(args: argparse.Namespace) -> int:
    import yaml
    from tqdm import tqdm

    from smartmocap.body.model import load_body_model
    from smartmocap.data.amass import (AmassConfig, ClipRejected, FloorConfig, excluded, find_clips,
                                       preprocess_clip, read_amass, write_clip)
    from smartmocap.errors import InputError

    if args.fps <= 0 or not 0 <= args.trim < 0.5 or args.min_seconds < 0:
        raise InputError(None, "--fps must be positive, --trim in [0, 0.5), --min-seconds >= 0")
    root: Path = args.amass_root
    files = find_clips(root)
    if not files:
        raise InputError(root, "no .npz clips found")
    single = root.is_file()
    cfg = AmassConfig(fps=args.fps, trim_fraction=args.trim, min_seconds=args.min_seconds,
                      exclude=list(args.exclude), floor=FloorConfig(terrain_height=args.terrain_height),
                      body_model=str(args.body_model))
    body_model = load_body_model(args.body_model)
    out: Path = args.out
    rel = {f: (f.name if single else f.relative_to(root).as_posix()) for f in files}
    targets = {f: out / rel[f] for f in files}
    existing = [p for p in list(targets.values()) + [out / "import_report.csv", out / "config.yaml"] if p.exists()]
    if existing and not args.overwrite:
        raise InputError(out, f"{len(existing)} output file(s) exist (e.g. {existing[0]}); "
                              "pass --overwrite to replace them")
    out.mkdir(parents=True, exist_ok=True)
    resolved = {"command": "import-amass", "amass_root": str(root), "out": str(out), **cfg.to_dict()}
    (out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))

    rows, kept, frames = [], 0, 0
    for f in tqdm(files, desc="import-amass", unit="clip", file=sys.stderr):
        pat = excluded(rel[f], cfg.exclude)
        if pat is not None:
            rows.append({"clip": rel[f], "status": f"excluded by {pat!r}", "frames": ""})
            continue
        try:
            clip = preprocess_clip(read_amass(f), body_model, cfg, f)
        except InputError as e:
            if single:
                raise
            print(f"warning: skipping {e}", file=sys.stderr)
            rows.append({"clip": rel[f], "status": f"bad file: {e.problem}", "frames": ""})
            continue
        except ClipRejected as e:
            if single:
                raise InputError(f, f"clip rejected: {e}") from None
            print(f"warning: skipping {f}: {e}", file=sys.stderr)
            rows.append({"clip": rel[f], "status": f"rejected: {e}", "frames": ""})
            continue
        targets[f].parent.mkdir(parents=True, exist_ok=True)
        write_clip(targets[f], clip)
        kept += 1
        frames += clip.poses.shape[0]
        rows.append({"clip": rel[f], "status": "ok", "frames": clip.poses.shape[0]})
    with open(out / "import_report.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["clip", "status", "frames"])
        w.writeheader()
        w.writerows(rows)
    print(f"kept {kept} of {len(files)} clip(s), {frames} frames at {cfg.fps:g} fps -> {out}")
    return 0
