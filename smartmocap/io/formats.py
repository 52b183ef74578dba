"""Detector keypoint layouts: names, counts and drawing edges of the five supported formats.

``BODY_25`` and ``BODY_25B`` both have 25 keypoints, so a count of 25 auto-detects as
``BODY_25`` (OpenPose's default); name ``BODY_25B`` in ``cameras.yaml`` to use it.
Names are lower-case snake case and shared across formats, so that one body-side mapping
(``smartmocap.body.keypoints``) serves every layout.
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

FORMATS: dict[str, KeypointFormat] = {
    name: KeypointFormat(name, names, _edges(names, _LIMBS))
    for name, names in [
        ("BODY_25", _BODY_25), ("BODY_25B", _BODY_25B), ("COCO_17", _COCO_17),
        ("COCO_18", _COCO_18), ("HALPE_26", _HALPE_26),
    ]
}
# Count -> format used when cameras.yaml does not name one.
DEFAULT_FOR_COUNT: dict[int, str] = {25: "BODY_25", 17: "COCO_17", 18: "COCO_18", 26: "HALPE_26"}


def get_format(name: str) -> KeypointFormat:
    """Look a format up by name (case-insensitive); a clear error lists the known ones."""
    key = name.upper().replace("-", "_")
    if key not in FORMATS:
        raise ValueError(f"unknown keypoint format {name!r}; known: {', '.join(FORMATS)}")
    return FORMATS[key]


def format_for_count(count: int) -> KeypointFormat:
    """Auto-detect a format from the number of keypoints per person."""
    if count not in DEFAULT_FOR_COUNT:
        raise ValueError(
            f"{count} keypoints per person matches no supported format "
            f"(BODY_25/BODY_25B: 25, COCO_17: 17, COCO_18: 18, HALPE_26: 26)"
        )
    return FORMATS[DEFAULT_FOR_COUNT[count]]
