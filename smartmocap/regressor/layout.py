"""One keypoint layout for the regressor: every name of the five detector formats.

The network reads :data:`UNION_FORMAT` (28 points: BODY_25's 25 plus BODY_25B's ``upper_neck``
and ``head_top`` and Halpe's ``head``); a sequence in any format is scattered into it with
:func:`to_union` and the points the format lacks are masked (confidence 0). Training draws a
format per sequence and masks the same way, so the network learns every format's gaps.

Each point is also given an anchor joint (:data:`ANCHOR_JOINT`): the body part whose rotation
carries its per-sequence placement offset (``synthesis.py``: real detectors do not put hips,
shoulders and neck where the body model's joints are).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from smartmocap.body.skeleton import JOINT_INDEX
from smartmocap.io.formats import FORMATS, KeypointFormat, get_format

_BODY_25_NAMES = FORMATS["BODY_25"].names
UNION_NAMES: tuple[str, ...] = _BODY_25_NAMES + ("upper_neck", "head_top", "head")
UNION_FORMAT = KeypointFormat("UNION_28", UNION_NAMES, FORMATS["BODY_25"].edges)
NUM_POINTS = len(UNION_NAMES)

_ANCHORS = {
    "nose": "head", "left_eye": "head", "right_eye": "head", "left_ear": "head", "right_ear": "head",
    "head_top": "head", "head": "head", "upper_neck": "neck",
    "neck": "spine3", "left_shoulder": "left_collar", "right_shoulder": "right_collar",
    "left_elbow": "left_shoulder", "right_elbow": "right_shoulder",
    "left_wrist": "left_elbow", "right_wrist": "right_elbow",
    "mid_hip": "pelvis", "left_hip": "pelvis", "right_hip": "pelvis",
    "left_knee": "left_hip", "right_knee": "right_hip", "left_ankle": "left_knee", "right_ankle": "right_knee",
    "left_big_toe": "left_ankle", "left_small_toe": "left_ankle", "left_heel": "left_ankle",
    "right_big_toe": "right_ankle", "right_small_toe": "right_ankle", "right_heel": "right_ankle",
}
ANCHOR_JOINT = np.array([JOINT_INDEX[_ANCHORS[n]] for n in UNION_NAMES], dtype=np.int64)
"""(28,) body joint (0..21) whose global rotation moves each union point's placement offset."""


def union_index(fmt: str | KeypointFormat) -> np.ndarray:
    """``(K,)`` int: where each keypoint of ``fmt`` sits in the union layout."""
    f = get_format(fmt) if isinstance(fmt, str) else fmt
    return np.array([UNION_NAMES.index(n) for n in f.names], dtype=np.int64)


def format_mask(fmt: str | KeypointFormat) -> np.ndarray:
    """``(28,)`` bool: the union points that ``fmt`` has."""
    m = np.zeros(NUM_POINTS, dtype=bool)
    m[union_index(fmt)] = True
    return m


FORMAT_MASKS = np.stack([format_mask(n) for n in FORMATS])
"""``(5, 28)`` bool, one row per format of :data:`smartmocap.io.formats.FORMATS` (in its order)."""


def to_union(kp2d: Tensor | np.ndarray, fmt: str | KeypointFormat) -> Tensor:
    """``kp2d (..., K, 3)`` ``(x, y, conf)`` of format ``fmt`` -> ``(..., 28, 3)``; absent points are zero."""
    kp = torch.as_tensor(kp2d)
    idx = torch.as_tensor(union_index(fmt))
    if kp.shape[-2] != len(idx):
        raise ValueError(f"expected {len(idx)} keypoints of format {fmt}, got {kp.shape[-2]}")
    out = kp.new_zeros(kp.shape[:-2] + (NUM_POINTS, kp.shape[-1]))
    return out.index_copy(-2, idx, kp)
