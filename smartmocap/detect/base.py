"""The detector interface: one image in, the people seen in it out.

A backend is any object with a ``keypoint_format`` (a name of ``smartmocap.io.formats``) and
``detect(image_bgr) -> list[np.ndarray]``: one ``(K, 3)`` float array ``(x, y, confidence)`` per
person, in pixels of the given image (OpenCV convention: a pixel's centre at an integer), with
confidence in ``[0, 1]`` and ``0`` for a point not seen. ``close()`` frees what it holds.
Another detector (RTMPose ONNX, ViTPose, ...) plugs in by implementing these.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Detector(Protocol):
    """A 2D keypoint detector."""

    keypoint_format: str
    """The format of the points it returns (e.g. ``MEDIAPIPE_POSE_33``)."""
    name: str
    """A short description (backend and settings), written into the resolved settings."""

    def detect(self, image_bgr: np.ndarray) -> list[np.ndarray]:
        """``image_bgr (H, W, 3) uint8`` -> one ``(K, 3)`` array ``(x, y, conf)`` per person."""
        ...

    def close(self) -> None:
        """Release the backend (models, worker processes)."""
        ...


def check_people(people: list[np.ndarray], num_keypoints: int, who: str) -> list[np.ndarray]:
    """Validate a backend's answer: float32 ``(K, 3)`` arrays, confidences clipped to ``[0, 1]``,
    non-finite points zeroed."""
    out = []
    for p in people:
        a = np.asarray(p, dtype=np.float32)
        if a.shape != (num_keypoints, 3):
            raise ValueError(f"{who} returned a person of shape {a.shape}, expected ({num_keypoints}, 3)")
        a = a.copy()
        bad = ~np.isfinite(a).all(-1)
        a[bad] = 0.0
        a[:, 2] = np.clip(a[:, 2], 0.0, 1.0)
        out.append(a)
    return out
