"""ONE generic runner for every optimization phase of every stage (config-driven).

:func:`run_stage` runs a :class:`~smartmocap.fitting.config.StageConfig`'s phases in order on a
:class:`~smartmocap.fitting.problem.FitProblem` of N batched problems (:func:`optimize`: on a
fit :class:`~smartmocap.fitting.state.State`, the problem built from it and read back). Per phase:

- only the phase's ``free`` variable groups get gradients (``requires_grad`` off for the rest);
  ``anchor_first_root`` zeroes the gradient of frame 0's root translation and orientation;
- Adam (two learning rates: cameras, body) or L-BFGS with a strong-Wolfe line search, on the sum
  of the N problems' energies (they share no variables, so each one's gradient is its own);
- every ``CHECK_EVERY`` steps one host sync reads the last step's energy and whether every
  variable is finite: a NaN/inf restores the
  last good state and halves the learning rates (a *rollback*, reported; after
  ``MAX_ROLLBACKS`` the phase stops at the good state); the phase stops early when the total
  improved by less than ``tol`` (relative) over ``patience`` steps.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tqdm import tqdm

from smartmocap.fitting.config import FitConfig, PhaseConfig, StageConfig
from smartmocap.fitting.data import FitData
from smartmocap.fitting.ground import label_state
from smartmocap.fitting.problem import EnergyContext, FitProblem
from smartmocap.fitting.state import State

CHECK_EVERY = 10
MAX_ROLLBACKS = 4


@dataclass
class PhaseReport:
    """What one phase did (summary.json)."""

    stage: str
    phase: str
    iters: int
    seconds: float
    energy_start: list[float]
    energy_end: list[float]
    terms_end: dict[str, list[float]] = field(default_factory=dict)
    rollbacks: int = 0
    stopped_early: bool = False

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _set_trainable(problem: FitProblem, free: set[str]) -> list[torch.nn.Parameter]:
    """The parameters of the ``free`` groups, in the problem's group order (never a set's: a set
    of strings iterates in an order that changes with each process's hash seed, and L-BFGS's dot
    products over the parameters in another order round differently, so the same fit gave
    another result in every run); ``requires_grad`` set on every parameter."""
    groups = problem.groups()
    for name, params in groups.items():
        for p in params:
            p.requires_grad_(name in free)
    return [p for name, params in groups.items() if name in free for p in params]


def _evaluate(problem: FitProblem, data, ctx: EnergyContext, phase: PhaseConfig):
    if phase.sigma_px is None:
        return problem.energy(data, ctx, phase.weights)
    return problem.energy(data, ctx, phase.weights, sigma_px=phase.sigma_px)


def _free_parameters(problem: FitProblem, phase: PhaseConfig, fixed_cameras: bool, refine_focal: bool,
                     hold_static: str, refine_time: bool = False) -> tuple[set[str], list[torch.nn.Parameter]]:
    """The phase's free groups and the parameters that get gradients (``requires_grad`` set on
    every parameter: off for the rest and for the held static cameras)."""
    free = set(phase.free)
    if refine_focal and "cameras" in free:
        free.add("focal")
    if refine_time and "cameras" in free:
        free.add("time")
    if fixed_cameras:
        free -= {"cameras", "focal"}
    params = _set_trainable(problem, free)
    held = {"none": [], "rotations": [problem.rig.rot6d_static],
            "poses": [problem.rig.rot6d_static, problem.rig.center_static]}[hold_static]
    for p in held:
        p.requires_grad_(False)
    return free, [p for p in params if all(p is not h for h in held)]


def _optimizer_factory(problem: FitProblem, phase: PhaseConfig, free: set[str], params: list[torch.nn.Parameter]
                       ) -> Callable[[float], torch.optim.Optimizer]:
    """``make(scale)``: a fresh optimizer of ``params`` with the phase's learning rates times ``scale``."""
    groups = problem.groups()
    cam_params = [p for g in ("cameras", "focal") if g in free for p in groups[g] if any(p is q for q in params)]
    time_params = [p for p in groups.get("time", []) if "time" in free]
    body_params = [p for g in ("root", "pose", "betas", "pose_res") if g in free for p in groups[g]]

    def make(scale: float) -> torch.optim.Optimizer:
        if phase.optimizer == "lbfgs":
            return torch.optim.LBFGS(params, lr=phase.lr_lbfgs * scale, max_iter=phase.lbfgs_inner,
                                     line_search_fn="strong_wolfe", history_size=20)
        pg = []
        if cam_params:
            pg.append({"params": cam_params, "lr": phase.lr_cameras * scale})
        if body_params:
            pg.append({"params": body_params, "lr": phase.lr_body * scale})
        if time_params:
            pg.append({"params": time_params, "lr": phase.lr_time * scale})
        return torch.optim.Adam(pg)

    return make


