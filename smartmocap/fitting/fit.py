"""``smartmocap fit``: the whole method on one sequence, stage by stage, results saved after each.

1. **Initialize** (``fitting/init.py``): per-view estimates (keypoint regressor, or PARE where
   ``regressor/<camera>/`` holds it) placed in one ground-aligned world through the body they
   share; with two or more static cameras (``init.method: auto``) the cameras' relative poses come
   from multi-view geometry on the keypoints (``fitting/mvg.py``) and the views give the up
   direction and the body; with ``known_cameras``, the body is placed in the calibrated world.
2. **Chunks**: the sequence is cut into ``chunk_length``-frame chunks overlapping by
   ``chunk_overlap`` (``fitting/chunks.py``); each chunk is moved into the ground frame of its
   own first frame (the paper: "treats the starting of each chunk as the origin") and ALL chunks
   are optimized together as one batched problem (``FitConfig.chunks`` phases).
3. **Stitch**: ``stitch_len`` neighbouring chunks at a time are aligned by the ground-plane
   transform of their overlaps' joints and their static cameras' centres and merged (a static camera seen by several chunks becomes one
   pose: chordal mean and median centre), then optimized (``FitConfig.stitched``), until one
   sequence remains.
4. **Final**: the whole sequence (``FitConfig.final``).

Outputs in ``out``: ``config.yaml`` (resolved), ``stages/<k>_<name>.npz`` (result schema after
every stage), ``result.npz``, ``summary.json`` (per-stage energies, timings, initializer,
rollbacks). The world of the result is the ground frame of the first frame (docs/FORMATS.md).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from smartmocap import __version__, config
from smartmocap.errors import InputError
from smartmocap.fitting import chunks as ch
from smartmocap.fitting.config import FitConfig, StageConfig, parse_frames
from smartmocap.fitting.data import FitData
from smartmocap.fitting.output import make_result, save_stage
from smartmocap.fitting.problem import BodyParams, EnergyContext, FitProblem, make_context
from smartmocap.fitting.rig import CameraRig
from smartmocap.fitting.stages import run_stage
from smartmocap.geometry.canonical import canonical_transform

STAGE_FILES = ("result.npz", "summary.json")


@dataclass
class State:
    """One or more problems' variables in plain tensors (between stages)."""

    global_orient: torch.Tensor  # (N, L, 3, 3)
    body_pose: torch.Tensor  # (N, L, 21, 3, 3)
    pose_z: torch.Tensor  # (N, L, Z)
    transl: torch.Tensor  # (N, L, 3)
    betas: torch.Tensor  # (N, 10)
    R_w2c: torch.Tensor  # (N, C, L, 3, 3)
    t_w2c: torch.Tensor  # (N, C, L, 3)
    starts: list[int] = field(default_factory=list)
    """First frame of each problem on the sequence's frame axis."""
    lengths: list[int] = field(default_factory=list)
    """Real frames of each problem (the rest of L is padding)."""
    log_focal: torch.Tensor | None = None
    """(N, C) log of each camera's focal scale with ``refine_focal`` (None: the given intrinsics)."""


def _load_priors(cfg: FitConfig, device):
    from smartmocap.priors import load_default_motion_prior, load_default_pose_prior
    from smartmocap.priors.motion_vae import MotionVAE
    from smartmocap.priors.pose_vae import PoseVAE

    mp = MotionVAE.load(cfg.motion_prior) if cfg.motion_prior else load_default_motion_prior()
    pp = PoseVAE.load(cfg.pose_prior) if cfg.pose_prior else load_default_pose_prior()
    for m in (mp, pp):
        m.eval().to(device)
        for p in m.parameters():
            p.requires_grad_(False)
    return mp, pp


