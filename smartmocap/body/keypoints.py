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

MediaPipe BlazePose (``MEDIAPIPE_POSE_33``) adds points no landmark vertex stands for; they are
built from the landmarks and joints above, so SMPL and the stand-in get them alike:

- ``*_eye_inner`` / ``*_eye_outer``: the eye landmark moved 0.24 x the eye-to-eye distance
  towards / away from the other eye (an eye is ~30 mm wide at ~63 mm between the pupils),
- ``mouth_left`` / ``mouth_right``: from the nose, in the head frame of the nose and ears, by
  ear-to-ear distance ``e`` x (0.25 down, 0.17 to that side, 0.07 back),
- ``*_index`` / ``*_pinky`` (the knuckles) and ``*_thumb``: the wrist pushed along the forearm
  (elbow -> wrist) by 0.35 / 0.25 of its length; the body model's hands never turn, so there is
  no palm direction to spread them across,
- ``*_foot_index`` (tip of the second toe): a quarter of the way from the big-toe to the
  small-toe landmark; ``*_heel``, eyes, ears and nose are the existing landmarks.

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
HAND_REACH = {"index": 0.35, "pinky": 0.35, "thumb": 0.25}
"""MediaPipe hand points beyond the wrist along the forearm, as a fraction of its length."""
for _side in ("left", "right"):
    for _pt, _a in HAND_REACH.items():
        JOINT_COMBINATIONS[f"{_side}_{_pt}"] = {f"{_side}_wrist": 1.0 + _a, f"{_side}_elbow": -_a}
EYE_CORNER = 0.24
"""Eye corners from the eye landmark, as a fraction of the eye-to-eye distance."""
LANDMARK_COMBINATIONS: dict[str, dict[str, float]] = {}
for _side, _other in (("left", "right"), ("right", "left")):
    LANDMARK_COMBINATIONS[f"{_side}_eye_inner"] = {f"{_side}_eye": 1.0 - EYE_CORNER, f"{_other}_eye": EYE_CORNER}
    LANDMARK_COMBINATIONS[f"{_side}_eye_outer"] = {f"{_side}_eye": 1.0 + EYE_CORNER, f"{_other}_eye": -EYE_CORNER}
    LANDMARK_COMBINATIONS[f"{_side}_foot_index"] = {f"{_side}_big_toe": 0.75, f"{_side}_small_toe": 0.25}
HEAD_FRAME_POINTS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "mouth_left": ("nose", (-0.25, 0.17, -0.07)),
    "mouth_right": ("nose", (-0.25, -0.17, -0.07)),
}
"""Points placed in the head frame of the nose and ears: base (``nose`` or ``mid_ears``) and
(up, towards the body's left, forward) offsets in units of the ear-to-ear distance."""
VERTEX_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_big_toe",
                    "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel")
HEAD_TOP_NAMES = ("head_top", "head")
HEAD_TOP_SCALE = 0.7
"""Head top above the ears' midpoint, as a fraction of the ear-to-ear distance."""
for _n in HEAD_TOP_NAMES:
    HEAD_FRAME_POINTS[_n] = ("mid_ears", (HEAD_TOP_SCALE, 0.0, 0.0))
_HEAD_LANDMARKS = ("nose", "left_ear", "right_ear")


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
        has_head = all(n in landmarks for n in _HEAD_LANDMARKS)
        wanted: set[str] = set()
        for n in names:
            if n in VERTEX_KEYPOINTS and n in landmarks:
                wanted.add(n)
            elif n in LANDMARK_COMBINATIONS and all(m in landmarks for m in LANDMARK_COMBINATIONS[n]):
                wanted.update(LANDMARK_COMBINATIONS[n])
            elif n in HEAD_FRAME_POINTS and has_head:
                wanted.update(_HEAD_LANDMARKS)
        needed = [n for n in VERTEX_KEYPOINTS if n in wanted]
        self._point_index = {n: i for i, n in enumerate(needed)}
        self.vertex_ids = np.array([landmarks[n] for n in needed], dtype=np.int64)
        S = NUM_BODY_JOINTS + len(needed)
        M = np.zeros((len(names), S))
        valid = np.zeros(len(names), dtype=bool)
        self._head_frame: list[tuple[int, str, tuple[float, float, float]]] = []
        self.sources: list[str] = []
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
            elif name in LANDMARK_COMBINATIONS and all(m in self._point_index for m in LANDMARK_COMBINATIONS[name]):
                for m, w in LANDMARK_COMBINATIONS[name].items():
                    M[k, NUM_BODY_JOINTS + self._point_index[m]] = w
                valid[k] = True
                self.sources.append("vertices " + "+".join(str(landmarks[m]) for m in LANDMARK_COMBINATIONS[name]))
            elif name in HEAD_FRAME_POINTS and has_head:
                base, coef = HEAD_FRAME_POINTS[name]
                self._head_frame.append((k, base, coef))
                valid[k] = True
                self.sources.append("head top from nose and ears" if name in HEAD_TOP_NAMES
                                    else "head frame of nose and ears")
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
        if self._head_frame:
            pi = self._point_index
            nose = src[..., NUM_BODY_JOINTS + pi["nose"], :]
            le = src[..., NUM_BODY_JOINTS + pi["left_ear"], :]
            re = src[..., NUM_BODY_JOINTS + pi["right_ear"], :]
            mid = 0.5 * (le + re)
            across = le - re
            e = across.norm(dim=-1, keepdim=True)
            up = torch.cross(nose - mid, across, dim=-1)
            up = up / up.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            lat = across / e.clamp_min(1e-9)
            fwd = torch.cross(lat, up, dim=-1)
            bases = {"nose": nose, "mid_ears": mid}
            idx = torch.as_tensor([k for k, _, _ in self._head_frame], device=src.device)
            pts = torch.stack([bases[b] + e * (c[0] * up + c[1] * lat + c[2] * fwd) for _, b, c in self._head_frame], -2)
            kp = kp.index_copy(-2, idx, pts.to(kp.dtype))
        valid = self._valid.to(src.device)[:, None]
        return torch.where(valid, kp, torch.full_like(kp, float("nan")))
