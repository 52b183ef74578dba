"""``smartmocap demo``: the whole method end to end on a synthetic scene, with a report.

No licensed asset and no network: the built-in walk, the stand-in body model and the shipped
priors. :func:`run_demo` runs five small steps, each its own function:

1. :func:`synthesize`: a multi-camera scene (default: the ``phones`` rig, 2 static + 2 handheld
   moving cameras) with ground truth, into ``<out>/scene/`` (``smartmocap synth``'s folder);
2. :func:`fit_scene`: the fit with the default schedule into ``<out>/fit/`` (``smartmocap fit``'s
   folder: result.npz, stages/, summary.json, config.yaml);
3. :func:`evaluate_scene`: the paper's metrics against the truth and the reprojection residuals
   (``eval/metrics.py``), into ``<out>/metrics.md`` and ``<out>/metrics.json``;
4. :func:`render_pictures`: per camera a few frames with the fitted mesh and the keypoints
   (``viz/demo_pictures.py`` on ``viz/overlay.py``), the 3D scene with the truth at one frame
   (``viz/scene3d.py``) and a plot of the root trajectories and camera centres, into
   ``<out>/pictures/``;
5. :func:`write_report`: ``<out>/report.md`` and ``<out>/report.html`` (images embedded) with the
   metric table, the timings, the command and the machine.

``<out>/demo_config.yaml`` is the resolved :class:`DemoConfig` (``smartmocap demo --config`` reads
it back). An existing non-empty ``out`` is refused unless ``overwrite``, which removes only the
demo's own entries (:data:`OUTPUTS`) and leaves any other file there alone.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import html
import json
import os
import platform
import re
import shlex
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smartmocap import __version__, config
from smartmocap.errors import InputError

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
    synth: Any
    """The scene's ``SynthConfig``."""
    fit: Any
    """The fit's ``FitConfig``."""


# ---------------------------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------------------------
_OWN_SYNTH = ("out", "overwrite")
_OWN_FIT = ("sequence", "out", "overwrite", "resume", "progress")


def _refuse_own_keys(sets: list[str], own: tuple[str, ...], what: str) -> None:
    for item in sets:
        key = item.partition("=")[0].strip()
        if key in own:
            raise InputError(None, f"{what} {item!r}: the demo sets {key!r} itself")


def scale_iterations(fit_cfg, factor: float) -> None:
    """Multiply every phase's ``iters`` of a ``FitConfig`` by ``factor`` (at least 1; in place)."""
    if factor == 1.0:
        return
    for stage in (fit_cfg.chunks, fit_cfg.stitched, fit_cfg.final):
        for phase in stage.phases:
            phase.iters = max(1, int(round(phase.iters * factor)))


def plan_demo(cfg: DemoConfig) -> Plan:
    """Check every setting and the output folder, and derive the scene's and the fit's configs;
    InputError naming the problem before anything is written."""
    from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
    from smartmocap.synth.scene import SynthConfig, validate_config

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


def _clear(out: Path) -> None:
    """Remove the demo's own entries (:data:`OUTPUTS`) from ``out``."""
    for name in OUTPUTS:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


# ---------------------------------------------------------------------------------------------
# Steps
# ---------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _bar(desc: str, total: int | None, enabled: bool, unit: str = "step"):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=True, disable=not enabled, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()


def synthesize(synth_cfg, progress: bool = True):
    """Step 1: the scene (``SynthConfig``) -> ``SceneSummary``."""
    from smartmocap.synth.scene import make_scene

    with _bar("1/4 synth", 1, progress) as bar:
        summary = make_scene(synth_cfg, progress=progress)
        bar.update(1)
    return summary


def expected_stages(fit_cfg, num_frames: int, fps: float) -> int | None:
    """The number of stage files a fit of ``num_frames`` will write (init, chunks, each stitching
    round, final), for the progress bar; None when it cannot be told."""
    try:
        from smartmocap.fitting import chunks as ch
        from smartmocap.fitting.fit import prior_frame_step

        step = prior_frame_step(fps)
        L = min(int(round(fit_cfg.chunk_length * step)), num_frames)
        overlap = int(round(fit_cfg.chunk_overlap * step))
        n = len(ch.chunk_starts(num_frames, L, min(overlap, L - 1))) if num_frames > L else 1
        rounds = 0
        while n > 1:
            n, rounds = len(ch.group_starts(n, fit_cfg.stitch_len)), rounds + 1
        return 3 + rounds
    except (ImportError, AttributeError, TypeError, ValueError):
        return None


