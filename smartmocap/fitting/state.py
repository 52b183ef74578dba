"""A fit's variables between stages: :class:`State`, plain tensors of one or more problems.

A stage turns a State into a :class:`~smartmocap.fitting.problem.FitProblem` (:meth:`State.problem`),
optimizes it and reads it back (:meth:`State.from_problem`); stitching (``fitting/stitch.py``)
and resuming (``fitting/run.py``) work on States.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch

from smartmocap.fitting.problem import BodyParams, EnergyContext, FitProblem
from smartmocap.fitting.rig import CameraRig

TENSORS = ("global_orient", "body_pose", "pose_z", "transl", "betas", "R_w2c", "t_w2c")
"""The State fields every state has (``log_focal`` only with ``refine_focal``)."""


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
    time_shift: torch.Tensor | None = None
    """(N, C) each camera's clock shift in frames (``fitting/rig.py``; None: none refined)."""

    def to(self, device) -> State:
        """The same state with every tensor on ``device``."""
        moved = {k: getattr(self, k).to(device) for k in TENSORS}
        return replace(self, **moved, log_focal=None if self.log_focal is None else self.log_focal.to(device),
                       time_shift=None if self.time_shift is None else self.time_shift.to(device))

    @classmethod
    def from_problem(cls, problem: FitProblem, ctx: EnergyContext, starts, lengths) -> State:
        """The variables of ``problem`` (decoded body pose, per-frame camera poses), detached copies."""
        with torch.no_grad():
            p = problem.body.decode(ctx.pose_prior)
            R, t = problem.rig()
        return cls(global_orient=p["global_orient"].detach().clone(), body_pose=p["body_pose"].detach().clone(),
                   pose_z=problem.body.pose_z.detach().clone(), transl=p["transl"].detach().clone(),
                   betas=p["betas"].detach().clone(), R_w2c=R.detach().clone(), t_w2c=t.detach().clone(),
                   starts=list(starts), lengths=list(lengths),
                   log_focal=None if problem.rig.log_focal is None else problem.rig.masked_log_focal().detach().clone(),
                   time_shift=None if problem.rig.time_shift is None else problem.rig.time_shifts().detach().clone())

    def problem(self, moving: torch.Tensor, K: torch.Tensor, refine_focal: bool = False,
                time_free: torch.Tensor | None = None, focal_free: torch.Tensor | None = None,
                residual: bool = False) -> FitProblem:
        """A :class:`FitProblem` initialized from this state (``moving (C,)``, ``K (C, 3, 3)``;
        ``time_free (C,)``: refine those cameras' clocks, from this state's ``time_shift``). A
        state with a ``time_shift`` keeps it in the problem even without ``time_free`` (held).
        ``residual``: the body gets the ``pose_res`` rotations (zero; ``problem.py``), which its
        ``body_pose`` then holds and its ``pose_z`` does not."""
        body = BodyParams(self.transl, self.global_orient, self.pose_z, self.betas, residual=residual)
        if time_free is None and self.time_shift is not None:
            time_free = torch.ones(self.time_shift.shape[1], dtype=torch.bool)
        rig = CameraRig(moving, self.R_w2c, self.t_w2c, K, refine_focal=refine_focal, time_free=time_free,
                        focal_free=focal_free)
        if refine_focal and self.log_focal is not None:
            with torch.no_grad():
                rig.log_focal.copy_(self.log_focal)
        if rig.time_shift is not None and self.time_shift is not None:
            with torch.no_grad():
                rig.time_shift.copy_(self.time_shift)
        return FitProblem(body, rig)