def _state_from_problem(problem: FitProblem, ctx: EnergyContext, starts, lengths) -> State:
    with torch.no_grad():
        p = problem.body.decode(ctx.pose_prior)
        R, t = problem.rig()
    return State(p["global_orient"].detach().clone(), p["body_pose"].detach().clone(),
                 problem.body.pose_z.detach().clone(), p["transl"].detach().clone(), p["betas"].detach().clone(),
                 R.detach().clone(), t.detach().clone(), list(starts), list(lengths),
                 None if problem.rig.log_focal is None else problem.rig.log_focal.detach().clone())


def _problem(state: State, data_moving: torch.Tensor, K: torch.Tensor, refine_focal: bool = False) -> FitProblem:
    body = BodyParams(state.transl, state.global_orient, state.pose_z, state.betas)
    rig = CameraRig(data_moving, state.R_w2c, state.t_w2c, K, refine_focal=refine_focal)
    if refine_focal and state.log_focal is not None:
        with torch.no_grad():
            rig.log_focal.copy_(state.log_focal)
    return FitProblem(body, rig)


def _rest_pelvis(body_model, betas: torch.Tensor) -> torch.Tensor:
    return body_model.rest_joints(betas.to(body_model.v_template.dtype))[..., 0, :].to(betas.dtype)


def _to_chunk_worlds(state: State, body_model) -> State:
    """Move each problem into the ground frame of its own first frame (cameras follow)."""
    pr = _rest_pelvis(body_model, state.betas)  # (N, 3)
    R, t = canonical_transform(state.global_orient[:, 0], state.transl[:, 0] + pr)
    motion = ch.ChunkMotion(state.transl, state.global_orient, state.body_pose,
                            torch.zeros(state.transl.shape[:2] + (1, 3), dtype=state.transl.dtype), state.betas)
    m = ch.transform_motion(motion, R, t, pr)
    Rc, tc = ch.transform_extrinsics(R, t, state.R_w2c, state.t_w2c)
    return State(m.global_orient, state.body_pose, state.pose_z, m.transl, state.betas, Rc, tc, state.starts, state.lengths,
                 state.log_focal)


def _split_state(seq_state: State, starts: list[int], L: int) -> State:
    """Cut a one-problem state over T frames into N chunks of L frames."""
    s = seq_state

    def cut(x: torch.Tensor, time_dim: int) -> torch.Tensor:
        x = x[0].movedim(time_dim - 1, 0)  # time first
        return ch.split(x, starts, L).movedim(1, time_dim)

    return State(cut(s.global_orient, 1), cut(s.body_pose, 1), cut(s.pose_z, 1), cut(s.transl, 1),
                 s.betas.expand(len(starts), -1).clone(), cut(s.R_w2c, 2), cut(s.t_w2c, 2), list(starts), [L] * len(starts),
                 None if s.log_focal is None else s.log_focal.expand(len(starts), -1).clone())