class _StageWatcher:
    """Advances a bar as the fit writes ``stages/<k>_<name>.npz`` (polled in a thread)."""

    _NAME = re.compile(r"^(\d+)_(\w+)\.npz$")

    def __init__(self, folder: Path, bar, interval: float = 0.5):
        self.folder, self.bar, self.interval = folder, bar, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def poll(self) -> None:
        done = sorted((int(m[1]), m[2]) for p in self.folder.glob("*.npz") if (m := self._NAME.match(p.name)))
        if len(done) > self.bar.n:
            self.bar.update(len(done) - self.bar.n)
            self.bar.set_postfix_str(f"done: {done[-1][1]}")

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            self.poll()

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.poll()


def fit_scene(fit_cfg, num_frames: int, fps: float, progress: bool = True) -> dict[str, Any]:
    """Step 2: the fit (``FitConfig``) -> its summary.json as a dict."""
    from smartmocap.fitting.fit import fit

    out = Path(fit_cfg.out)
    with _bar("2/4 fit", expected_stages(fit_cfg, num_frames, fps), progress, unit="stage") as bar:
        with _StageWatcher(out / "stages", bar):
            fit(fit_cfg)
        bar.total = bar.n
        bar.refresh()
    return json.loads((out / "summary.json").read_text())


def _observations(est: dict, gt: dict):
    """The detections ``(C, T, K, 3)`` of the result's cameras and frames (the result's own, else the truth's)."""
    import numpy as np

    if "kp2d_obs" in est:
        return np.asarray(est["kp2d_obs"])
    names = [str(n) for n in np.asarray(gt["camera_names"]).tolist()]
    cams = [names.index(str(n)) for n in np.asarray(est["camera_names"]).tolist()]
    where = {int(f): i for i, f in enumerate(np.asarray(gt["frame_ids"]))}
    return np.asarray(gt["kp2d_obs"])[cams][:, [where[int(f)] for f in est["frame_ids"]]]


def evaluate_scene(out: Path, body_model, skip: int, progress: bool = True) -> dict[str, Any]:
    """Step 3: the fit against the truth -> ``{"truth": evaluate(...), "residuals": evaluate_fit(...)}``;
    writes ``metrics.md`` (the ``smartmocap evaluate`` table) and ``metrics.json``."""
    import numpy as np

    from smartmocap.cli.evaluate_cmd import render_truth
    from smartmocap.eval import metrics as M
    from smartmocap.io.formats import get_format
    from smartmocap.io.results import load_result

    rp, tp = out / "fit" / "result.npz", out / "scene" / "gt.npz"
    with _bar("3/4 evaluate", 3, progress) as bar:
        est, gt = load_result(rp), load_result(tp)
        matched = M.match_truth(est, gt, rp, tp)
        M.check_skip(skip, len(est["frame_ids"]), rp)
        bar.update(1)
        ev = M.evaluate(est, matched, body_model, skip)
        bar.update(1)
        names = list(get_format(str(np.asarray(gt["keypoint_format"]))).names)
        fit_ev = M.evaluate_fit(est, _observations(est, gt), names, body_model, skip, kp2d_pred=est.get("kp2d_pred"))
        bar.update(1)
    rel = {"result": "fit/result.npz", "truth": "scene/gt.npz"}
    (out / "metrics.md").write_text(render_truth({**rel, **ev}, "md"))
    (out / "metrics.json").write_text(json.dumps({**rel, "truth_metrics": ev, "residuals": fit_ev}, indent=2) + "\n")
    return {"truth": ev, "residuals": fit_ev}


def _scene_image(scene: Path):
    """``(camera, frame id) -> RGB image | None`` from the scene's images/ folder."""
    import cv2

    def load(name: str, fid: int):
        p = scene / "images" / name / f"{name}_{fid:012d}.png"
        img = cv2.imread(str(p)) if p.is_file() else None
        return None if img is None else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    return load


