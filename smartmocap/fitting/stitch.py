"""Chunks and stitching on fit :class:`~smartmocap.fitting.state.State`\\ s, cameras included.

``fitting/chunks.py`` holds the motion-only building blocks; here the fitter's states are cut
into chunks (:func:`split_state`), moved into each chunk's own ground frame
(:func:`to_chunk_worlds`), and neighbours merged with their cameras (:func:`merge_group`: a
static camera seen by several chunks becomes one pose, chordal mean and median centre), then
stacked for the next level's batched optimization (:func:`pad_states`, :func:`stitch_groups`).
"""

from __future__ import annotations

from dataclasses import replace

import torch

from smartmocap.fitting import chunks as ch
from smartmocap.fitting.rig import average_rotations, median_centers
from smartmocap.fitting.state import State
from smartmocap.geometry.canonical import canonical_transform
from smartmocap.geometry.rotations import matrix_to_axis_angle


def rest_pelvis(body_model, betas: torch.Tensor) -> torch.Tensor:
    """``betas (..., 10) -> (..., 3)``: the rest-pose pelvis, in the dtype of ``betas``."""
    return body_model.rest_joints(betas.to(body_model.v_template.dtype))[..., 0, :].to(betas.dtype)


def move_state(state: State, R: torch.Tensor, t: torch.Tensor, body_model) -> State:
    """Each problem's world changed by ``x' = R[i] x + t[i]`` (``R (N, 3, 3)``, ``t (N, 3)``): the
    body moved rigidly (its pelvis as a point, its root rotated) and the cameras with it, so every
    camera sees the same image."""
    pr = rest_pelvis(body_model, state.betas)  # (N, 3)
    motion = ch.ChunkMotion(state.transl, state.global_orient, state.body_pose,
                            torch.zeros(state.transl.shape[:2] + (1, 3), dtype=state.transl.dtype), state.betas)
    m = ch.transform_motion(motion, R, t, pr)
    Rc, tc = ch.transform_extrinsics(R, t, state.R_w2c, state.t_w2c)
    return replace(state, global_orient=m.global_orient, transl=m.transl, R_w2c=Rc, t_w2c=tc)


def to_chunk_worlds(state: State, body_model) -> State:
    """Move each problem into the ground frame of its own first frame (cameras follow)."""
    pr = rest_pelvis(body_model, state.betas)  # (N, 3)
    R, t = canonical_transform(state.global_orient[:, 0], state.transl[:, 0] + pr)
    return move_state(state, R, t, body_model)


def split_state(seq_state: State, starts: list[int], L: int) -> State:
    """Cut a one-problem state over T frames into N chunks of L frames."""
    s = seq_state

    def cut(x: torch.Tensor, time_dim: int) -> torch.Tensor:
        x = x[0].movedim(time_dim - 1, 0)  # time first
        return ch.split(x, starts, L).movedim(1, time_dim)

    return State(global_orient=cut(s.global_orient, 1), body_pose=cut(s.body_pose, 1), pose_z=cut(s.pose_z, 1),
                 transl=cut(s.transl, 1), betas=s.betas.expand(len(starts), -1).clone(), R_w2c=cut(s.R_w2c, 2),
                 t_w2c=cut(s.t_w2c, 2), starts=list(starts), lengths=[L] * len(starts),
                 log_focal=None if s.log_focal is None else s.log_focal.expand(len(starts), -1).clone())


def _group_motions(state: State, idx: list[int], body_model) -> list[ch.ChunkMotion]:
    """Problems ``idx`` as one-chunk :class:`ChunkMotion`\\ s over their real frames (joints at the mean shape)."""
    motions = []
    for i in idx:
        n = state.lengths[i]
        joints = body_model(torch.zeros_like(state.betas[i])[None], state.global_orient[i, :n], state.body_pose[i, :n],
                            state.transl[i, :n], return_vertices=False).joints[:, :22]
        motions.append(ch.ChunkMotion(state.transl[i:i + 1, :n], state.global_orient[i:i + 1, :n],
                                      state.body_pose[i:i + 1, :n], joints[None].to(state.transl.dtype),
                                      state.betas[i:i + 1]))
    return motions