def _merge_group(state: State, idx: list[int], moving: torch.Tensor, body_model, pose_vae,
                 seen: torch.Tensor | None = None) -> tuple[State, int, int]:
    """Stitch problems ``idx`` of ``state`` into one (module docstring, step 3): ``(state N=1, first, length)``.

    Neighbours are aligned by their overlap's joints and their static camera centres (each weighted
    by ``seen (N, C)``, the fraction of the problem's frames in which the camera sees the person)."""
    with torch.no_grad():
        sub_len = [state.lengths[i] for i in idx]
        motions = []
        for i, n in zip(idx, sub_len):
            joints = body_model(torch.zeros_like(state.betas[i])[None], state.global_orient[i, :n], state.body_pose[i, :n],
                                state.transl[i, :n], return_vertices=False).joints[:, :22]
            motions.append(ch.ChunkMotion(state.transl[i:i + 1, :n], state.global_orient[i:i + 1, :n],
                                          state.body_pose[i:i + 1, :n], joints[None].to(state.transl.dtype),
                                          state.betas[i:i + 1]))
        starts = [state.starts[i] for i in idx]
        pr = _rest_pelvis(body_model, state.betas[idx])
        st = ~moving
        anchors = anchor_w = None
        if bool(st.any()):  # static camera centres: the same point in every chunk's world
            R0, t0 = state.R_w2c[idx][:, st, 0], state.t_w2c[idx][:, st, 0]  # (G, Cs, 3, 3), (G, Cs, 3)
            anchors = -(R0.transpose(-1, -2) @ t0[..., None])[..., 0]
            anchor_w = None if seen is None else seen[idx][:, st].to(anchors.dtype)
        merged, R, t = ch.stitch(motions, starts, None, pr, anchors=anchors, anchor_weights=anchor_w)
        span = merged.length
        rel = [s - starts[0] for s in starts]
        # cameras of each chunk into the group's world
        Rs, ts = [], []
        for k, (i, n) in enumerate(zip(idx, sub_len)):
            Rc, tc = ch.transform_extrinsics(R[k], t[k], state.R_w2c[i, :, :n], state.t_w2c[i, :, :n])
            Rs.append(Rc.transpose(0, 1))  # (n, C, 3, 3) time first
            ts.append(tc.transpose(0, 1))
        R_m = ch.merge_rotations(Rs, rel, span).transpose(0, 1)  # (C, span, 3, 3)
        centers = [-(r.transpose(-1, -2) @ tt[..., None])[..., 0] for r, tt in zip(Rs, ts)]
        c_m = ch.merge(centers, rel, span).transpose(0, 1)  # (C, span, 3)
        # static cameras: one pose over the group
        from smartmocap.fitting.rig import average_rotations, median_centers

        if bool(st.any()):
            R_static = average_rotations(R_m[st])  # (Cs, 3, 3)
            c_static = median_centers(c_m[st])  # (Cs, 3)
            R_m[st] = R_static[:, None].expand(-1, span, -1, -1)
            c_m[st] = c_static[:, None].expand(-1, span, -1)
        t_m = -(R_m @ c_m[..., None])[..., 0]
        z = pose_vae.mu(_to_axis_angle(merged.body_pose[0]))[None]
    lf = None if state.log_focal is None else state.log_focal[idx].mean(0, keepdim=True)
    out = State(merged.global_orient, merged.body_pose, z, merged.transl, merged.betas, R_m[None], t_m[None],
                [starts[0]], [span], lf)
    return out, starts[0], span


def _to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    from smartmocap.geometry.rotations import matrix_to_axis_angle

    return matrix_to_axis_angle(R)


def _pad_states(states: list[State]) -> State:
    """Stack one-problem states of different lengths, repeating each one's last frame up to the longest."""
    L = max(s.lengths[0] for s in states)

    def pad(x: torch.Tensor, time_dim: int) -> torch.Tensor:
        n = x.shape[time_dim]
        if n == L:
            return x
        last = x.narrow(time_dim, n - 1, 1)
        reps = [1] * x.dim()
        reps[time_dim] = L - n
        return torch.cat([x, last.repeat(reps)], time_dim)

    cat = lambda name, d: torch.cat([pad(getattr(s, name), d) for s in states])  # noqa: E731
    return State(cat("global_orient", 1), cat("body_pose", 1), cat("pose_z", 1), cat("transl", 1),
                 torch.cat([s.betas for s in states]), cat("R_w2c", 2), cat("t_w2c", 2),
                 [s.starts[0] for s in states], [s.lengths[0] for s in states],
                 None if states[0].log_focal is None else torch.cat([s.log_focal for s in states]))


