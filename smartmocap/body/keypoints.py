"""Detector keypoints from a posed body: one name-based mapping serves every format.

Each keypoint name of ``smartmocap.io.formats`` is taken from one source:

- a body joint (shoulders, elbows, wrists, hips, knees, ankles),
- a combination of joints: ``neck`` (OpenPose/Halpe neck) = mean of the shoulder joints,
  ``mid_hip`` = mean of the hip joints, ``upper_neck`` (BODY_25B) = the SMPL ``head`` joint
  (the top of the cervical spine),
- a surface vertex (the model's ``landmarks``): nose, eyes, ears, big/small toes, heels,
- ``head_top`` / Halpe ``head``: the ears' midpoint moved along the head's up direction
  (from the nose and ears, so it turns with the head) by 0.7 x the ear-to-ear distance,
- otherwise NaN (also when the model has no such landmark).

The same code serves SMPL (its standard vertex ids) and the stand-in (its own landmarks).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from smartmocap.body.skeleton import JOINT_INDEX, NUM_BODY_JOINTS
from smartmocap.io.formats import KeypointFormat, get_format

JOINT_KEYPOINTS = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
                   "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee",
                   "left_ankle", "right_ankle")
JOINT_COMBINATIONS: dict[str, dict[str, float]] = {
    "neck": {"left_shoulder": 0.5, "right_shoulder": 0.5},
    "mid_hip": {"left_hip": 0.5, "right_hip": 0.5},
    "upper_neck": {"head": 1.0},
}
VERTEX_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_big_toe",
                    "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel")
HEAD_TOP_NAMES = ("head_top", "head")
HEAD_TOP_SCALE = 0.7
"""Head top above the ears' midpoint, as a fraction of the ear-to-ear distance."""


class KeypointRegressor:
    """Maps posed joints and a few posed vertices to one keypoint format's layout.

    ``.vertex_ids`` (numpy ``(P,)`` int): the vertices to pass as ``points`` (in that order);
    ``.sources``: per keypoint, a short description of where it comes from ("none" = NaN).
    ``__call__(joints (..., 22|24, 3), points (..., P, 3)) -> (..., K, 3)``.
    """

    def __init__(self, body_model, format_name: str | KeypointFormat):
        self.format = get_format(format_name) if isinstance(format_name, str) else format_name
        landmarks: dict[str, int] = dict(getattr(body_model, "landmarks", {}) or {})
        names = self.format.names
        needed = [n for n in VERTEX_KEYPOINTS if n in landmarks and
                  (n in names or (any(h in names for h in HEAD_TOP_NAMES)
                                  and n in ("nose", "left_ear", "right_ear")))]
        self._point_index = {n: i for i, n in enumerate(needed)}
        self.vertex_ids = np.array([landmarks[n] for n in needed], dtype=np.int64)
        S = NUM_BODY_JOINTS + len(needed)
        M = np.zeros((len(names), S))
        valid = np.zeros(len(names), dtype=bool)
        self._head_top: list[int] = []
        self.sources: list[str] = []
        can_head_top = all(n in self._point_index for n in ("nose", "left_ear", "right_ear"))
        for k, name in enumerate(names):
            if name in JOINT_KEYPOINTS:
                M[k, JOINT_INDEX[name]] = 1.0
                valid[k] = True
                self.sources.append(f"joint {name}")
            elif name in JOINT_COMBINATIONS:
                for j, w in JOINT_COMBINATIONS[name].items():
                    M[k, JOINT_INDEX[j]] = w
                valid[k] = True
                self.sources.append("joints " + "+".join(JOINT_COMBINATIONS[name]))
            elif name in self._point_index:
                M[k, NUM_BODY_JOINTS + self._point_index[name]] = 1.0
                valid[k] = True
                self.sources.append(f"vertex {landmarks[name]}")
            elif name in HEAD_TOP_NAMES and can_head_top:
                self._head_top.append(k)
                valid[k] = True
                self.sources.append("head top from nose and ears")
            else:
                self.sources.append("none")
        self._M = torch.as_tensor(M)
        self._valid = torch.as_tensor(valid)

    @property
    def num_keypoints(self) -> int:
        return self.format.num_keypoints

    def __call__(self, joints: Tensor, points: Tensor | None = None) -> Tensor:
        """``joints (..., 22|24, 3)``, ``points (..., P, 3)`` at ``vertex_ids`` -> ``(..., K, 3)``."""
        P = len(self.vertex_ids)
        J = joints[..., :NUM_BODY_JOINTS, :]
        if P:
            if points is None or points.shape[-2] != P:
                raise ValueError(f"expected points (..., {P}, 3) at vertex_ids; got "
                                 f"{None if points is None else tuple(points.shape)}")
            lead = torch.broadcast_shapes(J.shape[:-2], points.shape[:-2])
            src = torch.cat([J.expand(lead + J.shape[-2:]), points.expand(lead + points.shape[-2:])], -2)
        else:
            src = J
        M = self._M.to(dtype=src.dtype, device=src.device)
        kp = torch.einsum("ks,...sc->...kc", M, src)
        if self._head_top:
            pi = self._point_index
            nose = src[..., NUM_BODY_JOINTS + pi["nose"], :]
            le = src[..., NUM_BODY_JOINTS + pi["left_ear"], :]
            re = src[..., NUM_BODY_JOINTS + pi["right_ear"], :]
            mid = 0.5 * (le + re)
            up = torch.cross(nose - mid, le - re, dim=-1)
            up = up / up.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            top = mid + HEAD_TOP_SCALE * (le - re).norm(dim=-1, keepdim=True) * up
            idx = torch.as_tensor(self._head_top, device=src.device)
            kp = kp.index_copy(-2, idx, top[..., None, :].expand(top.shape[:-1] + (len(self._head_top), 3)))
        valid = self._valid.to(src.device)[:, None]
        return torch.where(valid, kp, torch.full_like(kp, float("nan")))
