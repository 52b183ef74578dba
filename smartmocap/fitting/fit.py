"""``smartmocap fit``: the whole method on one sequence, stage by stage, results saved after each.

1. **Initialize** (``fitting/initialize.py``, ``fitting/init.py``): per-view estimates (keypoint
   regressor, or PARE where ``regressor/<camera>/`` holds it) placed in one ground-aligned world
   through the body they share; with two or more static cameras (``init.method: auto``) the
   cameras' relative poses come from multi-view geometry on the keypoints (``fitting/mvg.py``)
   and the views give the up direction and the body; with ``known_cameras``, the body is placed
   in the calibrated world.
2. **Chunks**: the sequence is cut into ``chunk_length``-frame chunks overlapping by
   ``chunk_overlap`` (``fitting/schedule.py``, ``fitting/chunks.py``); each chunk is moved into
   the ground frame of its own first frame (the paper: "treats the starting of each chunk as the
   origin") and ALL chunks are optimized together as one batched problem (``FitConfig.chunks``
   phases, ``fitting/stages.py``).
3. **Stitch** (``fitting/stitch.py``): ``stitch_len`` neighbouring chunks at a time are aligned
   by the ground-plane transform of their overlaps' joints and their static cameras' centres and
   merged (a static camera seen by several chunks becomes one pose: chordal mean and median
   centre), then optimized (``FitConfig.stitched``), until one sequence remains.
4. **Final**: the whole sequence (``FitConfig.final``).

Outputs in ``out`` (``fitting/run.py``): ``config.yaml`` (resolved), ``stages/<k>_<name>.npz``
(result schema after every stage), ``result.npz``, ``summary.json`` (per-stage energies,
timings, initializer, rollbacks). The world of the result is the ground frame of the first frame
(docs/FORMATS.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

import torch

from smartmocap.errors import InputError
from smartmocap.eval.metrics import keypoint_residuals
from smartmocap.fitting.config import FitConfig, StageConfig
from smartmocap.fitting.data import FitData
from smartmocap.fitting.ground import label_state, level_state
from smartmocap.fitting.initialize import held_static_cameras, initialize
from smartmocap.fitting.inputs import FitInputs, load_inputs
from smartmocap.fitting.output import sequence_result
from smartmocap.fitting.problem import EnergyContext
from smartmocap.fitting.resolve import resolve_cameras, set_aside_cameras
from smartmocap.fitting.run import FitRun, StageDone, StageEvent
from smartmocap.fitting.schedule import PRIOR_FPS, FitPlan, plan, prior_frame_step, prior_rows, stage_names
from smartmocap.fitting.smoothing import smooth_joints
from smartmocap.fitting.stages import optimize
from smartmocap.fitting.state import State
from smartmocap.fitting.stitch import split_state, stitch_groups, to_chunk_worlds
from smartmocap.fitting.swaps import fix_swaps

__all__ = ["PRIOR_FPS", "StageEvent", "fit", "prior_frame_step", "prior_rows", "stage_names"]


def fit(cfg: FitConfig, on_stage: Callable[[StageEvent], None] | None = None) -> Path:
    """Fit ``cfg.sequence`` into ``cfg.out`` (module docstring); returns the output folder.
    ``on_stage`` gets a :class:`StageEvent` after each stage is done (or loaded on resume)."""
    cfg.validate()
    run = FitRun(cfg, on_stage)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(None, f"device {cfg.device!r} requested but CUDA is not available")
    device = torch.device(cfg.device)
    inputs = load_inputs(cfg)
    schedule = plan(cfg, inputs.data.num_frames, inputs.ctx.frame_step)
    data, ctx = inputs.data.to(device), inputs.ctx.to(device)  # ctx in place: the body model and priors too
    run.open(inputs.data, ctx.frame_step, inputs.dropped, len(schedule.names),
             partial(sequence_result, data=data, ctx=ctx), device)
    # 1 initialization (on the CPU data), then everything on the device
    state = run.stage(0, "init", partial(_init_stage, cfg, inputs, device))
    hold = held_static_cameras(cfg, run.init_info.get("method"))
    run.summary["init"] = run.init_info
    run.summary["held_static_cameras"] = hold  # static cameras from multi-view geometry (init.mvg_hold)
    # 2 chunks, batched
    state = run.stage(1, "chunks", partial(_chunk_stage, state, schedule, data, ctx, cfg, hold["chunks"]))
    # 3 hierarchical stitching
    for level, groups in enumerate(schedule.stitch_levels, 1):
        state = run.stage(1 + level, f"stitch{level}",
                          partial(_stitch_stage, state, groups, data, ctx, cfg, f"stitch{level}", hold["stitched"]))
    # 4 final, on the level of the whole sequence's contacts, with the detections' left/right swaps undone
    # and the cameras that disagree with the body set aside
    data, run.summary["swaps"] = fix_swaps(state, data, ctx, cfg.swaps)
    state, resolved = resolve_cameras(state, data, ctx, cfg.resolve, cfg.init.mvg, cfg.seed)
    data, run.summary["cameras_set_aside"] = set_aside_cameras(data, resolved, cfg.resolve)
    state = run.stage(len(schedule.names) - 1, "final",
                      partial(_final_stage, state, data, ctx, cfg, hold["final"], resolved))
    run.summary["ground"] = run.init_info.pop("final_ground", None)  # the result's levelling
    run.summary["smoothing"] = run.init_info.pop("final_smoothing", None)
    run.summary["cameras_resolved"] = run.init_info.pop("final_resolve", None)
    result = sequence_result(state, data, ctx)
    contacts = label_state(state, ctx, cfg.ground)[0, :data.num_frames]
    result["contacts"] = contacts.cpu().numpy()
    run.summary["residual_px"] = keypoint_residuals(result, inputs.seq.keypoint_format.names)
    rows = prior_rows(data.num_frames, ctx.frame_step) if cfg.output_rows == "prior" else None
    if rows is not None:
        result = sequence_result(state, data, ctx, rows=rows)
        result["contacts"] = contacts[rows.round().long().clamp(0, data.num_frames - 1)].cpu().numpy()
    return run.finish(result)


def _init_stage(cfg: FitConfig, inputs: FitInputs, device) -> StageDone:
    """Stage 1 on the CPU data; the state moved to ``device`` and levelled on its contacts."""
    state, info = initialize(cfg, inputs.seq, inputs.data, inputs.body_model, inputs.pose_prior, inputs.motion_prior)
    state, info["ground"] = level_state(state.to(device), inputs.ctx, cfg.ground)  # inputs.ctx is on the device
    return StageDone(state, info=info)


def _final_stage(state: State, data: FitData, ctx: EnergyContext, cfg: FitConfig, hold: str, resolved: dict
                 ) -> StageDone:
    """The whole sequence (its cameras just re-solved against the body: ``resolved``, the
    re-solve's info) levelled on its contacts, optimized (``cfg.final``) with the cameras re-solved
    again between further rounds (``cfg.resolve.rounds``; ``info["final_resolve"]``), fitted to its
    own joints smoothed (``cfg.smooth``, ``fitting/smoothing.py``; ``info["final_smoothing"]``) and
    levelled again on the contacts of its final motion (the result's world; ``info["final_ground"]``)."""
    state, _ = level_state(state, ctx, cfg.ground)
    info = {}
    rounds = [resolved.get("cameras")]
    state, reports = optimize(state, data, ctx, cfg.final, "final", cfg, hold)
    for _ in range(1, cfg.resolve.rounds if cfg.resolve.enabled else 1):  # alternated: cameras, then the body
        state, last = resolve_cameras(state, data, ctx, cfg.resolve, cfg.init.mvg, cfg.seed)
        rounds.append(last.get("cameras"))
        state, more = optimize(state, data, ctx, replace(cfg.final, phases=cfg.final.phases[-1:]), "final", cfg, hold)
        reports += more
    info["final_resolve"] = {**resolved, "cameras": rounds[-1], "moves": [
        {n: {k: c[k] for k in ("chosen", "moved_cm", "turned_deg") if k in c} for n, c in r.items()} for r in rounds if r]}
    if cfg.smoothing.enabled and cfg.smooth.phases:
        with torch.no_grad():
            joints = state.problem(data.moving, data.K).posed(ctx, soles=False)["joints"]  # (1, T, 22, 3)
        target, info["final_smoothing"] = smooth_joints(joints[0].cpu().numpy(), float(ctx.fps), cfg.smoothing)
        target_t = torch.as_tensor(target, dtype=joints.dtype, device=joints.device)[None]
        state, more = optimize(state, data, ctx, cfg.smooth, "smooth", cfg, hold, joint_target=target_t)
        reports += more
    state, info["final_ground"] = level_state(state, ctx, cfg.ground)
    return StageDone(state, reports, info=info)


def _optimize_stage(state: State, data: FitData, ctx: EnergyContext, stage_cfg: StageConfig, stage: str,
                    cfg: FitConfig, hold: str) -> StageDone:
    """``state`` optimized with the phases of ``stage_cfg`` (:func:`smartmocap.fitting.stages.optimize`)."""
    return StageDone(*optimize(state, data, ctx, stage_cfg, stage, cfg, hold))


def _chunk_stage(state: State, schedule: FitPlan, data: FitData, ctx: EnergyContext, cfg: FitConfig, hold: str
                 ) -> StageDone:
    """The initial state cut into the schedule's chunks, each in its own ground frame, optimized together."""
    chunks = to_chunk_worlds(split_state(state, schedule.chunk_starts, schedule.chunk_length), ctx.body_model)
    return _optimize_stage(chunks, data, ctx, cfg.chunks, "chunks", cfg, hold)


def _stitch_stage(state: State, groups: list[list[int]], data: FitData, ctx: EnergyContext, cfg: FitConfig,
                  stage: str, hold: str) -> StageDone:
    """One stitching level: the groups merged, then optimized (``cfg.stitched``) unless one is left."""
    merged = stitch_groups(state, groups, data.moving, ctx.body_model, ctx.pose_prior)
    if len(groups) == 1:
        return StageDone(merged)
    return _optimize_stage(merged, data, ctx, cfg.stitched, stage, cfg, hold)