def _sequence_result(state: State, data: FitData, ctx: EnergyContext, rows: torch.Tensor | None = None
                     ) -> dict[str, Any]:
    """A one-problem state (or chunks, merged after stitching them) as a result dict; with
    ``rows (n,)``, fractional positions on the frame axis, the poses interpolated at those rows
    (:func:`prior_rows`)."""
    s = state
    if len(s.starts) > 1:
        merged, _, _ = _merge_group(s, list(range(len(s.starts))), data.moving, ctx.body_model, ctx.pose_prior)
        s = merged
    n = s.lengths[0]
    s = _to_chunk_worlds(s, ctx.body_model)  # the ground frame of frame 0 (docs/FORMATS.md section 1.2)
    K = data.K.clone()
    if s.log_focal is not None:  # refined focal lengths
        K[:, :2, :2] = K[:, :2, :2] * torch.exp(s.log_focal[0])[:, None, None]
    go, bp, tr = s.global_orient[0, :n], s.body_pose[0, :n], s.transl[0, :n]
    R, t = s.R_w2c[0, :, :n], s.t_w2c[0, :, :n]
    if rows is None:
        return make_result(go, bp, tr, s.betas[0], R, t, K, data, ctx)
    from types import SimpleNamespace

    from smartmocap.geometry.rotations import slerp_matrices

    rows = rows.to(tr.dtype)
    i0 = rows.floor().long().clamp(max=n - 1)
    i1 = (i0 + 1).clamp(max=n - 1)
    a = (rows - i0.to(rows.dtype))[:, None]
    centres = -(R.transpose(-1, -2) @ t[..., None])[..., 0]  # (C, T, 3) camera centres, world
    R_r = slerp_matrices(R.transpose(0, 1), rows).transpose(0, 1)  # (C, n, 3, 3)
    c_r = centres[:, i0] * (1 - a) + centres[:, i1] * a
    exact = (a[:, 0] == 0)  # rows on an input frame keep its observations
    kp2d = torch.where(exact[None, :, None, None], data.kp2d[:, i0], torch.zeros_like(data.kp2d[:, i0]))  # conf 0: unseen
    conf = torch.where(exact[None, :, None], data.conf[:, i0], torch.zeros_like(data.conf[:, i0]))
    ids = data.frame_ids.to(rows.dtype)
    rows_data = SimpleNamespace(kp2d=kp2d, conf=conf, dist=data.dist, camera_names=data.camera_names, moving=data.moving,
                                frame_ids=torch.arange(len(rows)), fps=PRIOR_FPS)
    res = make_result(slerp_matrices(go, rows), slerp_matrices(bp, rows), tr[i0] * (1 - a) + tr[i1] * a, s.betas[0],
                      R_r, -(R_r @ c_r[..., None])[..., 0], K, rows_data, ctx)
    res["input_frame"] = (ids[i0] * (1 - a[:, 0]) + ids[i1] * a[:, 0]).cpu().numpy().astype(np.float32)
    return res


def prior_rows(num_frames: int, frame_step: float) -> torch.Tensor | None:
    """Fractional frame-axis positions ``(n,)`` of the motion prior's 30 fps grid from frame 0, or
    None when the input already is at 30 fps (``frame_step == 1``)."""
    if frame_step == 1.0:
        return None
    n = int(math.floor((num_frames - 1) / frame_step + 1e-9)) + 1  # the last input frame included when on the grid
    return torch.arange(n, dtype=torch.float64) * frame_step


def _run(state: State, data: FitData, ctx: EnergyContext, stage_cfg: StageConfig, name: str, cfg: FitConfig,
         reports: list[dict], hold: str = "none") -> State:
    L = state.transl.shape[1]
    cdata = data.chunk(state.starts, L, state.lengths)
    refine = cfg.refine_focal and not cfg.known_cameras
    problem = _problem(state, data.moving, data.K, refine_focal=refine)
    reps = run_stage(problem, cdata, ctx, stage_cfg, name, fixed_cameras=cfg.known_cameras, progress=cfg.progress,
                     refine_focal=refine, hold_static=hold)
    reports += [r.as_dict() for r in reps]
    return _state_from_problem(problem, ctx, state.starts, state.lengths)


RESUME_IGNORED = ("resume", "overwrite", "progress")
"""Config keys that may differ between an interrupted fit and its ``--resume``."""


