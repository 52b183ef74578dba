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

import numpy as np
import torch

from smartmocap.errors import InputError
from smartmocap.eval.metrics import keypoint_residuals
from smartmocap.fitting.config import FitConfig, StageConfig, parse_frames
from smartmocap.fitting.data import FitData
from smartmocap.fitting.ground import label_state, level_state
from smartmocap.fitting.initialize import held_static_cameras, initialize
from smartmocap.fitting.inputs import FitInputs, load_inputs
from smartmocap.fitting.output import poses_at_rows, sequence_result
from smartmocap.fitting.problem import EnergyContext
from smartmocap.fitting.resolve import resolve_cameras, set_aside_cameras
from smartmocap.fitting.run import FitRun, StageDone, StageEvent
from smartmocap.fitting.schedule import PRIOR_FPS, FitPlan, plan, prior_frame_step, prior_rows, stage_names
from smartmocap.fitting.smoothing import smooth_joints, smooth_state
from smartmocap.fitting.stages import optimize
from smartmocap.fitting.state import State
from smartmocap.fitting.stitch import split_state, stitch_groups, to_chunk_worlds
from smartmocap.fitting.swaps import fix_swaps
from smartmocap.fitting.sync import refine_offsets, resample_sequence

__all__ = ["PRIOR_FPS", "StageEvent", "fit", "prior_frame_step", "prior_rows", "stage_names"]


def fit(cfg: FitConfig, on_stage: Callable[[StageEvent], None] | None = None, sequence=None) -> Path:
    """Fit ``cfg.sequence`` into ``cfg.out`` (module docstring); returns the output folder.
    ``on_stage`` gets a :class:`StageEvent` after each stage is done (or loaded on resume);
    ``sequence``: the sequence already loaded (``io/sequence.py`` Sequence; one person of several)."""
    cfg.validate()
    run = FitRun(cfg, on_stage)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(None, f"device {cfg.device!r} requested but CUDA is not available")
    device = torch.device(cfg.device)
    inputs = load_inputs(cfg, sequence)
    schedule = plan(cfg, inputs.data.num_frames, inputs.ctx.frame_step)
    data, ctx = inputs.data.to(device), inputs.ctx.to(device)  # ctx in place: the body model and priors too
    run.open(inputs.data, ctx.frame_step, inputs.dropped, len(schedule.names),
             partial(sequence_result, data=data, ctx=ctx), device)
    # 1 initialization (on the CPU data), then everything on the device
    state = run.stage(0, "init", partial(_init_stage, cfg, inputs, device))
    hold = held_static_cameras(cfg, run.init_info.get("method"))
    run.summary["sync"] = inputs.sync_report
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
    if inputs.sync_free is not None and inputs.sync_free.any() and cfg.init.sync_refine:
        data, run.summary["sync_refined"] = _resync(state, data, ctx, inputs, cfg)
    data, run.summary["swaps"] = fix_swaps(state, data, ctx, cfg.swaps)
    state, resolved = resolve_cameras(state, data, ctx, cfg.resolve, cfg.init.mvg, cfg.seed)
    data, run.summary["cameras_set_aside"] = set_aside_cameras(data, resolved, cfg.resolve)
    time_free = _time_free(inputs, data, cfg)
    shifted = None if time_free is None else torch.ones_like(time_free)  # every camera's clock shifts (module docstring)
    state = run.stage(len(schedule.names) - 1, "final",
                      partial(_final_stage, state, data, ctx, cfg, hold["final"], resolved, shifted))
    if state.time_shift is not None:  # the clocks refined in the final stage: the data resampled on them
        data, moved = _fold_time_shift(state, data, inputs, cfg, time_free)
        run.summary.setdefault("sync_refined", {})["final_shift_frames"] = moved
        step = float(data.frame_ids[1] - data.frame_ids[0]) if data.num_frames > 1 else 1.0
        state = _retime(replace(state, time_shift=None), moved["body_lag"] / step)
        # the resampled detections' swaps undone again (posed from pose_z: without the smooth
        # phase's pose_res rotations, millimetres that do not decide a left/right swap)
        data, _ = fix_swaps(state, data, ctx, cfg.swaps)
    run.summary["ground"] = run.init_info.pop("final_ground", None)  # the result's levelling
    run.summary["smoothing"] = run.init_info.pop("final_smoothing", None)
    run.summary["cameras_resolved"] = run.init_info.pop("final_resolve", None)
    result = sequence_result(state, data, ctx)
    contacts = label_state(state, ctx, cfg.ground)[0, :data.num_frames]
    result["contacts"] = contacts.cpu().numpy()
    run.summary["residual_px"] = keypoint_residuals(result, inputs.seq.keypoint_format.names)
    if data.K_auto is not None and bool(data.K_auto.any()):  # focal lengths guessed from the image size
        run.summary["focal_px"] = {n: {"guess": round(float(data.K[c, 0, 0]), 2), "found": round(float(result["K"][c, 0, 0]), 2)}
                                   for c, n in enumerate(data.camera_names) if bool(data.K_auto[c])}
    clock = _camera_clocks(inputs, data.camera_names)
    run.summary["sync"]["time_offset_s"] = {n: round(float(v), 4) for n, v in zip(data.camera_names, clock[0])}
    rows = prior_rows(data.num_frames, ctx.frame_step) if cfg.output_rows == "prior" else None
    if rows is not None:
        result = sequence_result(state, data, ctx, rows=rows)
        result["contacts"] = contacts[rows.round().long().clamp(0, data.num_frames - 1)].cpu().numpy()
    result["time_offset_s"], result["camera_fps"] = clock
    return run.finish(result)