def scene_picture(path: Path, est: dict, matched: dict, sizes, body_model, canonical: tuple, row: int) -> Path:
    """``path``: the 3D scene at ``row`` from a fixed viewpoint (``viz/scene3d.py``): the fitted body,
    cameras and trajectories in colour, the truth in green-grey, each in its ground frame of ``canonical``
    (the estimate's and the truth's ``eval.metrics.Canonical``)."""
    import cv2

    from smartmocap.viz.scene3d import SceneConfig, draw_scene, setup_scene

    ce, cg = canonical
    setup = setup_scene(est, [row], sizes, SceneConfig(result="", view="fixed", size=(1280, 720)), body_model,
                        truth=matched, align=(ce.R, ce.t), truth_align=(cg.R, cg.t))
    img = draw_scene(setup, 0)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return path


def render_pictures(out: Path, body_model, cfg: DemoConfig) -> dict[str, Any]:
    """Step 4: ``pictures/<camera>_<frame>.png``, ``pictures/scene.png`` and ``pictures/trajectories.png`` ->
    ``{"cameras": {camera: [paths relative to out]}, "scene": path, "plot": path | None, "frames": [frame ids]}``."""
    import numpy as np

    from smartmocap.eval import metrics as M
    from smartmocap.io.formats import get_format
    from smartmocap.io.results import load_result
    from smartmocap.viz.demo_pictures import picture_frames, trajectory_plot, write_camera_pictures

    est = load_result(out / "fit" / "result.npz")
    gt = load_result(out / "scene" / "gt.npz")
    matched = M.match_truth(est, gt)
    fmt = get_format(str(np.asarray(gt["keypoint_format"])))
    gnames = [str(n) for n in np.asarray(gt["camera_names"]).tolist()]
    names = [str(n) for n in np.asarray(est["camera_names"]).tolist()]
    sizes = np.asarray(gt["image_size"])[[gnames.index(n) for n in names]]
    T = len(est["frame_ids"])
    frames = picture_frames(T, cfg.pictures_per_camera, cfg.skip)
    pics_dir = out / "pictures"
    with _bar("4/4 render", len(names) * len(frames) + 2, cfg.progress, unit="img") as bar:
        written = write_camera_pictures(est, body_model, fmt, sizes, pics_dir, frames,
                                        images=_scene_image(out / "scene") if cfg.images else None,
                                        max_side=cfg.picture_size, tick=lambda: bar.update(1))
        sl = slice(cfg.skip, None)
        ce = M.canonicalize(est["joints"], M.root_rotations(est["global_orient"]), est["R_w2c"], est["t_w2c"], cfg.skip)
        cg = M.canonicalize(matched["joints"], M.root_rotations(matched["global_orient"]), matched["R_w2c"],
                            matched["t_w2c"], cfg.skip)
        plot = trajectory_plot(pics_dir / "trajectories.png", ce.joints[sl, 0], cg.joints[sl, 0], ce.centers[:, sl],
                               cg.centers[:, sl], [bool(m) for m in matched["moving"]], names,
                               title=f"fit (dashed) vs truth, ground frame of frame {int(est['frame_ids'][cfg.skip])}")
        bar.update(1)
        row = frames[len(frames) // 2] if frames else min(cfg.skip, T - 1)
        scene = scene_picture(pics_dir / "scene.png", est, matched, sizes, body_model, (ce, cg), row)
        bar.update(1)
    from smartmocap.io.result_files import result_settings
    from smartmocap.viz.viewer import write_viewer

    spec = result_settings(out / "fit" / "result.npz").get("body_model", "standin")
    write_viewer(out / "fit", out / "viewer.html", gt=out / "scene", body_model=spec, overwrite=True,
                 title="smartmocap demo")
    return {"cameras": {n: [str(p.relative_to(out)) for p in ps] for n, ps in written.items()},
            "scene": str(scene.relative_to(out)), "scene_frame": int(est["frame_ids"][row]),
            "plot": None if plot is None else str(plot.relative_to(out)),
            "frames": [int(est["frame_ids"][t]) for t in frames], "viewer": "viewer.html"}


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def cpu_name() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``), else what ``platform`` knows."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine_info(device: str = "cpu") -> dict[str, str]:
    """CPU, cores, OS, Python, torch and the fit's device, as text."""
    import torch

    cpu = cpu_name()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    info = {"cpu": cpu, "cores": f"{usable} usable of {os.cpu_count()}", "torch threads": str(torch.get_num_threads()),
            "os": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
            "smartmocap": __version__, "device": device}
    if os.environ.get("OMP_NUM_THREADS"):
        info["OMP_NUM_THREADS"] = os.environ["OMP_NUM_THREADS"]
    if device.startswith("cuda") and torch.cuda.is_available():
        info["device"] = f"{device} ({torch.cuda.get_device_name(torch.device(device))})"
    return info