def _save_state(out: Path, index: int, name: str, state: State, reports: list[dict], timings: dict,
                init_info: dict) -> None:
    """``stages/<index>_<name>.state.pt``: what ``--resume`` continues from (written atomically)."""
    import os

    path = out / "stages" / f"{index}_{name}.state.pt"
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: getattr(state, k).detach().cpu() for k in ("global_orient", "body_pose", "pose_z", "transl", "betas",
                                                             "R_w2c", "t_w2c")}
    tmp = path.with_name(path.name + ".tmp")
    if state.log_focal is not None:
        tensors["log_focal"] = state.log_focal.detach().cpu()
    torch.save({"state": tensors, "starts": state.starts, "lengths": state.lengths, "reports": reports,
                "timings": timings, "init": json.dumps(init_info)}, tmp)
    os.replace(tmp, path)


def _load_state(out: Path, index: int, name: str, device) -> tuple[State, list[dict], dict, dict] | None:
    path = out / "stages" / f"{index}_{name}.state.pt"
    if not path.is_file():
        return None
    d = torch.load(path, map_location=device, weights_only=True)
    st = d["state"]
    state = State(st["global_orient"], st["body_pose"], st["pose_z"], st["transl"], st["betas"], st["R_w2c"],
                  st["t_w2c"], list(d["starts"]), list(d["lengths"]), st.get("log_focal"))
    return state, list(d["reports"]), dict(d["timings"]), json.loads(d.get("init", "{}"))


def _check_resumable(cfg: FitConfig, out: Path) -> None:
    """InputError unless ``out/config.yaml`` is the same fit as ``cfg`` (but for RESUME_IGNORED)."""
    prev = out / "config.yaml"
    if not prev.is_file():
        raise InputError(prev, "nothing to resume: no config.yaml of an earlier fit in the output folder")
    old = config.load(FitConfig, prev)
    a = {k: v for k, v in config.to_dict(old).items() if k not in RESUME_IGNORED}
    b = {k: v for k, v in config.to_dict(cfg).items() if k not in RESUME_IGNORED}
    if a != b:
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise InputError(prev, f"the earlier fit used other settings ({', '.join(diff)}); resume it with the same "
                         "settings, or start anew with --overwrite")


