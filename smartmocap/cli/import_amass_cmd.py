"""Preprocess AMASS clips (HuMoR-style) into training clips.

Reads every AMASS .npz under <amass_root> (poses (N,156) SMPL+H or (N,72) SMPL, trans, betas,
gender, mocap_framerate), then, as HuMoR's process_amass_data.py / cleanup_amass_data.py:
skip its discard list (BioMotionLab_NTroje / BMLrub treadmill_* and normal_* takes, MPI_HDM05
dg/HDM_dg_07-01* inline skating; --exclude), fix its mislabelled frame rates (BMLhandball 240
fps; sessions 20160930_50032 and 20161014_50033 59 fps), resample to 30 fps (slerp), drop the
first and last 10 % and clips under 1 s, put the floor at z = 0 from clusters of static toe
heights, reject clips on raised terrain, and label foot contacts. Writes <out>/<relative
path>.npz (AMASS layout, poses (N,72), contacts (N,4)), a report import_report.csv and
config.yaml (the resolved settings, which --config reads back). Corrupt clips are skipped with
a warning.

Settings: a YAML --config, the flags below, then --set KEY=VALUE for any config key, dotted for
nested ones (--help-config lists them all, e.g. floor.rest_speed, fps_fixes).

--body-model is required: the floor and the contacts come from the body's joints, so they must
be SMPL+H's for real AMASS clips ('standin' is accepted for test clips, with a warning).

Examples:
  smartmocap import-amass /data/AMASS --body-model smplh/neutral/model.npz --out data/amass_processed
  smartmocap import-amass /data/AMASS --body-model smplh/neutral/model.npz --out data/amass_slow \\
      --set floor.rest_speed=0.3 --set floor.contact_speed=0.3
  smartmocap import-amass --config data/amass_processed/config.yaml --out data/amass_again
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass, field
from pathlib import Path

from smartmocap.data.amass import AmassConfig

HELP = "preprocess AMASS .npz clips (30 fps, trimmed, floor at z = 0, contacts, filtered)"


@dataclass(kw_only=True)
class AmassImportJob(AmassConfig):
    """One ``import-amass`` run, as ``<out>/config.yaml`` records it: the input and output folders
    plus the :class:`~smartmocap.data.amass.AmassConfig` preprocessing settings (whose
    ``body_model`` has no default here: it must be the model of the clips)."""

    amass_root: str
    """AMASS folder (searched recursively for ``.npz``) or one ``.npz`` clip."""
    out: str
    """Output folder: ``<relative path>.npz`` per kept clip, ``import_report.csv`` and ``config.yaml``."""
    body_model: str = field()  # required (a bare annotation would inherit AmassConfig's default)
    """The SMPL+H model file or folder of the AMASS clips (e.g. ``smplh/neutral/model.npz``): the
    floor and the foot contacts come from its joints. ``standin`` only for test clips."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config

    p.add_argument("amass_root", type=str, nargs="?", default=None,
                   help="AMASS folder (searched recursively) or one .npz (default: the --config's) "
                        "[config key amass_root]")
    config.add_arguments(p, AmassImportJob,
                         config_help="YAML config (AmassImportJob keys; e.g. an import's config.yaml)")
    flag = config.add_field_argument
    flag(p, AmassImportJob, "out", "--out", help="output folder")
    flag(p, AmassImportJob, "body_model", "--body-model",
          help="REQUIRED: the SMPL+H model file or folder of the AMASS clips (e.g. smplh/neutral/model.npz); "
               "'standin' only for test clips")
    flag(p, AmassImportJob, "fps", "--fps", help="output frame rate")
    flag(p, AmassImportJob, "trim_fraction", "--trim", help="fraction dropped at each end")
    flag(p, AmassImportJob, "min_seconds", "--min-seconds", help="shortest clip kept after trimming (s)")
    flag(p, AmassImportJob, "exclude", "--exclude", nargs="*", metavar="PATTERN",
          help="patterns that skip a clip: globs over path components, or 're:REGEX' (default, HuMoR's "
               "list); give none to keep everything", show_default=False)
    flag(p, AmassImportJob, "floor.terrain_height", "--terrain-height",
          help="static toes this far (m) above the floor count as raised terrain (HuMoR's)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")


# shortcut flags of config keys, named beside the key in messages
FLAGS = {"amass_root": "AMASS_ROOT", "out": "--out", "body_model": "--body-model", "fps": "--fps",
         "trim_fraction": "--trim", "min_seconds": "--min-seconds"}