METRIC_NOTES = [
    "**MCPE** / **MCOE**: camera position (cm) / orientation (rad) error, per camera (moving ones: mean over "
    "frames) and overall (mean over cameras).",
    "**MPE** / **MOE**: root (pelvis) position (cm) / orientation (rad) error per frame.",
    "**RA-MPJPE**: joint error of the body pose alone (no root, mean shape); **MPVPE**: rest-pose vertex error "
    "of the shape.",
    "**W-MPJPE**: joint error after one similarity transform of the whole sequence (its **scale** beside it); "
    "**PA-MPJPE**: after a similarity alignment per frame.",
    "**jitter** and **foot skate** are the fit's own (the truth's are below the table).",
    "Truth and fit are each put in the ground frame of their own first evaluated frame; definitions in "
    "docs/EVALUATION.md.",
]


def _fmt_s(s: float | None) -> str:
    return "–" if s is None else f"{s:.2f}" if s < 10 else f"{s:.1f}"


def build_report(plan: Plan, scene, summary: dict, ev: dict, pictures: dict, timings: dict[str, float],
                 command: str) -> str:
    """The report as markdown (image links relative to the output folder)."""
    from smartmocap.cli.evaluate_cmd import FIT_COLUMNS, fit_rows, render_md, render_truth

    cfg, truth = plan.cfg, ev["truth"]
    n_static = sum(not m for m in scene.moving)
    noise = {"real": "real-detector", "gaussian": "gaussian"}.get(plan.synth.noise_model, plan.synth.noise_model)
    L = [
        "# smartmocap demo", "",
        f"A synthetic scene (rig `{cfg.rig}`: {n_static} static and {len(scene.moving) - n_static} moving cameras, "
        f"{scene.num_frames} frames of the built-in walk at 30 fps, detections with the {noise} noise model, dropped "
        f"keypoints and outliers) fitted from its 2D keypoints alone: no camera pose is given to the fit. Shipped priors, "
        f"stand-in body model, smartmocap {__version__}.", "",
        "Synthetic data and a license-free stand-in body: these numbers show the method working; they are "
        "not comparable with the paper's (RICH, real images, SMPL).", "",
        "```", command, "```", "",
        "## Accuracy against the truth", "",
        render_truth({"result": "fit/result.npz", "truth": "scene/gt.npz", **truth}, "md").rstrip(), "",
        *[f"- {n}" for n in METRIC_NOTES], "",
        "## Reprojection residuals", "",
        "Distance (px) between each detected keypoint and the fit's projection of it, over every frame.", "",
        render_md([("row", "camera"), ("moving", "type")], FIT_COLUMNS[:4], fit_rows(ev["residuals"])).rstrip(), "",
        "## Scene", "",
        "| camera | type | image (px) | subject in view | keypoints detected |", "|---|---|---|---|---|",
    ]
    sizes = {c["name"]: c["image_size"] for c in _scene_facts(plan)}
    for name, moving, seen, det in zip(scene.camera_names, scene.moving, scene.seen_fraction, scene.detected_fraction):
        size = sizes.get(name)
        L.append(f"| {name} | {'moving' if moving else 'static'} | {size[0]} × {size[1]} | {100 * seen:.0f}% of frames "
                 f"| {100 * det:.0f}% |" if size else f"| {name} | {'moving' if moving else 'static'} | | | |")
    init = summary.get("init", {})
    L += ["", "## Timings", "",
          f"Wall time per step (seconds); the fit initialized with **{init.get('method', '?')}**, "
          f"{summary.get('rollbacks', 0)} rollback(s).", "",
          "| step | seconds |", "|---|---|"]
    L += [f"| {k} | {_fmt_s(v)} |" for k, v in timings.items()]
    L += ["", "The fit's stages (fit/summary.json):", "", "| stage | seconds |", "|---|---|"]
    L += [f"| {k} | {_fmt_s(v)} |" for k, v in summary.get("timings_s", {}).items()]
    L += [f"| total (with loading) | {_fmt_s(summary.get('total_s'))} |", ""]
    L += ["## Pictures", "",
          f"Per camera, frames {', '.join(map(str, pictures['frames']))}: the fitted mesh (orange, semi-transparent) "
          f"over {'the scene image (true body in grey-blue)' if cfg.images else 'a neutral canvas of the image size'}, "
          "the detected keypoints (dots and skeleton) and the fit's reprojected keypoints (red crosses); where the "
          "person is small in the frame, a zoomed detail of the outlined region sits in a top corner.", ""]
    moving = dict(zip(scene.camera_names, scene.moving))
    for name, paths in pictures["cameras"].items():
        L += [f"**{name}** ({'moving' if moving.get(name) else 'static'})", "",
              " ".join(f"![{name}, frame {Path(p).stem.rsplit('_', 1)[-1].lstrip('0') or '0'}]({p})" for p in paths), ""]
    if pictures.get("scene"):
        L += [f"The 3D scene at frame {pictures['scene_frame']}: the fitted body, cameras (frusta coloured by camera) "
              "and trajectories (root and moving cameras, time from dark to light) in colour, the truth in green-grey, "
              f"each in the ground frame of its own first evaluated frame (`smartmocap render scene {plan.out}/fit --gt "
              f"{plan.out}/scene` draws the whole clip as a video, and `smartmocap render overlay {plan.out}/fit` the "
              "overlays of every frame):", "", f"![3D scene]({pictures['scene']})", ""]
    if pictures.get("viewer"):
        L += [f"[Open the interactive 3D viewer]({pictures['viewer']}) (one self-contained page: play, frame slider, "
              "orbit and zoom, camera frusta and truth toggles; `smartmocap view` writes it for any result).", ""]
    if pictures["plot"]:
        L += ["Root trajectory and camera centres, fit against truth:", "", f"![trajectories]({pictures['plot']})", ""]
    else:
        L += ["(matplotlib is not installed: no trajectory plot.)", ""]
    L += ["## Machine", ""]
    L += [f"- {k}: {v}" for k, v in machine_info(cfg.device).items()]
    L += ["", "## Files", "",
          "- `scene/`: the sequence folder (cameras.yaml, keypoints/, gt.npz: the truth, synth_config.yaml)",
          "- `fit/`: result.npz, stages/, summary.json, config.yaml (the fit's resolved settings)",
          f"- `metrics.md`, `metrics.json`: the evaluation (`smartmocap evaluate {plan.out}/fit {plan.out}/scene` "
          "gives the same table)",
          "- `pictures/`, `viewer.html`, `report.md`, `report.html`, `demo_config.yaml` (this demo's resolved settings)", ""]
    return "\n".join(L)


