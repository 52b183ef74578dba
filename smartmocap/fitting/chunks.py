"""Chunks and stitching: the building blocks of the fitter's stages 2-3 (paper section III-C).

The fitter optimizes the sequence in chunks of ``length`` (25) frames that overlap by
``overlap`` (10) frames. Each chunk is optimized in its own world, whose origin is the ground
point under the chunk's first-frame pelvis (so the motion prior sees a motion that starts at the
origin). Stitching brings consecutive chunks into one world: the overlap frames of chunk ``i`` are
aligned onto those of chunk ``i - 1`` by a **ground-plane transform** (a rotation about world Z
plus a shift in XY, z untouched: both worlds share the ground ``z = 0`` and the up axis), the
transforms are composed back to the first chunk, and the overlapping frames are blended. For long
sequences this runs hierarchically (:func:`group_starts`): ``stitch_len`` chunks at a time, then
the stitched groups are optimized and stitched again, until one sequence is left.

Conventions (docs/FORMATS.md section 1): metres, Z-up world, ground ``z = 0``; transforms act as
``x' = R @ x + t`` (:func:`smartmocap.geometry.canonical.apply_transform`); rotation matrices act on
column vectors. Everything here is plain torch, any floating dtype and device; shapes are in the
docstrings, with ``N`` chunks of ``L`` frames over ``T`` frames.

Variable lengths: after one level of hierarchical stitching the "chunks" of the next level are the
stitched groups, whose lengths differ (the last group is usually shorter). :func:`merge`,
:func:`merge_rotations`, :func:`merge_weights`, :func:`chain_to_first` and :func:`stitch` therefore
also take a **sequence** of per-chunk tensors (``[(L_i, ...)]``) or of :class:`ChunkMotion`\\ s in
place of one ``(N, L, ...)`` tensor or one :class:`ChunkMotion`.

SMPL's ``transl`` is not the pelvis: ``pelvis = transl + J_rest_pelvis(betas)``, and the root
rotates about the rest pelvis. A change of world therefore maps the pelvis as a point and recovers
``transl' = R (transl + j0) + t - j0`` (:func:`transform_motion`; the same rule as
``synth.motion.canonicalize_motion_params``); ``j0`` is given as ``pelvis_rest (N, 3)``
(``body_model.rest_joints(betas)[..., 0, :]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import torch
from torch import Tensor

from smartmocap.geometry.canonical import apply_to_rotations, apply_transform
from smartmocap.geometry.rotations import project_to_so3

Blend = Literal["linear", "first"]

__all__ = [
    "Blend",
    "ChunkMotion",
    "chain_to_first",
    "chunk_starts",
    "ground_transform",
    "group_starts",
    "merge",
    "merge_rotations",
    "merge_weights",
    "project_to_so3",
    "split",
    "stitch",
    "transform_extrinsics",
    "transform_motion",
]


# ---------------------------------------------------------------------------------------------
# chunk layout
# ---------------------------------------------------------------------------------------------

def chunk_starts(num_frames: int, length: int = 25, overlap: int = 10) -> list[int]:
    """First frames of chunks of ``length`` frames, consecutive chunks sharing ``overlap`` frames.

    Starts are ``0, s, 2s, ...`` with stride ``s = length - overlap``, as long as the chunk fits;
    when the frames are not covered exactly, one more chunk is added that **ends exactly at
    ``num_frames``** (start ``num_frames - length``): its overlap with the previous chunk is then
    larger than ``overlap`` (between ``overlap + 1`` and ``length - 1`` frames, and when
    ``overlap > length / 2`` it may also reach back into earlier chunks). Every frame is covered,
    every chunk lies inside ``[0, num_frames)`` and the starts strictly increase.

    ``num_frames == length`` gives ``[0]``. ``num_frames < length`` is a ValueError: a chunk always
    has ``length`` frames (the motion prior's window), and the fitter pads shorter sequences itself.

    Raises ValueError unless ``length >= 1``, ``0 <= overlap < length`` and ``num_frames >= length``.
    """
    num_frames, length, overlap = int(num_frames), int(length), int(overlap)
    if length < 1:
        raise ValueError(f"chunk length must be >= 1 (got {length})")
    if not 0 <= overlap < length:
        raise ValueError(f"chunk overlap must satisfy 0 <= overlap < length = {length} (got {overlap})")
    if num_frames < length:
        raise ValueError(f"a sequence of {num_frames} frames is shorter than one chunk ({length} frames); "
                         f"pad it to at least {length} frames before splitting it into chunks")
    stride = length - overlap
    starts = list(range(0, num_frames - length + 1, stride))
    if starts[-1] + length < num_frames:
        starts.append(num_frames - length)
    return starts


def group_starts(num_chunks: int, stitch_len: int) -> list[list[int]]:
    """Chunk indices grouped ``stitch_len`` consecutive chunks at a time (the last group may be
    shorter); ``stitch_len = -1`` puts all chunks in one group.

    ``group_starts(5, 2) == [[0, 1], [2, 3], [4]]``. Each group is stitched by :func:`stitch`
    into one sequence (the fitter's ``fitting/stitch.py`` ``merge_group``, cameras included);
    consecutive groups overlap by the overlap of their boundary chunks, so the stitched groups
    can be chained again at the next level. Raises ValueError unless
    ``num_chunks >= 1`` and ``stitch_len`` is ``-1`` or ``>= 1``.
    """
    num_chunks, stitch_len = int(num_chunks), int(stitch_len)
    if num_chunks < 1:
        raise ValueError(f"need at least one chunk (got {num_chunks})")
    if stitch_len == -1:
        stitch_len = num_chunks
    if stitch_len < 1:
        raise ValueError(f"stitch_len must be -1 (all chunks) or >= 1 (got {stitch_len})")
    return [list(range(g, min(g + stitch_len, num_chunks))) for g in range(0, num_chunks, stitch_len)]


def _as_starts(starts: Sequence[int] | Tensor) -> list[int]:
    if isinstance(starts, Tensor):
        starts = starts.tolist()
    out = [int(s) for s in starts]
    if not out:
        raise ValueError("need at least one chunk start")
    return out


def _lengths_of(chunks: Tensor | Sequence[Tensor]) -> list[int]:
    if isinstance(chunks, Tensor):
        if chunks.dim() < 2:
            raise ValueError(f"chunks must be (N, L, ...); got {tuple(chunks.shape)}")
        return [int(chunks.shape[1])] * int(chunks.shape[0])
    return [int(c.shape[0]) for c in chunks]


def _check_layout(starts: list[int], lengths: list[int], num_frames: int) -> None:
    """Chunks inside ``[0, num_frames)``, starts and ends strictly increasing, every frame covered."""
    if len(starts) != len(lengths):
        raise ValueError(f"{len(starts)} chunk starts for {len(lengths)} chunks")
    ends = [s + n for s, n in zip(starts, lengths)]
    if min(lengths) < 1:
        raise ValueError(f"every chunk needs at least one frame (lengths {lengths})")
    if starts[0] != 0 or ends[-1] != num_frames:
        raise ValueError(f"chunks must span frames 0..{num_frames} exactly; they span {starts[0]}..{ends[-1]} "
                         f"(starts {starts}, lengths {lengths})")
    for i in range(1, len(starts)):
        if not (starts[i] > starts[i - 1] and ends[i] > ends[i - 1]):
            raise ValueError(f"chunk starts and ends must strictly increase (starts {starts}, lengths {lengths})")
        if starts[i] > ends[i - 1]:
            raise ValueError(f"frames {ends[i - 1]}..{starts[i]} are in no chunk (starts {starts}, lengths {lengths})")


# ---------------------------------------------------------------------------------------------
# split / merge
# ---------------------------------------------------------------------------------------------

def split(x: Tensor, starts: Sequence[int] | Tensor, length: int) -> Tensor:
    """Gather chunks: ``x (T, ...) -> (N, length, ...)`` with ``out[i] = x[starts[i]:starts[i] + length]``.

    Works for any trailing dims and keeps the autograd graph (an index gather). Each chunk must lie
    inside ``[0, T)``; overlaps and gaps are allowed here (:func:`merge` checks coverage).
    """
    starts_l = _as_starts(starts)
    length = int(length)
    T = int(x.shape[0])
    if length < 1:
        raise ValueError(f"chunk length must be >= 1 (got {length})")
    bad = [s for s in starts_l if s < 0 or s + length > T]
    if bad:
        raise ValueError(f"chunks starting at {bad} with {length} frames do not fit in {T} frames")
    idx = torch.tensor(starts_l, device=x.device)[:, None] + torch.arange(length, device=x.device)
    return x[idx]


def merge_weights(starts: Sequence[int] | Tensor, lengths: int | Sequence[int], num_frames: int,
                  blend: Blend = "linear", dtype: torch.dtype = torch.float32,
                  device: torch.device | str | None = None) -> list[Tensor]:
    """Per-chunk blending weights, ``[(L_i,)]``, summing to exactly 1 over the chunks at every frame.

    ``"linear"``: across the overlap of chunks ``i`` and ``i + 1`` (``o`` frames) the weight of
    chunk ``i + 1`` ramps ``1/(o+1), 2/(o+1), ..., o/(o+1)`` and chunk ``i``'s is its complement;
    frames in one chunk only get weight 1. Where more than two chunks overlap (only with
    ``overlap > length / 2``, or the shifted last chunk), each chunk's ramp product is normalized
    over the chunks at that frame. ``"first"``: each frame comes wholly from the first (earliest)
    chunk that covers it.

    ``lengths``: one int for every chunk or one per chunk. The chunks must span ``0..num_frames``
    exactly with strictly increasing starts and ends and no gaps (ValueError otherwise).
    """
    starts_l = _as_starts(starts)
    lengths_l = [int(lengths)] * len(starts_l) if isinstance(lengths, int) else [int(n) for n in lengths]
    _check_layout(starts_l, lengths_l, int(num_frames))
    if blend not in ("linear", "first"):
        raise ValueError(f"blend must be 'linear' or 'first' (got {blend!r})")
    N = len(starts_l)
    ends = [s + n for s, n in zip(starts_l, lengths_l)]
    raw = []
    for i in range(N):
        k = torch.arange(lengths_l[i], dtype=torch.float64)
        w = torch.ones(lengths_l[i], dtype=torch.float64)
        if blend == "first":
            if i > 0:
                w = (starts_l[i] + k >= ends[i - 1]).double()
        else:
            if i > 0:  # ramp up over the overlap with the previous chunk
                o = ends[i - 1] - starts_l[i]
                w = w * ((k + 1) / (o + 1)).clamp(max=1.0)
            if i < N - 1:  # ramp down over the overlap with the next chunk
                o = ends[i] - starts_l[i + 1]
                w = w * ((lengths_l[i] - k) / (o + 1)).clamp(max=1.0)
        raw.append(w)
    total = torch.zeros(int(num_frames), dtype=torch.float64)
    for s, w in zip(starts_l, raw):
        total[s:s + len(w)] += w
    return [(w / total[s:s + len(w)]).to(dtype=dtype, device=device) for s, w in zip(starts_l, raw)]


def _as_list(chunks: Tensor | Sequence[Tensor]) -> list[Tensor]:
    return list(chunks.unbind(0)) if isinstance(chunks, Tensor) else list(chunks)


def _merge_list(chunks: list[Tensor], starts: list[int], num_frames: int, weights: list[Tensor]) -> Tensor:
    ref = chunks[0]
    trailing = tuple(ref.shape[1:])
    for c in chunks:
        if tuple(c.shape[1:]) != trailing:
            raise ValueError(f"chunks disagree on their trailing dims: {tuple(c.shape)} vs {tuple(ref.shape)}")
    idx = torch.cat([torch.arange(s, s + c.shape[0], device=ref.device) for s, c in zip(starts, chunks)])
    vals = torch.cat([c * w.to(c.dtype).reshape((-1,) + (1,) * len(trailing)) for c, w in zip(chunks, weights)])
    out = torch.zeros((num_frames,) + trailing, dtype=vals.dtype, device=ref.device)
    return out.index_add(0, idx, vals)


def merge(chunks: Tensor | Sequence[Tensor], starts: Sequence[int] | Tensor, num_frames: int,
          blend: Blend = "linear") -> Tensor:
    """Inverse of :func:`split`: ``chunks (N, L, ...)`` (or ``[(L_i, ...)]``) ``-> (T, ...)``, ``T = num_frames``.

    Overlapping frames are blended with :func:`merge_weights` (``"linear"`` ramps, or ``"first"``:
    the earliest chunk wins). For positions and other vectors; use :func:`merge_rotations` for
    rotation matrices. The chunks must span frames ``0 .. num_frames`` exactly, with strictly
    increasing starts and ends and no gap (ValueError otherwise). When the chunks agree on their
    overlaps, ``merge(split(x, starts, L), starts, T)`` is ``x`` (to rounding for ``"linear"``,
    exactly for ``"first"``). Differentiable.
    """
    starts_l = _as_starts(starts)
    lengths = _lengths_of(chunks)
    chunk_list = _as_list(chunks)
    w = merge_weights(starts_l, lengths, num_frames, blend, dtype=torch.float64, device=chunk_list[0].device)
    return _merge_list(chunk_list, starts_l, int(num_frames), w)


def merge_rotations(R: Tensor | Sequence[Tensor], starts: Sequence[int] | Tensor, num_frames: int,
                    blend: Blend = "linear") -> Tensor:
    """Merge rotation chunks: ``R (N, L, ..., 3, 3)`` (or ``[(L_i, ..., 3, 3)]``) ``-> (T, ..., 3, 3)``.

    At a frame covered by several chunks the result is their weighted chordal L2 mean: the blended
    matrix ``sum_i w_i R_i`` (weights of :func:`merge_weights`) projected onto SO(3) by SVD
    (:func:`project_to_so3`). Frames with a single contributing chunk (and every frame with
    ``"first"``) are returned exactly as given, without projection.

    Meant for stitching (which runs without gradients): gradients through the SVD are undefined
    where the blended rotations agree exactly (repeated singular values).
    """
    starts_l = _as_starts(starts)
    chunk_list = _as_list(R)
    if chunk_list[0].shape[-2:] != (3, 3):
        raise ValueError(f"rotation chunks must end in (3, 3); got {tuple(chunk_list[0].shape)}")
    lengths = _lengths_of(R)
    w = merge_weights(starts_l, lengths, num_frames, blend, dtype=torch.float64, device=chunk_list[0].device)
    M = _merge_list(chunk_list, starts_l, int(num_frames), w)
    if blend == "first":
        return M
    count = torch.zeros(int(num_frames), dtype=torch.int64, device=M.device)
    for s, wi in zip(starts_l, w):
        count[s:s + len(wi)] += (wi > 0).long()
    multi = count > 1
    if not bool(multi.any()):
        return M
    out = M.clone()
    out[multi] = project_to_so3(M[multi])
    return out


# ---------------------------------------------------------------------------------------------
# ground-plane alignment
# ---------------------------------------------------------------------------------------------

def ground_transform(points_a: Tensor, points_b: Tensor, weights: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The ground-plane rigid transform that best maps ``points_b`` onto ``points_a``.

    ``points_a (..., M, 3)``, ``points_b (..., M, 3)`` (leading dims broadcast), ``weights (..., M)``
    (``>= 0``; None = all 1) -> ``R (..., 3, 3)`` a rotation about world Z and ``t (..., 3)`` with
    ``t_z = 0``, minimizing ``sum_m w_m |R @ b_m + t - a_m|^2``.

    Only x and y enter: under such a transform z maps to itself, so the z residuals (e.g. a constant
    height offset between the two point sets) are a constant of the problem and are left as they are
    (not "fitted"). This is weighted 2D Procrustes (Kabsch) on the XY coordinates with a proper
    rotation (det = +1), in closed form: with centred points, ``theta = atan2(sum w (b x a)_z,
    sum w (b . a))`` and ``t_xy = c_a - R c_b`` (weighted centroids).

    Degenerate input: when the rotation is undetermined (every b, or every a, at one XY point, e.g.
    a single point) the rotation is the identity and ``t`` maps the centroids onto each other; all
    weights zero gives the identity transform. Differentiable away from these cases.
    """
    if points_a.shape[-1] != 3 or points_b.shape[-1] != 3 or points_a.dim() < 2 or points_b.dim() < 2:
        raise ValueError(f"points must be (..., M, 3); got {tuple(points_a.shape)} and {tuple(points_b.shape)}")
    a, b = torch.broadcast_tensors(points_a[..., :2], points_b[..., :2])
    if weights is None:
        w = torch.ones(a.shape[:-1], dtype=a.dtype, device=a.device)
    else:
        w = torch.broadcast_to(weights.to(a.dtype), a.shape[:-1])
    wsum = w.sum(-1, keepdim=True).clamp_min(torch.finfo(a.dtype).tiny)  # (..., 1)
    ca = (w[..., None] * a).sum(-2) / wsum  # (..., 2)
    cb = (w[..., None] * b).sum(-2) / wsum
    a0, b0 = a - ca[..., None, :], b - cb[..., None, :]
    C = (w * (b0 * a0).sum(-1)).sum(-1)
    S = (w * (b0[..., 0] * a0[..., 1] - b0[..., 1] * a0[..., 0])).sum(-1)
    r = torch.sqrt(C * C + S * S)
    ok = r > 0
    r_safe = torch.where(ok, r, torch.ones_like(r))
    cos = torch.where(ok, C / r_safe, torch.ones_like(r))
    sin = torch.where(ok, S / r_safe, torch.zeros_like(r))
    o, i = torch.zeros_like(cos), torch.ones_like(cos)
    R = torch.stack([cos, -sin, o, sin, cos, o, o, o, i], -1).reshape(cos.shape + (3, 3))
    Rcb = torch.stack([cos * cb[..., 0] - sin * cb[..., 1], sin * cb[..., 0] + cos * cb[..., 1]], -1)
    t = torch.cat([ca - Rcb, torch.zeros_like(ca[..., :1])], -1)
    return R, t


def chain_to_first(joints: Tensor | Sequence[Tensor], starts: Sequence[int] | Tensor,
                   joint_weights: Tensor | None = None, anchors: Tensor | None = None,
                   anchor_weights: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Ground-plane transforms taking every chunk's world into the first chunk's world.

    ``joints (N, L, J, 3)`` (or ``[(L_i, J, 3)]``): each chunk's joints in its own world;
    ``starts``: the chunks' first frames (strictly increasing; consecutive chunks must overlap);
    ``joint_weights (J,)`` optional (e.g. 0 for joints to ignore) -> ``R (N, 3, 3)``, ``t (N, 3)``
    with ``x_first = R[i] @ x_i + t[i]``; chunk 0 gets the identity.

    Chunk ``i``'s overlap frames with chunk ``i - 1`` (all ``J`` joints of every shared frame) are
    aligned onto chunk ``i - 1``'s by :func:`ground_transform`, and the pairwise transforms are
    composed, ``T_i = T_{i-1} o T_{i-1 <- i}`` (equivalent to aligning onto chunk ``i - 1``'s
    already transformed overlap: the least-squares cost is invariant under a common rigid motion).
    Raises ValueError when two consecutive chunks share no frame.

    ``anchors (N, A, 3)``: optional points that are the same physical point in every chunk (the
    fitter's static camera centres), each chunk's estimate in its own world; they join each
    pairwise alignment with ``anchor_weights (N, A)`` (a pair's weight: the product of the two
    chunks' weights, times the number of overlap joints, so 1 weighs an anchor like all joints of
    the overlap together).
    """
    starts_l = _as_starts(starts)
    chunk_list = _as_list(joints)
    if len(chunk_list) != len(starts_l):
        raise ValueError(f"{len(starts_l)} chunk starts for {len(chunk_list)} chunks")
    ref = chunk_list[0]
    if ref.dim() != 3 or ref.shape[-1] != 3:
        raise ValueError(f"joints must be (N, L, J, 3) or a list of (L, J, 3); got chunk 0 of shape {tuple(ref.shape)}")
    J = int(ref.shape[1])
    if joint_weights is not None and tuple(joint_weights.shape) != (J,):
        raise ValueError(f"joint_weights must be ({J},); got {tuple(joint_weights.shape)}")
    eye = torch.eye(3, dtype=ref.dtype, device=ref.device)
    Rs, ts = [eye], [torch.zeros(3, dtype=ref.dtype, device=ref.device)]
    for i in range(1, len(chunk_list)):
        prev, cur = chunk_list[i - 1], chunk_list[i]
        off = starts_l[i] - starts_l[i - 1]
        o = min(prev.shape[0] - off, cur.shape[0])
        if off <= 0 or o <= 0:
            raise ValueError(f"chunks {i - 1} and {i} (starts {starts_l[i - 1]}, {starts_l[i]}, lengths "
                             f"{prev.shape[0]}, {cur.shape[0]}) share no frame: stitching needs an overlap")
        a = prev[off:off + o].reshape(-1, 3)
        b = cur[:o].reshape(-1, 3)
        w = None if joint_weights is None else joint_weights.to(ref.dtype).expand(o, J).reshape(-1)
        if anchors is not None:
            aw = torch.ones(anchors.shape[:2], dtype=ref.dtype, device=ref.device) if anchor_weights is None \
                else anchor_weights.to(ref.dtype)
            w = torch.ones(a.shape[0], dtype=ref.dtype, device=ref.device) if w is None else w
            w = torch.cat([w, aw[i - 1] * aw[i] * float(a.shape[0])])
            a = torch.cat([a, anchors[i - 1].to(ref.dtype)])
            b = torch.cat([b, anchors[i].to(ref.dtype)])
        R_rel, t_rel = ground_transform(a, b, w)
        Rs.append(Rs[-1] @ R_rel)
        ts.append(Rs[-2] @ t_rel + ts[-1])
    return torch.stack(Rs), torch.stack(ts)


# ---------------------------------------------------------------------------------------------
# SMPL chunks
# ---------------------------------------------------------------------------------------------

@dataclass
class ChunkMotion:
    """SMPL motion of ``N`` chunks of ``L`` frames, each chunk in its own world (torch).

    A stitched group is a ``ChunkMotion`` with ``N = 1`` over the group's frames.
    """

    transl: Tensor
    """(N, L, 3) SMPL translation (not the pelvis: ``pelvis = transl + J_rest_pelvis(betas)``)."""
    global_orient: Tensor
    """(N, L, 3, 3) root rotation, body frame -> the chunk's world."""
    body_pose: Tensor
    """(N, L, 21, 3, 3) joints 1..21, each relative to its parent."""
    joints: Tensor
    """(N, L, J, 3) posed joints in the chunk's world (J = 22 body joints in the fitter)."""
    betas: Tensor
    """(N, B) shape coefficients of each chunk (B = 10)."""

    def __post_init__(self) -> None:
        if self.transl.dim() != 3 or self.transl.shape[-1] != 3:
            raise ValueError(f"ChunkMotion.transl must be (N, L, 3); got {tuple(self.transl.shape)}")
        N, L = int(self.transl.shape[0]), int(self.transl.shape[1])
        checks = (("global_orient", self.global_orient, (N, L, 3, 3)),
                  ("body_pose", self.body_pose, (N, L, 21, 3, 3)))
        for name, x, shape in checks:
            if tuple(x.shape) != shape:
                raise ValueError(f"ChunkMotion.{name} must be {shape}; got {tuple(x.shape)}")
        if self.joints.dim() != 4 or tuple(self.joints.shape[:2]) != (N, L) or self.joints.shape[-1] != 3:
            raise ValueError(f"ChunkMotion.joints must be ({N}, {L}, J, 3); got {tuple(self.joints.shape)}")
        if self.betas.dim() != 2 or self.betas.shape[0] != N:
            raise ValueError(f"ChunkMotion.betas must be ({N}, B); got {tuple(self.betas.shape)}")

    @property
    def num_chunks(self) -> int:
        return int(self.transl.shape[0])

    @property
    def length(self) -> int:
        """Frames per chunk, ``L``."""
        return int(self.transl.shape[1])

    def select(self, index: Sequence[int] | slice | int) -> ChunkMotion:
        """The chunks ``index`` (a list of indices, a slice, or one index kept as ``N = 1``)."""
        if isinstance(index, int):
            index = [index]
        if not isinstance(index, slice):
            index = torch.as_tensor(list(index), dtype=torch.long, device=self.transl.device)
        return ChunkMotion(transl=self.transl[index], global_orient=self.global_orient[index],
                           body_pose=self.body_pose[index], joints=self.joints[index], betas=self.betas[index])


def transform_motion(motion: ChunkMotion, R: Tensor, t: Tensor, pelvis_rest: Tensor) -> ChunkMotion:
    """Apply one ground-plane (or any rigid) world transform per chunk, ``x' = R[i] @ x + t[i]``.

    ``R (N, 3, 3)``, ``t (N, 3)``, ``pelvis_rest (N, 3)`` (``J_rest_pelvis`` of each chunk's betas,
    ``body_model.rest_joints(betas)[..., 0, :]``). Joints map as points; the pelvis
    ``transl + pelvis_rest`` maps as a point and ``transl' = pelvis' - pelvis_rest``;
    ``global_orient' = R @ global_orient``; ``body_pose`` and ``betas`` are unchanged.
    """
    N = motion.num_chunks
    for name, x, shape in (("R", R, (N, 3, 3)), ("t", t, (N, 3)), ("pelvis_rest", pelvis_rest, (N, 3))):
        if tuple(x.shape) != shape:
            raise ValueError(f"{name} must be {shape} for {N} chunks; got {tuple(x.shape)}")
    pr = pelvis_rest.to(motion.transl.dtype)[:, None, :]
    pelvis = apply_transform(R, t, motion.transl + pr)
    return replace(motion, transl=pelvis - pr, global_orient=apply_to_rotations(R, motion.global_orient),
                   joints=apply_transform(R, t, motion.joints))


def transform_extrinsics(R: Tensor, t: Tensor, R_w2c: Tensor, t_w2c: Tensor) -> tuple[Tensor, Tensor]:
    """World-to-camera extrinsics after the world change ``x' = R @ x + t``.

    ``R (..., 3, 3)``, ``t (..., 3)``, ``R_w2c (..., *, 3, 3)``, ``t_w2c (..., *, 3)`` (the camera
    tensors may have more leading dims, aligned on the left, e.g. ``R (N, 3, 3)`` with
    ``R_w2c (N, L, 3, 3)``) -> ``R_w2c' = R_w2c @ R^T``, ``t_w2c' = t_w2c - R_w2c' @ t``: the same
    camera seeing the same (transformed) points.
    """
    extra = R_w2c.dim() - R.dim()
    if extra < 0 or t_w2c.dim() - t.dim() != extra:
        raise ValueError(f"camera tensors {tuple(R_w2c.shape)}, {tuple(t_w2c.shape)} need at least the leading dims "
                         f"of the transform {tuple(R.shape)}, {tuple(t.shape)}")
    lead = R.shape[:-2]
    Re = R.reshape(lead + (1,) * extra + (3, 3))
    te = t.reshape(lead + (1,) * extra + (3,))
    R_new = R_w2c @ Re.transpose(-1, -2)
    return R_new, t_w2c - (R_new @ te[..., None])[..., 0]


def _flatten_motions(motion: ChunkMotion | Sequence[ChunkMotion]) -> list[ChunkMotion]:
    if isinstance(motion, ChunkMotion):
        return [motion]
    out = list(motion)
    if not out:
        raise ValueError("need at least one ChunkMotion")
    return out


def stitch(motion: ChunkMotion | Sequence[ChunkMotion], starts: Sequence[int] | Tensor, num_frames: int | None,
           pelvis_rest: Tensor, *, blend: Blend = "linear", joint_weights: Tensor | None = None,
           anchors: Tensor | None = None, anchor_weights: Tensor | None = None) -> tuple[ChunkMotion, Tensor, Tensor]:
    """Stitch chunks (one group) into one sequence in the first chunk's world.

    ``motion``: a :class:`ChunkMotion` of ``N`` chunks, or a sequence of them (their chunks in
    order, lengths may differ between them, e.g. stitched groups at the next hierarchy level);
    ``starts``: the first frame of each of the ``N`` chunks (any origin, e.g. absolute frames;
    strictly increasing, consecutive chunks overlapping); ``num_frames``: the group's frame count,
    ``end of the last chunk - starts[0]`` (None: inferred; otherwise checked);
    ``pelvis_rest (N, 3)``: each chunk's rest pelvis ``J_rest_pelvis(betas)``.

    Returns ``(merged, R (N, 3, 3), t (N, 3))``: ``R, t`` from :func:`chain_to_first` on the joints
    (``joint_weights (J,)``, ``anchors``, ``anchor_weights`` optional) map each chunk's world into the first chunk's; ``merged`` is
    a ``ChunkMotion`` with ``N = 1`` over frames ``starts[0] .. starts[0] + num_frames``:

    - the transformed chunks (:func:`transform_motion`) blended over the overlaps (``blend``);
    - ``joints`` and the pelvis ``transl + pelvis_rest`` blended as points (:func:`merge`);
    - ``global_orient`` and ``body_pose`` by :func:`merge_rotations`;
    - ``betas``: the mean over the chunks; ``transl = pelvis - mean(pelvis_rest)``, consistent with
      the mean betas because ``J_rest_pelvis`` is linear in betas (the merged pelvis stays put);
    - ``joints`` are the blended chunk joints, not re-posed with the mean betas (the fitter poses
      the body model again anyway).
    """
    motions = _flatten_motions(motion)
    starts_l = _as_starts(starts)
    N = sum(m.num_chunks for m in motions)
    if len(starts_l) != N:
        raise ValueError(f"{len(starts_l)} chunk starts for {N} chunks")
    if tuple(pelvis_rest.shape) != (N, 3):
        raise ValueError(f"pelvis_rest must be ({N}, 3); got {tuple(pelvis_rest.shape)}")
    rel = [s - starts_l[0] for s in starts_l]
    joints = [j for m in motions for j in m.joints.unbind(0)]
    lengths = [int(j.shape[0]) for j in joints]
    span = rel[-1] + lengths[-1]
    if num_frames is not None and int(num_frames) != span:
        raise ValueError(f"num_frames = {num_frames}, but the chunks (starts {starts_l}, lengths {lengths}) "
                         f"span {span} frames")
    R, t = chain_to_first(joints, rel, joint_weights, anchors, anchor_weights)

    moved, k = [], 0
    for m in motions:
        n = m.num_chunks
        moved.append(transform_motion(m, R[k:k + n], t[k:k + n], pelvis_rest[k:k + n]))
        k += n

    def chunks_of(field: str) -> list[Tensor]:
        return [x for m in moved for x in getattr(m, field).unbind(0)]

    pr = pelvis_rest.to(moved[0].transl.dtype)
    pelvis = [tr + p for tr, p in zip(chunks_of("transl"), pr.unbind(0))]
    pelvis_m = merge(pelvis, rel, span, blend)
    merged = ChunkMotion(
        transl=(pelvis_m - pr.mean(0))[None],
        global_orient=merge_rotations(chunks_of("global_orient"), rel, span, blend)[None],
        body_pose=merge_rotations(chunks_of("body_pose"), rel, span, blend)[None],
        joints=merge(chunks_of("joints"), rel, span, blend)[None],
        betas=torch.cat([m.betas for m in moved]).mean(0, keepdim=True),
    )
    return merged, R, t
