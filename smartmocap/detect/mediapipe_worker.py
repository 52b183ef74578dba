"""MediaPipe BlazePose as a worker process, for a Python environment of its own.

It imports only numpy and mediapipe (not smartmocap), so it runs in a venv where
``pip install mediapipe==0.10.21`` is installed (that release pins numpy<2 and protobuf<5 and
brings opencv-contrib-python; docs/DETECT.md). Protocol on stdin/stdout, binary frames in,
one JSON line out per frame:

- the worker first writes ``{"ready": true, "mediapipe": "<version>"}``;
- a frame is a 12-byte header ``height, width, channels`` (little-endian uint32) followed by
  ``height * width * 3`` bytes of a BGR uint8 image; the answer is
  ``{"people": [[[x, y, conf], ... 33 points], ...]}`` in pixels (a pixel's centre at an integer);
- the header ``0, 0, 0`` resets the tracker (a new camera); end of input ends the worker.

The conversion of landmarks to points (:func:`landmarks_to_points`) is shared with the
in-process backend.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys

import numpy as np

NUM_POINTS = 33
OFF_IMAGE_MARGIN = 0.02
"""Landmarks further than this (a fraction of the image size) outside the image get confidence 0."""


def landmarks_to_points(landmarks, width: int, height: int) -> np.ndarray:
    """MediaPipe normalized landmarks -> ``(33, 3)`` float32 ``(x, y, confidence)`` in pixels.

    ``x * width - 0.5`` moves MediaPipe's pixel-edge origin to OpenCV's pixel centres.
    Confidence is the landmark's ``visibility`` (MediaPipe's probability that the point is
    visible, not occluded), times ``presence`` where the API fills it (``solutions.pose``
    leaves it 0, meaning unset), and 0 for points extrapolated outside the image.
    """
    out = np.zeros((NUM_POINTS, 3), dtype=np.float32)
    for k, lm in enumerate(list(landmarks)[:NUM_POINTS]):
        conf = float(lm.visibility)
        presence = float(getattr(lm, "presence", 0.0) or 0.0)
        if presence > 0:
            conf *= presence
        m = OFF_IMAGE_MARGIN
        if not (-m <= lm.x <= 1 + m and -m <= lm.y <= 1 + m):
            conf = 0.0
        out[k] = (lm.x * width - 0.5, lm.y * height - 0.5, min(max(conf, 0.0), 1.0))
    return out


def make_pose(model_complexity: int = 1, min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5):
    """A ``mediapipe.solutions.pose.Pose`` in video (tracking) mode."""
    import mediapipe as mp

    return mp.solutions.pose.Pose(static_image_mode=False, model_complexity=model_complexity,
                                  enable_segmentation=False, min_detection_confidence=min_detection_confidence,
                                  min_tracking_confidence=min_tracking_confidence)


def detect_with(pose, image_bgr: np.ndarray) -> list[np.ndarray]:
    """One image through ``pose`` -> ``[]`` or ``[(33, 3)]`` (BlazePose follows one person)."""
    rgb = np.ascontiguousarray(image_bgr[..., ::-1])
    res = pose.process(rgb)
    if res.pose_landmarks is None:
        return []
    h, w = image_bgr.shape[:2]
    return [landmarks_to_points(res.pose_landmarks.landmark, w, h)]


def _read_exact(stream, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        chunk = stream.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def main(argv: list[str] | None = None) -> int:
    import mediapipe as mp

    ap = argparse.ArgumentParser(description="MediaPipe BlazePose worker (frames on stdin, JSON lines on stdout)")
    ap.add_argument("--model-complexity", type=int, default=1, choices=(0, 1, 2))
    ap.add_argument("--min-detection-confidence", type=float, default=0.5)
    ap.add_argument("--min-tracking-confidence", type=float, default=0.5)
    a = ap.parse_args(argv)
    inp, out = sys.stdin.buffer, sys.stdout
    settings = (a.model_complexity, a.min_detection_confidence, a.min_tracking_confidence)
    pose = make_pose(*settings)
    out.write(json.dumps({"ready": True, "mediapipe": getattr(mp, "__version__", "?")}) + "\n")
    out.flush()
    while True:
        head = _read_exact(inp, 12)
        if head is None:
            break
        h, w, c = struct.unpack("<III", head)
        if h == 0:
            pose.close()
            pose = make_pose(*settings)
            out.write(json.dumps({"reset": True}) + "\n")
            out.flush()
            continue
        data = _read_exact(inp, h * w * c)
        if data is None:
            break
        img = np.frombuffer(data, dtype=np.uint8).reshape(h, w, c)[..., :3]
        people = detect_with(pose, img)
        out.write(json.dumps({"people": [np.round(p, 3).tolist() for p in people]}) + "\n")
        out.flush()
    pose.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