def _mask_grads(anchored: list[torch.nn.Parameter]) -> None:
    """Zero frame 0's gradient of the anchored parameters (``anchor_first_root``)."""
    for p in anchored:
        if p.grad is not None:
            p.grad[:, 0] = 0.0


def _step(opt: torch.optim.Optimizer, problem: FitProblem, data, ctx: EnergyContext, phase: PhaseConfig,
          anchored: list[torch.nn.Parameter]) -> torch.Tensor:
    """One optimizer step; returns the summed energy it evaluated first (detached, no host sync)."""
    if phase.optimizer == "lbfgs":
        def closure(opt=opt):
            opt.zero_grad(set_to_none=True)
            total, _ = _evaluate(problem, data, ctx, phase)
            loss = total.sum()
            loss.backward()
            _mask_grads(anchored)
            return loss

        return opt.step(closure).detach()
    opt.zero_grad(set_to_none=True)
    total, _ = _evaluate(problem, data, ctx, phase)
    last = total.sum()
    last.backward()
    _mask_grads(anchored)
    opt.step()
    return last.detach()


def _iterate(problem: FitProblem, data, ctx: EnergyContext, phase: PhaseConfig, params: list[torch.nn.Parameter],
             anchored: list[torch.nn.Parameter], make_optimizer: Callable[[float], torch.optim.Optimizer],
             e0: float, report: PhaseReport, pbar) -> int:
    """The phase's steps with the checks, rollbacks and early stop of the module docstring; returns
    the steps taken (``report.rollbacks`` and ``report.stopped_early`` are set here)."""
    scale = 1.0
    opt = make_optimizer(scale)
    good = copy.deepcopy(problem.state_dict())
    best_hist: list[float] = [e0]
    it = 0
    while it < phase.iters:
        last = _step(opt, problem, data, ctx, phase, anchored)
        it += 1
        if pbar is not None:
            pbar.update(1)
        if it % CHECK_EVERY == 0 or it == phase.iters:
            # the energy before this step and finite variables after it: one host sync, no extra evaluation
            finite = torch.stack([torch.isfinite(p).all() for p in params]).all()
            value = float(torch.where(finite, last, torch.full_like(last, float("nan"))))
            if not math.isfinite(value):
                problem.load_state_dict(good)
                report.rollbacks += 1
                if report.rollbacks > MAX_ROLLBACKS:
                    break
                scale *= 0.5
                opt = make_optimizer(scale)
                continue
            good = copy.deepcopy(problem.state_dict())
            best_hist.append(value)
            if pbar is not None:
                pbar.set_postfix(energy=f"{value:.4g}", refresh=False)
            span = max(1, phase.patience // CHECK_EVERY)
            if phase.tol > 0 and len(best_hist) > span:
                old = best_hist[-1 - span]
                if old - value < phase.tol * max(abs(old), 1e-12):
                    report.stopped_early = True
                    break
    return it


def run_phase(problem: FitProblem, data, ctx: EnergyContext, phase: PhaseConfig, stage: str = "",
              fixed_cameras: bool = False, progress: bool = False, refine_focal: bool = False,
              hold_static: str = "none", refine_time: bool = False) -> PhaseReport:
    """Run one phase in place on ``problem`` (module docstring). ``refine_focal``: the focal
    lengths are free wherever the cameras are; ``refine_time``: so are the cameras' clock shifts
    (``problem.rig.time_shift``). ``hold_static``: ``rotations`` or ``poses`` of the static
    cameras stay fixed in this phase (``none``: free with the cameras)."""
    free, params = _free_parameters(problem, phase, fixed_cameras, refine_focal, hold_static, refine_time)
    t0 = time.time()
    with torch.no_grad():
        e0, _ = _evaluate(problem, data, ctx, phase)
    report = PhaseReport(stage, phase.name, 0, 0.0, e0.tolist(), e0.tolist())
    if not params or phase.iters == 0:
        report.seconds = time.time() - t0
        return report
    anchor = phase.anchor_first_root and "root" in free
    anchored = [problem.body.transl, problem.body.root6d] if anchor else []
    make_optimizer = _optimizer_factory(problem, phase, free, params)
    pbar = None
    if progress:
        pbar = tqdm(total=phase.iters, desc=f"{stage} {phase.name}", unit="it", leave=False, dynamic_ncols=True)
    it = _iterate(problem, data, ctx, phase, params, anchored, make_optimizer, float(e0.sum()), report, pbar)
    if pbar is not None:
        pbar.close()
    for p in problem.parameters():
        p.requires_grad_(True)
    with torch.no_grad():
        e1, terms = _evaluate(problem, data, ctx, phase)
    report.iters = it
    report.seconds = time.time() - t0
    report.energy_end = e1.tolist()
    report.terms_end = {k: v.detach().reshape(-1).tolist() for k, v in terms.items()}
    return report


def run_stage(problem: FitProblem, data, ctx: EnergyContext, stage_cfg: StageConfig, stage: str,
              fixed_cameras: bool = False, progress: bool = False, refine_focal: bool = False,
              hold_static: str = "none", refine_time: bool = False) -> list[PhaseReport]:
    """Every phase of ``stage_cfg`` in order; returns their reports."""
    return [run_phase(problem, data, ctx, ph, stage, fixed_cameras, progress, refine_focal, hold_static, refine_time)
            for ph in stage_cfg.phases]


def focal_cameras(cfg: FitConfig, data: FitData) -> torch.Tensor | None:
    """``(C,)`` bool: the cameras whose focal length the fit refines (``cfg.refine_focal``: true
    every camera, false none, None those with ``K: auto``); None when none is refined."""
    if cfg.refine_focal is True:
        return torch.ones(data.num_cameras, dtype=torch.bool, device=data.K.device)
    if cfg.refine_focal is False or data.K_auto is None or not bool(data.K_auto.any()):
        return None
    return data.K_auto.to(data.K.device)


def optimize(state: State, data: FitData, ctx: EnergyContext, stage_cfg: StageConfig, stage: str, cfg: FitConfig,
             hold_static: str = "none", joint_target: torch.Tensor | None = None,
             time_free: torch.Tensor | None = None) -> tuple[State, list[dict]]:
    """Stage ``stage`` of the fit ``cfg`` on ``state`` (its problems cut from the whole-sequence
    ``data``): the optimized state and the phases' reports (``PhaseReport.as_dict``). The foot
    contacts of the contact energies are labelled on ``state`` as it comes in
    (``fitting/ground.py`` ``label_state``) and stay fixed through the stage; ``joint_target (N, L, 22, 3)``
    is the target of the ``joint_target`` energy (the smooth stage); ``time_free (C,)``: those
    cameras' clock shifts are optimized with the cameras (a state's earlier shifts are kept either way)."""
    L = state.transl.shape[1]
    cdata = data.chunk(state.starts, L, state.lengths)
    focal_free = focal_cameras(cfg, data)
    refine = focal_free is not None and not cfg.known_cameras
    residual = any("pose_res" in ph.free for ph in stage_cfg.phases)
    problem = state.problem(data.moving, data.K, refine_focal=refine, time_free=time_free, focal_free=focal_free,
                            residual=residual)
    problem.contacts = label_state(state, ctx, cfg.ground)
    problem.joint_target = joint_target
    reps = run_stage(problem, cdata, ctx, stage_cfg, stage, fixed_cameras=cfg.known_cameras, progress=cfg.progress,
                     refine_focal=refine, hold_static=hold_static, refine_time=time_free is not None)
    return State.from_problem(problem, ctx, state.starts, state.lengths), [r.as_dict() for r in reps]
