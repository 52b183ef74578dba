"""Retarget BVH motion capture onto the body model and write AMASS-layout clips.

Every BVH (a file, or all *.bvh under a folder) is fitted with the body model: shape from the
bone lengths, then per-frame joint rotations and root translation from the BVH joint positions
(joint mapping from a preset or a YAML file, see smartmocap/data/presets/). Writes per clip
<out>/<name>.npz (poses (N,72), trans, betas, gender, mocap_framerate, retarget_residual_cm,
body_model, contacts) as soon as it is fitted, plus import_report.csv (per clip: residual and
bone-direction error, overall and per bone chain: spine, legs, arms) and config.yaml (the
resolved settings, which --config reads back). An interrupted import continues with --resume
(finished clips are kept; the settings must be those in config.yaml).

Settings: a YAML --config, the flags below, then --set KEY=VALUE for any config key, dotted for
nested ones (--help-config lists them all, e.g. retarget.pose_iters, retarget.floor.rest_speed).

In folder mode a bad or too-short clip is skipped with a warning; for a single file it is an
error. The work is smartmocap.data.bvh_import.import_bvh.

Examples:
  smartmocap import-bvh mocap/bvh --preset bandai --out data/bandai_processed --workers 4
  smartmocap import-bvh mocap/bvh --out data/quick --set retarget.pose_iters=100
  smartmocap import-bvh --config data/bandai_processed/config.yaml --resume
"""

from __future__ import annotations

import argparse
import sys

HELP = "retarget BVH files onto the body model (AMASS-layout .npz clips)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config
    from smartmocap.data.bvh_import import BvhImportJob
    from smartmocap.data.retarget import PRESETS

    p.add_argument("input", type=str, nargs="?", default=None,
                   help="a .bvh file or a folder searched for *.bvh (default: the --config's) [config key input]")
    config.add_arguments(p, BvhImportJob, config_help="YAML config (BvhImportJob keys; e.g. an import's config.yaml)")
    field = config.add_field_argument
    g = p.add_mutually_exclusive_group()
    field(g, BvhImportJob, "mapping", "--preset", dest="config_field:mapping(preset)", choices=PRESETS, metavar="NAME",
          help=f"joint mapping preset: {', '.join(PRESETS)}")
    field(g, BvhImportJob, "mapping", "--mapping", metavar="YAML", help="joint mapping YAML (see the presets)",
          show_default=False)
    field(p, BvhImportJob, "out", "--out", help="output folder")
    field(p, BvhImportJob, "body_model", "--body-model", help="'standin' or a SMPL/SMPL+H model file or folder")
    field(p, BvhImportJob, "retarget.fps", "--fps", help="output frame rate")
    field(p, BvhImportJob, "min_frames", "--min-frames",
          help="clips with fewer frames (after resampling) are skipped; 25 is one prior window")
    field(p, BvhImportJob, "retarget.pose_iters", "--pose-iters", help="pose-fit iterations")
    field(p, BvhImportJob, "workers", "--workers",
          help="clips fitted in parallel, one process with one torch thread each")
    field(p, BvhImportJob, "threads", "--threads", help="torch CPU threads with one worker (default: torch's)",
          show_default=False)
    w = p.add_mutually_exclusive_group()
    w.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    w.add_argument("--resume", action="store_true",
                   help="keep the clips already written in --out (same settings as its config.yaml) and fit the rest")


# shortcut flags of config keys, named beside the key in the messages of bad values
FLAGS = {"retarget.fps": "--fps", "min_frames": "--min-frames", "retarget.pose_iters": "--pose-iters",
         "workers": "--workers", "threads": "--threads", "out": "--out", "body_model": "--body-model"}


def _validated(cfg):
    """``cfg.validate()``, the message naming the flag beside the config key."""
    from smartmocap.errors import InputError

    try:
        cfg.validate()
    except InputError as e:
        key = e.problem.split(" ", 1)[0]
        if key in FLAGS:
            raise InputError(e.path, f"{key} ({FLAGS[key]}){e.problem[len(key):]}") from None
        raise
    return cfg