def _scene_facts(plan: Plan) -> list[dict]:
    import yaml

    p = plan.out / "scene" / "synth_config.yaml"
    with contextlib.suppress(OSError, yaml.YAMLError, AttributeError, TypeError):
        return list(yaml.safe_load(p.read_text())["_scene"]["cameras"])
    return []


_INLINE = re.compile(r"!\[([^\]]*)\]\(([^)]+)\)|\[([^\]]+)\]\(([^)]+)\)|`([^`]+)`|\*\*([^*]+)\*\*")


def _inline(text: str, base: Path) -> str:
    """Escaped HTML of one line: images (embedded), links, ``code``, **bold**."""
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(html.escape(text[pos:m.start()]))
        if m[2] is not None:
            out.append(f'<figure><img src="{_data_uri(base / m[2], m[2])}" alt="{html.escape(m[1])}">'
                       f"<figcaption>{html.escape(m[1])}</figcaption></figure>")
        elif m[4] is not None:
            out.append(f'<a href="{html.escape(m[4])}">{html.escape(m[3])}</a>')
        elif m[5] is not None:
            out.append(f"<code>{html.escape(m[5])}</code>")
        else:
            out.append(f"<b>{html.escape(m[6])}</b>")
        pos = m.end()
    out.append(html.escape(text[pos:]))
    return "".join(out)


def _data_uri(path: Path, fallback: str) -> str:
    """A PNG as a ``data:`` URI (the relative link when the file is missing)."""
    if not path.is_file():
        return html.escape(fallback)
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


_NUMERIC = re.compile(r"^[-+]?\d[\d.]*( ± [\d.]+)?%?$")


