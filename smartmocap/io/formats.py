"""Detector keypoint layouts: names, counts and drawing edges of the supported formats.

``BODY_25`` and ``BODY_25B`` both have 25 keypoints, so a count of 25 auto-detects as
``BODY_25`` (OpenPose's default); name ``BODY_25B`` in ``cameras.yaml`` to use it.
Names are lower-case snake case and shared across formats, so that one body-side mapping
(``smartmocap.body.keypoints``) serves every layout.

:data:`FORMATS` holds the five formats the keypoint regressor's 28-point union
(``regressor/layout.py``) is built from and trained on. :data:`EXTRA_FORMATS` holds layouts with
points outside that union: ``MEDIAPIPE_POSE_33`` (MediaPipe BlazePose's 33 landmarks).
:data:`ALL_FORMATS` is both; :func:`get_format` and :func:`format_for_count` look in it.
:func:`overlap_format` gives the part of such a layout that the union knows (its shared names,
with :data:`SAME_POINT` renames), for the regressor's input.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class KeypointFormat:
    name: str
    names: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]

    @property
    def num_keypoints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def _edges(names: tuple[str, ...], pairs: list[tuple[str, str]]) -> tuple[tuple[int, int], ...]:
    return tuple((names.index(a), names.index(b)) for a, b in pairs if a in names and b in names)


_LIMBS = [
    ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
    ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
    ("neck", "mid_hip"), ("mid_hip", "right_hip"), ("right_hip", "right_knee"),
    ("right_knee", "right_ankle"), ("mid_hip", "left_hip"), ("left_hip", "left_knee"),
    ("left_knee", "left_ankle"), ("neck", "nose"), ("nose", "right_eye"), ("right_eye", "right_ear"),
    ("nose", "left_eye"), ("left_eye", "left_ear"), ("left_ankle", "left_big_toe"),
    ("left_big_toe", "left_small_toe"), ("left_ankle", "left_heel"),
    ("right_ankle", "right_big_toe"), ("right_big_toe", "right_small_toe"),
    ("right_ankle", "right_heel"),
    # layouts without neck / mid-hip
    ("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"),
    ("left_shoulder", "left_hip"), ("right_shoulder", "right_hip"),
    ("upper_neck", "head_top"), ("upper_neck", "nose"), ("head", "neck"),
    # MediaPipe BlazePose
    ("nose", "left_eye_inner"), ("left_eye_inner", "left_eye"), ("left_eye", "left_eye_outer"),
    ("left_eye_outer", "left_ear"), ("nose", "right_eye_inner"), ("right_eye_inner", "right_eye"),
    ("right_eye", "right_eye_outer"), ("right_eye_outer", "right_ear"), ("mouth_left", "mouth_right"),
    ("left_wrist", "left_pinky"), ("left_wrist", "left_index"), ("left_pinky", "left_index"),
    ("left_wrist", "left_thumb"), ("right_wrist", "right_pinky"), ("right_wrist", "right_index"),
    ("right_pinky", "right_index"), ("right_wrist", "right_thumb"), ("left_heel", "left_foot_index"),
    ("left_ankle", "left_foot_index"), ("right_heel", "right_foot_index"), ("right_ankle", "right_foot_index"),
]

_BODY_25 = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "mid_hip", "right_hip", "right_knee", "right_ankle",
    "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear",
    "left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe",
    "right_heel",
)
_COCO_17 = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)
_COCO_18 = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip",
    "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear",
)
_BODY_25B = _COCO_17 + (
    "upper_neck", "head_top", "left_big_toe", "left_small_toe", "left_heel",
    "right_big_toe", "right_small_toe", "right_heel",
)
_HALPE_26 = _COCO_17 + (
    "head", "neck", "mid_hip", "left_big_toe", "right_big_toe", "left_small_toe",
    "right_small_toe", "left_heel", "right_heel",
)
# MediaPipe BlazePose (solutions.pose), in its landmark order. The "left"/"right" of the person;
# pinky/index/thumb are knuckles of the hand, foot_index the tip of the foot (second toe).
_MEDIAPIPE_POSE_33 = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
    "right_heel", "left_foot_index", "right_foot_index",
)

FORMATS: dict[str, KeypointFormat] = {
    name: KeypointFormat(name, names, _edges(names, _LIMBS))
    for name, names in [
        ("BODY_25", _BODY_25), ("BODY_25B", _BODY_25B), ("COCO_17", _COCO_17),
        ("COCO_18", _COCO_18), ("HALPE_26", _HALPE_26),
    ]
}
EXTRA_FORMATS: dict[str, KeypointFormat] = {
    "MEDIAPIPE_POSE_33": KeypointFormat("MEDIAPIPE_POSE_33", _MEDIAPIPE_POSE_33,
                                        _edges(_MEDIAPIPE_POSE_33, _LIMBS)),
}
ALL_FORMATS: dict[str, KeypointFormat] = {**FORMATS, **EXTRA_FORMATS}
# Count -> format used when cameras.yaml does not name one.
DEFAULT_FOR_COUNT: dict[int, str] = {25: "BODY_25", 17: "COCO_17", 18: "COCO_18", 26: "HALPE_26",
                                     33: "MEDIAPIPE_POSE_33"}
SAME_POINT: dict[str, str] = {"left_foot_index": "left_big_toe", "right_foot_index": "right_big_toe"}
"""Points of an extra format taken as another format's point where only the shared names count
(the regressor's input): MediaPipe's foot index (second toe tip) for the big toe (~2 cm apart)."""


def side_permutation(names: tuple[str, ...] | list[str]) -> list[int]:
    """Each keypoint's index after exchanging the person's left and right: ``left_x`` <->
    ``right_x``; unsided points and points without a counterpart map to themselves."""
    names = list(names)
    perm = list(range(len(names)))
    for i, n in enumerate(names):
        for a, b in (("left_", "right_"), ("right_", "left_")):
            if n.startswith(a) and b + n[len(a):] in names:
                perm[i] = names.index(b + n[len(a):])
    return perm


def get_format(name: str) -> KeypointFormat:
    """Look a format up by name (case-insensitive); a clear error lists the known ones."""
    key = name.upper().replace("-", "_")
    if key not in ALL_FORMATS:
        raise ValueError(f"unknown keypoint format {name!r}; known: {', '.join(ALL_FORMATS)}")
    return ALL_FORMATS[key]


def overlap_format(fmt: str | KeypointFormat, known: tuple[str, ...]) -> tuple[KeypointFormat, list[int]]:
    """The part of ``fmt`` whose points ``known`` names (directly or through :data:`SAME_POINT`).

    Returns ``(sub-format with the known names, columns of fmt's keypoints in that order)``; a
    format whose names are all known comes back unchanged with all its columns. For example the
    regressor's union takes ``MEDIAPIPE_POSE_33`` as its 21 shared points
    (``kp[..., cols, :]`` in ``sub``'s layout); eye corners, mouth and hand points are left out.
    """
    f = get_format(fmt) if isinstance(fmt, str) else fmt
    if all(n in known for n in f.names):
        return f, list(range(f.num_keypoints))
    cols, names = [], []
    for k, n in enumerate(f.names):
        m = n if n in known else SAME_POINT.get(n)
        if m in known and m not in names:
            cols.append(k)
            names.append(m)
    sub = tuple(names)
    return KeypointFormat(f"{f.name}_OVERLAP", sub, _edges(sub, _LIMBS)), cols


def format_for_count(count: int) -> KeypointFormat:
    """Auto-detect a format from the number of keypoints per person."""
    if count not in DEFAULT_FOR_COUNT:
        raise ValueError(
            f"{count} keypoints per person matches no supported format "
            f"(BODY_25/BODY_25B: 25, COCO_17: 17, COCO_18: 18, HALPE_26: 26, MEDIAPIPE_POSE_33: 33)"
        )
    return ALL_FORMATS[DEFAULT_FOR_COUNT[count]]