def _camera_clocks(inputs: FitInputs, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``time_offset_s (C,)``, ``camera_fps (C,)`` of the fitted cameras ``names``."""
    seq = inputs.raw_seq if inputs.raw_seq is not None else inputs.seq
    idx = [seq.camera_names.index(n) for n in names]
    if inputs.clocks is None:
        return np.zeros(len(names)), np.full(len(names), float(inputs.seq.fps))
    return inputs.clocks.time_offset_s[idx].astype(np.float32), inputs.clocks.fps[idx].astype(np.float32)


def _time_free(inputs: FitInputs, data: FitData, cfg: FitConfig) -> torch.Tensor | None:
    """``(C,)`` bool over the fitted cameras: clocks refined in the final stage (estimated ones,
    ``init.sync_refine``); None when there are none."""
    if inputs.sync_free is None or not inputs.sync_free.any() or not cfg.init.sync_refine:
        return None
    names = inputs.raw_seq.camera_names
    free = torch.as_tensor([bool(inputs.sync_free[names.index(n)]) for n in data.camera_names])
    return free.to(data.K.device) if free.any() else None


def _fold_time_shift(state: State, data: FitData, inputs: FitInputs, cfg: FitConfig, free: torch.Tensor
                     ) -> tuple[FitData, dict]:
    """The final stage's clock shifts (frames) of the ``free (C,)`` cameras, relative to the median
    shift of the others (the body's own lag: every camera's clock shifts in the final stage, so
    that a body fitted to cameras at biased offsets can lag as a whole), added to
    ``inputs.clocks``, and the fit data resampled on them (what the result's residuals are
    measured against); returns the data and the shifts by camera."""
    shift = state.time_shift[0].detach().cpu().double().numpy()  # (C,) frames of the fitted axis
    fixed = ~free.cpu().numpy()
    lag = float(np.median(shift[fixed])) if fixed.any() else 0.0
    shift = np.where(free.cpu().numpy(), shift - lag, 0.0)
    step = float(data.frame_ids[1] - data.frame_ids[0]) if data.num_frames > 1 else 1.0
    off = inputs.clocks.time_offset_s.copy()
    names = inputs.raw_seq.camera_names
    for d, n in enumerate(data.camera_names):
        off[names.index(n)] += shift[d] * step / float(inputs.clocks.fps[0])
    inputs.clocks = replace(inputs.clocks, time_offset_s=off)
    moved = {n: round(float(v * step), 3) for n, v in zip(data.camera_names, shift)}
    moved["body_lag"] = round(lag * step, 3)
    new = _resampled(data, inputs, cfg)
    used = (data.conf.reshape(data.num_cameras, -1) > 0).any(-1)  # cameras set aside stay without detections
    return replace(new, conf=new.conf * used[:, None, None].to(new.conf.dtype)), moved


def _resampled(data: FitData, inputs: FitInputs, cfg: FitConfig) -> FitData:
    """``data`` with its detections taken again from the sequence as read, on ``inputs.clocks``."""
    seq = resample_sequence(inputs.raw_seq, inputs.clocks, axis=inputs.seq.frame_ids)
    new = FitData.from_sequence(seq, cameras=data.camera_names, frames=parse_frames(cfg.frames) if cfg.frames else None)
    return replace(data, kp2d=new.kp2d.to(data.kp2d), conf=new.conf.to(data.conf))


def _retime(state: State, lag: float) -> State:
    """A one-problem state's body and moving cameras sampled at ``t + lag`` (frames) for every
    frame ``t`` (clamped to the ends): the body on the clock of the cameras it was fitted to when
    those see it ``lag`` frames late (``output.poses_at_rows``; pose latents linearly)."""
    if abs(lag) < 1e-3:
        return state
    L = state.transl.shape[1]
    rows = (torch.arange(L, dtype=state.transl.dtype, device=state.transl.device) + lag).clamp(0, L - 1)
    go, bp, tr, R, t = poses_at_rows(state.global_orient[0], state.body_pose[0], state.transl[0], state.R_w2c[0],
                                     state.t_w2c[0], rows)
    i0 = rows.floor().long().clamp(max=L - 1)
    a = (rows - i0.to(rows.dtype))[:, None]
    z = state.pose_z[0]
    z = z[i0] * (1 - a) + z[(i0 + 1).clamp(max=L - 1)] * a
    return replace(state, global_orient=go[None], body_pose=bp[None], transl=tr[None], pose_z=z[None],
                   R_w2c=R[None], t_w2c=t[None])


def _resync(state: State, data: FitData, ctx: EnergyContext, inputs: FitInputs, cfg: FitConfig,
            passes: int = 3) -> tuple[FitData, dict]:
    """The estimated time offsets refined against the stitched body (``fitting/sync.py``
    ``refine_offsets``; again while one lands at the edge of its search, up to ``passes`` times),
    the sequence resampled on them and the fit data rebuilt (``inputs.clocks`` updated)."""
    T = data.num_frames
    with torch.no_grad():
        kp3d = state.problem(data.moving, data.K).posed(ctx, soles=False)["kp3d"][0, :T].double().cpu()
    K = data.K.double().cpu().clone()
    if state.log_focal is not None:
        K[:, :2, :2] *= torch.exp(state.log_focal[0].double().cpu())[:, None, None]
    R, t = state.R_w2c[0, :, :T].double().cpu(), state.t_w2c[0, :, :T].double().cpu()
    moves: dict[str, list[float]] = {}
    for _ in range(passes):
        off, info = refine_offsets(kp3d, data.frame_ids.cpu().numpy(), data.camera_names, R, t, K,
                                   data.dist.double().cpu(), ctx.keypoint_valid.cpu(), inputs.raw_seq, inputs.clocks,
                                   inputs.sync_free)
        inputs.clocks = replace(inputs.clocks, time_offset_s=off)
        for n, i in info.items():
            moves.setdefault(n, []).append(i["moved_frames"])
        if not any(i["at_edge"] for i in info.values()):
            break
    offsets = {n: round(float(v), 4) for n, v in zip(inputs.raw_seq.camera_names, inputs.clocks.time_offset_s)}
    return _resampled(data, inputs, cfg), {"moved_frames": moves, "time_offset_s": offsets}


def _init_stage(cfg: FitConfig, inputs: FitInputs, device) -> StageDone:
    """Stage 1 on the CPU data; the state moved to ``device`` and levelled on its contacts."""
    state, info = initialize(cfg, inputs.seq, inputs.data, inputs.body_model, inputs.pose_prior, inputs.motion_prior)
    state, info["ground"] = level_state(state.to(device), inputs.ctx, cfg.ground)  # inputs.ctx is on the device
    return StageDone(state, info=info)


def _final_stage(state: State, data: FitData, ctx: EnergyContext, cfg: FitConfig, hold: str, resolved: dict,
                 time_free: torch.Tensor | None = None) -> StageDone:
    """The whole sequence (its cameras just re-solved against the body: ``resolved``, the
    re-solve's info) levelled on its contacts, optimized (``cfg.final``) with the cameras re-solved
    again between further rounds (``cfg.resolve.rounds``; ``info["final_resolve"]``), fitted to its
    own joints smoothed (``cfg.smooth``, ``fitting/smoothing.py``; ``info["final_smoothing"]``; from its
    parameters smoothed, ``smoothing.smooth_start``) and
    levelled again on the contacts of its final motion (the result's world; ``info["final_ground"]``).
    ``time_free (C,)``: those cameras' clock shifts are optimized with the cameras (``fitting/sync.py``;
    the fit shifts every camera's and keeps the differences, ``_fold_time_shift``)."""
    state, _ = level_state(state, ctx, cfg.ground)
    info = {}
    rounds = [resolved.get("cameras")]
    state, reports = optimize(state, data, ctx, cfg.final, "final", cfg, hold, time_free=time_free)
    for _ in range(1, cfg.resolve.rounds if cfg.resolve.enabled else 1):  # alternated: cameras, then the body
        state, last = resolve_cameras(state, data, ctx, cfg.resolve, cfg.init.mvg, cfg.seed)
        rounds.append(last.get("cameras"))
        state, more = optimize(state, data, ctx, replace(cfg.final, phases=cfg.final.phases[-1:]), "final", cfg, hold,
                               time_free=time_free)
        reports += more
    info["final_resolve"] = {**resolved, "cameras": rounds[-1], "moves": [
        {n: {k: c[k] for k in ("chosen", "moved_cm", "turned_deg") if k in c} for n, c in r.items()} for r in rounds if r]}
    if cfg.smoothing.enabled and cfg.smooth.phases:
        with torch.no_grad():
            joints = state.problem(data.moving, data.K).posed(ctx, soles=False)["joints"]  # (1, T, 22, 3)
        joints_np = joints[0].cpu().numpy()
        contacts = label_state(state, ctx, cfg.ground)[0, :joints_np.shape[0]].cpu().numpy()
        target, info["final_smoothing"] = smooth_joints(joints_np, float(ctx.fps), cfg.smoothing, contacts)
        target_t = torch.as_tensor(target, dtype=joints.dtype, device=joints.device)[None]
        if cfg.smoothing.smooth_start:  # the fit starts from a smooth body (fitting/smoothing.py)
            state = smooth_state(state, joints_np, float(ctx.fps), cfg.smoothing)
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