def markdown_to_html(md: str, base: Path, title: str = "smartmocap demo") -> str:
    """The report's markdown (headings, paragraphs, lists, pipe tables, fenced code, images) as one
    self-contained HTML page; images under ``base`` are embedded."""
    lines, body, i = md.splitlines(), [], 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            body.append("<pre><code>" + html.escape("\n".join(lines[i + 1:j])) + "</code></pre>")
            i = j + 1
        elif m := re.match(r"^(#{1,6}) (.*)", line):
            n = len(m[1])
            body.append(f"<h{n}>{_inline(m[2], base)}</h{n}>")
            i += 1
        elif line.startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            head, rows = _cells(lines[i]), [_cells(r) for r in lines[i + 2:j]]
            cell = lambda c, tag: (f'<{tag} class="num">' if _NUMERIC.match(c) else f"<{tag}>") + _inline(c, base) \
                + f"</{tag}>"  # noqa: E731
            body.append("<table><thead><tr>" + "".join(cell(c, "th") for c in head) + "</tr></thead><tbody>"
                        + "".join("<tr>" + "".join(cell(c, "td") for c in r) + "</tr>" for r in rows)
                        + "</tbody></table>")
            i = j
        elif line.startswith("- "):
            j = i
            while j < len(lines) and lines[j].startswith("- "):
                j += 1
            body.append("<ul>" + "".join(f"<li>{_inline(x[2:], base)}</li>" for x in lines[i:j]) + "</ul>")
            i = j
        else:
            j = i
            while j < len(lines) and lines[j].strip() and not re.match(r"^(```|#{1,6} |\||- )", lines[j]):
                j += 1
            parts = [_inline(x.rstrip(), base) + ("<br>" if x.endswith("  ") else "") for x in lines[i:j]]
            tag = "div class=\"pics\"" if all(x.lstrip().startswith("![") for x in lines[i:j]) else "p"
            body.append(f"<{tag}>" + "\n".join(parts) + f"</{tag.split()[0]}>")
            i = j
    style = ("body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:1em 0;font-size:14px}"
             "th,td{border:1px solid #ccc;padding:4px 8px;text-align:left}td.num,th.num{text-align:right}"
             "th{background:#f2f2f2}pre{background:#f6f6f6;padding:.6em;overflow-x:auto}"
             ".pics{display:flex;flex-wrap:wrap;gap:8px}figure{margin:0;flex:1 1 30%;min-width:260px}"
             "figure img{width:100%;height:auto;border:1px solid #ddd}figcaption{font-size:12px;color:#555}")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def write_report(plan: Plan, scene, summary: dict, ev: dict, pictures: dict, timings: dict[str, float],
                 command: str) -> Path:
    """Step 5: ``report.md`` and ``report.html`` -> the path of report.md."""
    md = build_report(plan, scene, summary, ev, pictures, timings, command)
    path = plan.out / "report.md"
    path.write_text(md, encoding="utf-8")
    (plan.out / "report.html").write_text(markdown_to_html(md, plan.out), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
def run_demo(cfg: DemoConfig) -> Path:
    """Run the demo (module docstring) into ``cfg.out``; returns the output folder."""
    from smartmocap.body.model import load_body_model

    t_all = time.time()
    plan = plan_demo(cfg)
    command = equivalent_command(cfg)
    out = plan.out
    if out.is_dir():
        _clear(out)
    out.mkdir(parents=True, exist_ok=True)
    # stored without overwrite, so that --config demo_config.yaml never replaces a folder unasked
    config.dump(dataclasses.replace(cfg, overwrite=False), out / "demo_config.yaml",
                extra={"_demo": {"command": command, "smartmocap_version": __version__}})

    timings: dict[str, float] = {}
    t = time.time()
    scene = synthesize(plan.synth, cfg.progress)
    timings["synth"] = time.time() - t
    t = time.time()
    summary = fit_scene(plan.fit, scene.num_frames, float(plan.synth.fps), cfg.progress)
    timings["fit"] = time.time() - t
    body_model = load_body_model(plan.fit.body_model)
    t = time.time()
    ev = evaluate_scene(out, body_model, cfg.skip, cfg.progress)
    timings["evaluate"] = time.time() - t
    t = time.time()
    pictures = render_pictures(out, body_model, cfg)
    timings["render"] = time.time() - t
    timings["total (to the report)"] = time.time() - t_all
    write_report(plan, scene, summary, ev, pictures, timings, command)
    return out
