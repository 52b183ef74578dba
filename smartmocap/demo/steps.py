"""The demo's first three steps, each with a progress bar: the scene, the fit, the evaluation.

- :func:`synthesize`: the scene (``smartmocap synth``'s folder) -> its ``SceneSummary``;
- :func:`fit_scene`: the fit (``smartmocap fit``'s folder) -> its summary.json; the bar counts the
  fitter's stages (``fitting.fit.stage_names``), advanced by its ``on_stage`` callback;
- :func:`evaluate_scene`: the paper's metrics and the reprojection residuals, written as
  ``metrics.md`` (``smartmocap evaluate``'s table) and ``metrics.json``.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from smartmocap.eval import metrics as M
from smartmocap.eval.tables import render_truth
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.fit import StageEvent, fit, stage_names
from smartmocap.io.formats import get_format
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SceneSummary, SynthConfig, make_scene


@contextlib.contextmanager
def progress_bar(desc: str, total: int | None, enabled: bool, unit: str = "step"):
    """A tqdm bar for one step (closed on exit; silent when not ``enabled``)."""
    bar = tqdm(total=total, desc=desc, unit=unit, leave=True, disable=not enabled, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()


def synthesize(synth_cfg: SynthConfig, progress: bool = True) -> SceneSummary:
    """Step 1: the scene (``SynthConfig``) -> ``SceneSummary``."""
    with progress_bar("1/4 synth", 1, progress) as bar:
        summary = make_scene(synth_cfg, progress=progress)
        bar.update(1)
    return summary


def fit_scene(fit_cfg: FitConfig, num_frames: int, fps: float, progress: bool = True) -> dict[str, Any]:
    """Step 2: the fit (``FitConfig``) of ``num_frames`` at ``fps`` -> its summary.json as a dict."""
    out = Path(fit_cfg.out)
    with progress_bar("2/4 fit", len(stage_names(fit_cfg, num_frames, fps)), progress, unit="stage") as bar:
        def on_stage(event: StageEvent) -> None:
            bar.update(1)
            bar.set_postfix_str(f"done: {event.name}")

        fit(fit_cfg, on_stage=on_stage)
    return json.loads((out / "summary.json").read_text())


def _observations(est: dict, gt: dict) -> np.ndarray:
    """The detections ``(C, T, K, 3)`` of the result's cameras and frames (the result's own, else the truth's)."""
    if "kp2d_obs" in est:
        return np.asarray(est["kp2d_obs"])
    names = [str(n) for n in np.asarray(gt["camera_names"]).tolist()]
    cams = [names.index(str(n)) for n in np.asarray(est["camera_names"]).tolist()]
    where = {int(f): i for i, f in enumerate(np.asarray(gt["frame_ids"]))}
    return np.asarray(gt["kp2d_obs"])[cams][:, [where[int(f)] for f in est["frame_ids"]]]


def evaluate_scene(out: Path, body_model, skip: int, progress: bool = True) -> dict[str, Any]:
    """Step 3: the fit against the truth -> ``{"truth": evaluate(...), "residuals": evaluate_fit(...)}``;
    writes ``metrics.md`` (the ``smartmocap evaluate`` table) and ``metrics.json``."""
    rp, tp = out / "fit" / "result.npz", out / "scene" / "gt.npz"
    with progress_bar("3/4 evaluate", 3, progress) as bar:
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