def fit(cfg: FitConfig) -> Path:
    """Fit ``cfg.sequence`` into ``cfg.out`` (module docstring); returns the output folder."""
    cfg.validate()
    out = Path(cfg.out)
    if not cfg.out:
        raise InputError(None, "no output folder given (--out)")
    if out.exists() and not out.is_dir():
        raise InputError(out, "output path exists and is not a folder")
    if (out / "result.npz").exists() and not (cfg.overwrite or cfg.resume):
        raise InputError(out / "result.npz", "already exists (pass --overwrite to replace it, --resume to continue)")
    if cfg.resume:
        _check_resumable(cfg, out)
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(None, f"device {cfg.device!r} requested but CUDA is not available")
    device = torch.device(cfg.device)
    from smartmocap.body.model import load_body_model
    from smartmocap.io.sequence import load_sequence

    t_start = time.time()
    seq = load_sequence(cfg.sequence)
    frames = parse_frames(cfg.frames) if cfg.frames else None
    data = FitData.from_sequence(seq, cameras=cfg.cameras, frames=frames)
    dropped = [n for n, v in zip(data.camera_names, data.visible_cameras().tolist()) if not v]
    if dropped:
        warnings.warn(f"camera(s) {', '.join(dropped)} never see the person and are left out", stacklevel=2)
        data = data.select_cameras([n for n in data.camera_names if n not in dropped])
    if data.num_cameras == 0:
        raise InputError(cfg.sequence, "no camera sees the person in the selected frames")
    T = data.num_frames
    torch.manual_seed(cfg.seed)
    body_model = load_body_model(cfg.body_model)
    motion_prior, pose_prior = _load_priors(cfg, "cpu")
    ctx = make_context(body_model, seq.keypoint_format, motion_prior, pose_prior, cfg.keypoint_weights,
                       robust=cfg.robust, sigma_px=cfg.sigma_px, motion_energy=cfg.motion_energy,
                       motion_stride=cfg.motion_stride, frame_step=prior_frame_step(data.fps))
    if cfg.overwrite and not cfg.resume and (out / "stages").is_dir():
        for f in (out / "stages").glob("*"):
            f.unlink()
    out.mkdir(parents=True, exist_ok=True)
    config.dump(cfg, out / "config.yaml")
    summary: dict[str, Any] = {"sequence": str(Path(cfg.sequence).resolve()), "smartmocap_version": __version__,
                               "frames": T, "fps": data.fps, "prior_frame_step": ctx.frame_step,
                               "cameras": data.camera_names, "dropped_cameras": dropped}
    reports: list[dict] = []
    timings: dict[str, float] = {}
    resumed_from = None
    init_info: dict = {}

    def step(k: int, name: str, compute):
        """Run stage ``k`` (or load it when resuming), save its result and state."""
        nonlocal reports, timings, resumed_from
        if cfg.resume:
            loaded = _load_state(out, k, name, device)
            if loaded is not None:
                resumed_from = f"{k}_{name}"
                st, reports, timings, info = loaded
                init_info.update(info)
                return st
        t0 = time.time()
        st = compute()
        timings[name] = time.time() - t0
        save_stage(out, k, name, _sequence_result(st, data, ctx))
        _save_state(out, k, name, st, reports, timings, init_info)
        return st

    # 1 initialization (CPU), then everything on the device

    def do_init():
        st, info = initialize(cfg, seq, data_cpu, body_model, pose_prior, motion_prior)
        init_info.update(info)
        return _state_to(st, device)

    data_cpu = data
    data = data.to(device)
    ctx = ctx.to(device)
    state = step(0, "init", do_init)
    summary["init"] = init_info
    # static cameras from multi-view geometry are held through the chunk and stitch stages (init.mvg_hold)
    mvg = init_info.get("method") == "mvg"

    def hold(stage: str) -> str:
        return cfg.init.mvg_hold if mvg and stage in cfg.init.mvg_hold_stages else "none"

    summary["held_static_cameras"] = {st: hold(st) for st in ("chunks", "stitched", "final")}

    # 2 chunks, batched
    # chunks span chunk_length frames of the prior's 30 fps: more input frames at 60 fps
    fstep = ctx.frame_step
    L = min(int(round(cfg.chunk_length * fstep)), T)
    overlap = int(round(cfg.chunk_overlap * fstep))
    starts = ch.chunk_starts(T, L, min(overlap, L - 1)) if T > L else [0]
    state = step(1, "chunks", lambda: _run(_to_chunk_worlds(_split_state(state, starts, L), ctx.body_model), data, ctx,
                                           cfg.chunks, "chunks", cfg, reports, hold("chunks")))
    # 3 hierarchical stitching
    k, level = 1, 0
    while len(state.starts) > 1:
        k, level = k + 1, level + 1

        def do_stitch(state=state, level=level):
            groups = ch.group_starts(len(state.starts), cfg.stitch_len)
            merged = [_merge_group(state, g, data.moving, ctx.body_model, ctx.pose_prior)[0] for g in groups]
            if len(merged) == 1:
                return merged[0]
            st = _to_chunk_worlds(_pad_states(merged), ctx.body_model)
            return _run(st, data, ctx, cfg.stitched, f"stitch{level}", cfg, reports, hold("stitched"))

        state = step(k, f"stitch{level}", do_stitch)
    # 4 final
    state = step(k + 1, "final", lambda: _run(state, data, ctx, cfg.final, "final", cfg, reports, hold("final")))
    result = _sequence_result(state, data, ctx)
    summary["residual_px"] = keypoint_residuals(result, seq.keypoint_format.names)
    if cfg.output_rows == "prior":
        rows = prior_rows(T, ctx.frame_step)
        if rows is not None:
            result = _sequence_result(state, data, ctx, rows=rows)
    summary["output_rows"] = {"mode": cfg.output_rows, "rows": int(len(result["frame_ids"])),
                              "fps": float(result["fps"])}
    from smartmocap.io.results import save_result

    save_result(out / "result.npz", result, overwrite=True)
    summary["stages"] = reports
    summary["timings_s"] = timings
    summary["total_s"] = time.time() - t_start
    summary["rollbacks"] = int(sum(r["rollbacks"] for r in reports))
    summary["resumed_from"] = resumed_from
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return out