def config_from_args(args: argparse.Namespace):
    """The validated settings of a parsed command line, before any work.

    For this command's parser (``--config``, shortcut flags, ``--set``): the
    :class:`~smartmocap.data.bvh_import.BvhImportJob`. For a parser with only the plain flags
    ``--fps --min-frames --pose-iters --workers --threads`` (scripts/import_bandai.py): the
    :class:`~smartmocap.data.bvh_import.BvhImportConfig` they give (the rest are the defaults).
    """
    from smartmocap import config
    from smartmocap.data.bvh_import import BvhImportConfig
    from smartmocap.errors import InputError

    if not hasattr(args, "config_sets"):
        return _validated(config.load(BvhImportConfig, overrides={
            "retarget.fps": args.fps, "min_frames": args.min_frames, "retarget.pose_iters": args.pose_iters,
            "workers": args.workers, "threads": args.threads}))
    try:
        cfg = config.resolve(args, implied={"input": args.input})
    except InputError as e:
        if e.path is None and e.problem.startswith("missing required config key 'input'"):
            raise InputError(None, "give the BVH file or folder to import "
                                   "(or --config an import's config.yaml)") from None
        raise
    return _validated(cfg)


def run_import(input_path, out, mapping, args: argparse.Namespace, cfg=None):
    """:func:`~smartmocap.data.bvh_import.import_bvh` with the CLI's options, progress and messages.

    ``cfg``: the settings (default :func:`config_from_args`); the body model is ``cfg.body_model``
    for a :class:`~smartmocap.data.bvh_import.BvhImportJob`, else ``args.body_model``.
    Returns the :class:`~smartmocap.data.bvh_import.ImportSummary`."""
    from smartmocap.data.bvh_import import BvhImportJob, OutputsExist, SettingsDiffer, import_bvh
    from smartmocap.errors import InputError

    cfg = config_from_args(args) if cfg is None else cfg
    body_model = cfg.body_model if isinstance(cfg, BvhImportJob) else args.body_model
    try:
        return import_bvh(input_path, out, mapping, body_model, cfg,
                          overwrite=args.overwrite, resume=args.resume, progress=True,
                          log=lambda msg: print(msg, file=sys.stderr))
    except OutputsExist as e:
        raise InputError(e.path, f"{len(e.existing)} output file(s) exist (e.g. {e.existing[0].name}); pass "
                                 "--overwrite to replace them, or --resume to keep the finished clips "
                                 "and fit the rest") from None
    except SettingsDiffer as e:
        raise InputError(e.path, f"--resume, but these settings differ from the earlier import's: "
                                 f"{'; '.join(e.differences)}; resume with the same settings (--config "
                                 f"{e.path}), or pass --overwrite") from None


def summary_line(s) -> str:
    """The closing line of an import."""
    from smartmocap.data.retarget import CHAINS

    parts = [f"imported {s.fitted} clip(s)"]
    if s.resumed:
        parts.append(f"kept {s.resumed} from before")
    parts.append(f"skipped {s.skipped}")
    if s.failed:
        parts.append(f"failed {s.failed}")
    line = ", ".join(parts)
    if s.fitted:
        chains = ", ".join(f"{c} {s.direction_deg_mean[c]:.1f}" for c in CHAINS if c in s.direction_deg_mean)
        line += (f"; mean residual {s.residual_cm_mean:.2f} cm over {s.frames} frames, bone directions "
                 f"{s.direction_deg_mean['all']:.2f} deg ({chains})")
    return f"{line} -> {s.out}"


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)  # BvhImportJob: --config < input, flags < --set
    s = run_import(cfg.input, cfg.out, cfg.mapping, args, cfg)
    print(summary_line(s))
    return 0 if s.ok else 2