def resolve_config(args: argparse.Namespace) -> AmassImportJob:
    """``--config`` < the positional root and the flags < ``--set`` -> a checked :class:`AmassImportJob`."""
    import math

    from smartmocap import config
    from smartmocap.errors import InputError

    try:
        cfg = config.resolve(args, implied={"amass_root": args.amass_root})
    except InputError as e:
        if e.path is None and e.problem.startswith("missing required config key 'body_model'"):
            raise InputError(None, "--body-model is required (config key body_model): the floor and the foot "
                                   "contacts come from the body's joints, so name the SMPL+H model of the AMASS "
                                   "clips (a model.npz or its folder); --body-model standin uses the stand-in, "
                                   "for test clips only") from None
        if e.path is None and e.problem.startswith("missing required config key 'amass_root'"):
            raise InputError(None, "give the AMASS folder or .npz clip (or --config an import's config.yaml)") from None
        raise
    for key, ok, what in (("fps", math.isfinite(cfg.fps) and cfg.fps > 0, "positive"),
                          ("trim_fraction", 0 <= cfg.trim_fraction < 0.5, "in [0, 0.5)"),
                          ("min_seconds", cfg.min_seconds >= 0, "at least 0")):
        if not ok:
            raise InputError(None, f"{key} ({FLAGS[key]}) must be {what} (got {getattr(cfg, key)})")
    return cfg


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from smartmocap import config
    from smartmocap.body.model import load_body_model
    from smartmocap.data.amass import (
        ClipRejected,
        excluded,
        find_clips,
        fixed_frame_rate,
        preprocess_clip,
        read_amass,
        write_clip,
    )
    from smartmocap.errors import InputError

    cfg = resolve_config(args)
    root = Path(cfg.amass_root)
    files = find_clips(root)
    if not files:
        raise InputError(root, "no .npz clips found")
    single = root.is_file()
    body_model = load_body_model(cfg.body_model)
    if cfg.body_model == "standin":
        print("warning: --body-model standin: the stand-in's joints are not SMPL+H's, so floors and "
              "contacts of real AMASS clips come out wrong; use it for test clips only", file=sys.stderr)
    out = Path(cfg.out)
    rel = {f: (f.name if single else f.relative_to(root).as_posix()) for f in files}
    targets = {f: out / rel[f] for f in files}
    existing = [p for p in list(targets.values()) + [out / "import_report.csv", out / "config.yaml"] if p.exists()]
    if existing and not args.overwrite:
        raise InputError(out, f"{len(existing)} output file(s) exist (e.g. {existing[0]}); "
                              "pass --overwrite to replace them")
    out.mkdir(parents=True, exist_ok=True)
    config.dump(cfg, out / "config.yaml", extra={"_command": "import-amass"})

    rows, kept, frames = [], 0, 0
    for f in tqdm(files, desc="import-amass", unit="clip", file=sys.stderr):
        # discard rules see the absolute path, so they hold whichever folder is the root
        pat = excluded(f.resolve().as_posix(), cfg.exclude)
        row = {"clip": rel[f], "status": "", "frames": "", "source_fps": ""}
        if pat is not None:
            rows.append({**row, "status": f"excluded by {pat!r}"})
            continue
        try:
            src = read_amass(f)
            fps, rule = fixed_frame_rate(f.resolve().as_posix(), src.fps, cfg.fps_fixes)
            row["source_fps"] = f"{fps:g}" if rule is None else f"{fps:g} (file says {src.fps:g}; rule {rule!r})"
            clip = preprocess_clip(src, body_model, cfg, f.resolve().as_posix())
        except InputError as e:
            if single:
                raise
            print(f"warning: skipping {e}", file=sys.stderr)
            rows.append({**row, "status": f"bad file: {e.problem}"})
            continue
        except ClipRejected as e:
            if single:
                raise InputError(f, f"clip rejected: {e}") from None
            print(f"warning: skipping {f}: {e}", file=sys.stderr)
            rows.append({**row, "status": f"rejected: {e}"})
            continue
        targets[f].parent.mkdir(parents=True, exist_ok=True)
        write_clip(targets[f], clip)
        kept += 1
        frames += clip.poses.shape[0]
        rows.append({**row, "status": "ok", "frames": clip.poses.shape[0]})
    with open(out / "import_report.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["clip", "status", "frames", "source_fps"])
        w.writeheader()
        w.writerows(rows)
    print(f"kept {kept} of {len(files)} clip(s), {frames} frames at {cfg.fps:g} fps -> {out}")
    return 0