PRIOR_FPS = 30.0
"""The frame rate the motion prior was trained at."""


def prior_frame_step(fps: float, tolerance: float = 0.05) -> float:
    """Input frames per motion-prior frame; exactly 1 within ``tolerance`` of 30 fps."""
    step = float(fps) / PRIOR_FPS
    return 1.0 if abs(step - 1.0) <= tolerance else step


def keypoint_residuals(result: dict[str, Any], names) -> dict[str, dict[str, float]]:
    """Per camera and keypoint the median reprojection residual (pixels) of the detected points,
    so that keypoints a detector places away from the body model's (hips, neck) show up."""
    pred, obs = np.asarray(result["kp2d_pred"]), np.asarray(result["kp2d_obs"])
    r = np.linalg.norm(pred - obs[..., :2], axis=-1)  # (C, T, K)
    ok = (obs[..., 2] > 0) & np.isfinite(r)
    out: dict[str, dict[str, float]] = {}
    for c, cam in enumerate(result["camera_names"]):
        out[str(cam)] = {n: round(float(np.median(r[c, ok[c, :, k], k])), 2) for k, n in enumerate(names) if ok[c, :, k].any()}
    return out


def _state_to(state: State, device) -> State:
    f = lambda x: x.to(device)  # noqa: E731
    return State(f(state.global_orient), f(state.body_pose), f(state.pose_z), f(state.transl), f(state.betas),
                 f(state.R_w2c), f(state.t_w2c), state.starts, state.lengths,
                 None if state.log_focal is None else f(state.log_focal))