def _merge_cameras(state: State, idx: list[int], R: torch.Tensor, t: torch.Tensor, rel: list[int], span: int,
                   static: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cameras of problems ``idx`` moved by ``R (G, 3, 3)``, ``t (G, 3)`` into the group's world and
    blended over the group's ``span`` frames; ``static (C,)`` cameras get one pose over the group
    -> ``R_w2c (C, span, 3, 3)``, ``t_w2c (C, span, 3)``."""
    Rs, ts = [], []
    for k, i in enumerate(idx):
        n = state.lengths[i]
        Rc, tc = ch.transform_extrinsics(R[k], t[k], state.R_w2c[i, :, :n], state.t_w2c[i, :, :n])
        Rs.append(Rc.transpose(0, 1))  # (n, C, 3, 3) time first
        ts.append(tc.transpose(0, 1))
    R_m = ch.merge_rotations(Rs, rel, span).transpose(0, 1)  # (C, span, 3, 3)
    centers = [-(r.transpose(-1, -2) @ tt[..., None])[..., 0] for r, tt in zip(Rs, ts)]
    c_m = ch.merge(centers, rel, span).transpose(0, 1)  # (C, span, 3)
    # static cameras: one pose over the group
    if bool(static.any()):
        R_static = average_rotations(R_m[static])  # (Cs, 3, 3)
        c_static = median_centers(c_m[static])  # (Cs, 3)
        R_m[static] = R_static[:, None].expand(-1, span, -1, -1)
        c_m[static] = c_static[:, None].expand(-1, span, -1)
    t_m = -(R_m @ c_m[..., None])[..., 0]
    return R_m, t_m


def merge_group(state: State, idx: list[int], moving: torch.Tensor, body_model, pose_vae,
                seen: torch.Tensor | None = None) -> tuple[State, int, int]:
    """Stitch problems ``idx`` of ``state`` into one (module docstring): ``(state N=1, first, length)``.

    Neighbours are aligned by their overlap's joints (:func:`smartmocap.fitting.chunks.stitch`)
    and their static camera centres (each weighted by ``seen (N, C)``, the fraction of the
    problem's frames in which the camera sees the person)."""
    with torch.no_grad():
        motions = _group_motions(state, idx, body_model)
        starts = [state.starts[i] for i in idx]
        pr = rest_pelvis(body_model, state.betas[idx])
        st = ~moving
        anchors = anchor_w = None
        if bool(st.any()):  # static camera centres: the same point in every chunk's world
            R0, t0 = state.R_w2c[idx][:, st, 0], state.t_w2c[idx][:, st, 0]  # (G, Cs, 3, 3), (G, Cs, 3)
            anchors = -(R0.transpose(-1, -2) @ t0[..., None])[..., 0]
            anchor_w = None if seen is None else seen[idx][:, st].to(anchors.dtype)
        merged, R, t = ch.stitch(motions, starts, None, pr, anchors=anchors, anchor_weights=anchor_w)
        span = merged.length
        rel = [s - starts[0] for s in starts]
        R_m, t_m = _merge_cameras(state, idx, R, t, rel, span, st)
        z = pose_vae.mu(matrix_to_axis_angle(merged.body_pose[0]))[None]
    lf = None if state.log_focal is None else state.log_focal[idx].mean(0, keepdim=True)
    out = State(global_orient=merged.global_orient, body_pose=merged.body_pose, pose_z=z, transl=merged.transl,
                betas=merged.betas, R_w2c=R_m[None], t_w2c=t_m[None], starts=[starts[0]], lengths=[span], log_focal=lf)
    return out, starts[0], span


def pad_states(states: list[State]) -> State:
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

    def cat(name: str, time_dim: int) -> torch.Tensor:
        return torch.cat([pad(getattr(s, name), time_dim) for s in states])

    return State(global_orient=cat("global_orient", 1), body_pose=cat("body_pose", 1), pose_z=cat("pose_z", 1),
                 transl=cat("transl", 1), betas=torch.cat([s.betas for s in states]), R_w2c=cat("R_w2c", 2),
                 t_w2c=cat("t_w2c", 2), starts=[s.starts[0] for s in states], lengths=[s.lengths[0] for s in states],
                 log_focal=None if states[0].log_focal is None else torch.cat([s.log_focal for s in states]))


def stitch_groups(state: State, groups: list[list[int]], moving: torch.Tensor, body_model, pose_vae) -> State:
    """One stitching level: each group of problems merged (:func:`merge_group`); several groups are
    stacked (:func:`pad_states`) and moved into their own ground frames for the next optimization,
    one group is returned as it is (the whole sequence, in the first chunk's world)."""
    merged = [merge_group(state, g, moving, body_model, pose_vae)[0] for g in groups]
    if len(merged) == 1:
        return merged[0]
    return to_chunk_worlds(pad_states(merged), body_model)
