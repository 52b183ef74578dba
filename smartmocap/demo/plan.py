"""The demo's settings (:class:`DemoConfig`), their checks and the configs they derive.

:func:`plan_demo` checks every setting and the output folder and derives the scene's
``SynthConfig`` and the fit's ``FitConfig`` before anything is written; :func:`equivalent_command`
is the command line that runs a config; :func:`clear_outputs` removes the demo's own entries
(:data:`OUTPUTS`) from an output folder.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from smartmocap import config
from smartmocap.errors import InputError
from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
from smartmocap.synth.scene import SynthConfig, validate_config

OUTPUTS = ("demo_config.yaml", "scene", "fit", "pictures", "metrics.md", "metrics.json", "report.md", "report.html",
           "viewer.html")
"""Everything the demo writes into its output folder (what ``overwrite`` removes)."""

MIN_EVALUATED_FRAMES = 10
"""The scene must have at least ``skip`` + this many frames."""


@dataclass
class DemoConfig:
    """Settings of ``smartmocap demo``."""

    out: str = "demo_output"
    """Output folder (scene/, fit/, pictures/, metrics, report.md, report.html, demo_config.yaml)."""
    rig: str = "phones"
    """Camera rig of the synthetic scene (``smartmocap synth --rig``; phones: 2 static + 2 handheld moving)."""
    frames: int = 150
    """Frames of the built-in walk (30 fps)."""
    seed: int = 0
    """Seed of the scene and of the fit."""
    images: bool = False
    """Also render the scene's images (``synth --images``) and draw the pictures over them instead
    of over a neutral canvas."""
    synth_set: list[str] = field(default_factory=list)
    """Further ``SynthConfig`` overrides, ``KEY=VALUE`` as ``smartmocap synth --set`` takes them
    (e.g. ``noise_model=gaussian``)."""
    fit_config: str | None = None
    """Fit settings file (``configs/fit/*.yaml``); None: the shipped default schedule."""
    fit_set: list[str] = field(default_factory=list)
    """Further ``FitConfig`` overrides, ``KEY=VALUE`` as ``smartmocap fit --set`` takes them
    (e.g. ``motion_stride=3``)."""
    fit_iters_scale: float = 1.0
    """Multiply every optimization phase's ``iters`` by this (at least 1 each; e.g. 0.1 for a quick look)."""
    device: str = "cpu"
    """Device of the fit: ``cpu``, ``cuda`` or ``cuda:N``."""
    skip: int = 10
    """Frames skipped at the start of the evaluation (the paper's 10)."""
    pictures_per_camera: int = 3
    """Frames drawn per camera (spread over the evaluated frames)."""
    picture_size: int = 800
    """Longest side of the pictures, pixels (never above the camera's image)."""
    overwrite: bool = False
    """Replace the demo's files in an existing output folder."""
    progress: bool = True
    """Show a progress bar per step."""


@dataclass
class Plan:
    """What a demo will run: its validated settings (nothing written yet)."""

    cfg: DemoConfig
    out: Path
    synth: SynthConfig
    """The scene's config."""
    fit: FitConfig
    """The fit's config."""


_OWN_SYNTH = ("out", "overwrite")
_OWN_FIT = ("sequence", "out", "overwrite", "resume", "progress")


def _refuse_own_keys(sets: list[str], own: tuple[str, ...], what: str) -> None:
    for item in sets:
        key = item.partition("=")[0].strip()
        if key in own:
            raise InputError(None, f"{what} {item!r}: the demo sets {key!r} itself")


def scale_iterations(fit_cfg: FitConfig, factor: float) -> None:
    """Multiply every phase's ``iters`` of a ``FitConfig`` by ``factor`` (at least 1; in place)."""
    if factor == 1.0:
        return
    for stage in (fit_cfg.chunks, fit_cfg.stitched, fit_cfg.final):
        for phase in stage.phases:
            phase.iters = max(1, int(round(phase.iters * factor)))


def plan_demo(cfg: DemoConfig) -> Plan:
    """Check every setting and the output folder, and derive the scene's and the fit's configs;
    InputError naming the problem before anything is written."""
    out = Path(cfg.out)
    if cfg.skip < 0:
        raise InputError(None, f"skip must be >= 0, got {cfg.skip}")
    if cfg.frames < cfg.skip + MIN_EVALUATED_FRAMES:
        raise InputError(None, f"frames must be >= {cfg.skip + MIN_EVALUATED_FRAMES} (skip {cfg.skip} + "
                               f"{MIN_EVALUATED_FRAMES} evaluated), got {cfg.frames}")
    if not cfg.fit_iters_scale > 0:
        raise InputError(None, f"fit_iters_scale must be positive, got {cfg.fit_iters_scale}")
    if cfg.pictures_per_camera < 0:
        raise InputError(None, f"pictures_per_camera must be >= 0, got {cfg.pictures_per_camera}")
    if cfg.picture_size < 64:
        raise InputError(None, f"picture_size must be >= 64, got {cfg.picture_size}")
    _refuse_own_keys(cfg.synth_set, _OWN_SYNTH, "synth_set")
    _refuse_own_keys(cfg.fit_set, _OWN_FIT, "fit_set")

    synth = config.load(SynthConfig, overrides={"out": str(out / "scene"), "rig": cfg.rig, "frames": cfg.frames,
                                                "seed": cfg.seed, "images": cfg.images}, sets=cfg.synth_set)
    validate_config(dataclasses.replace(synth, overwrite=True))  # the folder is checked below
    fit_file = Path(cfg.fit_config) if cfg.fit_config else DEFAULT_CONFIG_FILE
    fit = config.load(FitConfig, fit_file, overrides={"sequence": str(out / "scene"), "out": str(out / "fit"),
                                                      "device": cfg.device, "seed": cfg.seed},
                      sets=cfg.fit_set)
    fit.progress = cfg.progress
    scale_iterations(fit, cfg.fit_iters_scale)
    fit.validate(fit_file)

    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not cfg.overwrite:
        raise InputError(out, "already exists and is not empty; pass --overwrite to replace the demo's files in it "
                              "(or choose another --out)")
    return Plan(cfg, out, synth, fit)


def equivalent_command(cfg: DemoConfig) -> str:
    """A ``smartmocap demo`` command line that runs ``cfg``."""
    parts = ["smartmocap", "demo", "--out", cfg.out, "--frames", str(cfg.frames), "--rig", cfg.rig,
             "--seed", str(cfg.seed)]
    if cfg.images:
        parts.append("--images")
    shown = {"out", "frames", "rig", "seed", "images", "overwrite", "progress"}
    default = DemoConfig()
    for f in dataclasses.fields(DemoConfig):
        value = getattr(cfg, f.name)
        if f.name not in shown and value != getattr(default, f.name):
            parts += ["--set", f"{f.name}={json.dumps(value)}"]
    if not cfg.progress:
        parts.append("--no-progress")
    if cfg.overwrite:
        parts.append("--overwrite")
    return shlex.join(parts)


def clear_outputs(out: Path) -> None:
    """Remove the demo's own entries (:data:`OUTPUTS`) from ``out``."""
    for name in OUTPUTS:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