def initialize(cfg: FitConfig, seq, data: FitData, body_model, pose_prior, motion_prior) -> tuple[State, dict]:
    """Stage 1 for the cameras and frames of ``data`` -> a one-problem :class:`State` and its info."""
    from smartmocap.fitting.init import init_from_views, init_with_cameras
    from smartmocap.regressor.infer import regress_sequence

    model = None
    if cfg.init.weights:
        from smartmocap.regressor.train import load_regressor

        model = load_regressor(cfg.init.weights)
    views_all, rinfo = regress_sequence(seq, model=model, use_pare=cfg.init.use_pare, body_model=body_model)
    names = list(seq.camera_names)
    sel = [names.index(n) for n in data.camera_names]
    fidx = np.searchsorted(seq.frame_ids, data.frame_ids.cpu().numpy())
    views = []
    for c in sel:
        v = views_all[c]
        views.append(type(v)(global_orient_c=v.global_orient_c[fidx], transl_c=v.transl_c[fidx],
                             body_pose=v.body_pose[fidx], betas=v.betas, up_c=v.up_c[fidx], conf=v.conf[fidx],
                             source=v.source))
    moving = data.moving.cpu().numpy()
    extra: dict = {}
    static_seen = int((~moving & data.visible_cameras().cpu().numpy()).sum())
    use_mvg = cfg.init.method == "mvg" or (cfg.init.method == "auto" and static_seen >= 2)
    if cfg.known_cameras:
        R, t = _known_extrinsics(seq, data)
        init = init_with_cameras(views, R, t, body_model, pose_prior)
        method = "known cameras"
    elif use_mvg:
        from smartmocap.fitting.init import init_from_mvg
        from smartmocap.fitting.mvg import relative_cameras, structure_spread

        if static_seen < 2:
            raise InputError(cfg.sequence, f"init.method mvg needs two or more static cameras that see the person "
                             f"({static_seen} do)")
        kp = torch.cat([data.kp2d, data.conf[..., None]], -1).cpu().numpy()
        mv = relative_cameras(kp, data.K.cpu().numpy(), data.dist.cpu().numpy(), moving,
                              rng=np.random.default_rng(cfg.seed), keypoint_format=data.keypoint_format)
        extra = {"mvg_reprojection_px": [float(x) for x in mv.reprojection_px], "mvg_ok": mv.ok.tolist(),
                 "mvg_scale": str(mv.info.get("scale"))}
        from smartmocap.fitting.init import mvg_agrees_with_views

        agrees, angle = mvg_agrees_with_views(views, mv.R_w2c, moving) if mv.ok.all() else (False, float("nan"))
        extra["mvg_views_disagreement_deg"] = angle
        trusted = static_seen >= cfg.init.mvg_trust_static
        extra["mvg_trusted_without_views_check"] = bool(trusted)
        metric = (mv.info.get("scale") or {}).get("mode") == "body"  # points in metres
        spread = structure_spread(mv.points_w) if metric else np.full(3, np.nan)
        extra["mvg_structure_std_m"] = [float(x) for x in spread] if metric else None
        thin = (cfg.init.method == "auto" and cfg.init.mvg_min_spread_m > 0 and metric
                and not spread[1] >= cfg.init.mvg_min_spread_m)
        if mv.ok.all() and not thin and (agrees or trusted or cfg.init.method == "mvg"):
            init = init_from_mvg(views, mv.R_w2c, mv.t_w2c, moving, body_model, pose_prior, data.fps)
            method = "mvg"
        else:  # geometry could not place every camera, contradicts the views or is too thin: the regressor places all
            init = init_from_views(views, moving, body_model, pose_prior, motion_prior, data.fps)
            method = ("regressor (mvg could not place every camera)" if not mv.ok.all()
                      else f"regressor (mvg structure spreads {spread[1]:.2f} m < init.mvg_min_spread_m)" if thin
                      else f"regressor (mvg disagrees with the views by {angle:.0f} deg)")
    else:
        init = init_from_views(views, moving, body_model, pose_prior, motion_prior, data.fps)
        method = "regressor"
    info = {"method": method, "views": {n: rinfo.views[n] for n in data.camera_names}, **init.info, **extra}
    f = torch.float32
    go = torch.as_tensor(init.global_orient, dtype=f)[None]
    z = torch.as_tensor(init.pose_z, dtype=f)[None]
    with torch.no_grad():
        bp = pose_prior.decode_matrot(z)
    state = State(go, bp, z, torch.as_tensor(init.transl, dtype=f)[None], torch.as_tensor(init.betas, dtype=f)[None],
                  torch.as_tensor(init.R_w2c, dtype=f)[None], torch.as_tensor(init.t_w2c, dtype=f)[None],
                  [0], [data.num_frames])
    return state, info


def _known_extrinsics(seq, data: FitData) -> tuple[np.ndarray, np.ndarray]:
    """``(C, T, 3, 3)``, ``(C, T, 3)`` from cameras.yaml's extrinsics; InputError where one is missing."""
    C, T = data.num_cameras, data.num_frames
    R = np.zeros((C, T, 3, 3))
    t = np.zeros((C, T, 3))
    fidx = np.searchsorted(seq.frame_ids, data.frame_ids.cpu().numpy())
    for c, name in enumerate(data.camera_names):
        spec = seq.cameras[name]
        if spec.R_w2c is None or spec.t_w2c is None:
            raise InputError(Path(seq.root) / "cameras.yaml", f"camera {name} has no extrinsics (R_w2c, t_w2c); "
                             "--known-cameras needs them for every camera")
        Rc, tc = np.asarray(spec.R_w2c, dtype=np.float64), np.asarray(spec.t_w2c, dtype=np.float64)
        R[c] = Rc[fidx] if Rc.ndim == 3 else Rc
        t[c] = tc[fidx] if tc.ndim == 2 else tc
    return R, t
