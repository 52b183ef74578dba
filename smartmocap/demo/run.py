"""``smartmocap demo``'s run: plan, then the five steps in order, timed."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from smartmocap import __version__, config
from smartmocap.body.model import load_body_model
from smartmocap.demo.pictures import render_pictures
from smartmocap.demo.plan import DemoConfig, clear_outputs, equivalent_command, plan_demo
from smartmocap.demo.report import write_report
from smartmocap.demo.steps import evaluate_scene, fit_scene, synthesize


def run_demo(cfg: DemoConfig) -> Path:
    """Run the demo (``smartmocap.demo``'s docstring) into ``cfg.out``; returns the output folder."""
    t_all = time.time()
    plan = plan_demo(cfg)
    command = equivalent_command(cfg)
    out = plan.out
    if out.is_dir():
        clear_outputs(out)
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
