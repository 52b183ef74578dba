"""2D keypoint detection from videos or image folders into a sequence folder (``smartmocap detect``).

- :mod:`.base`: the :class:`Detector` interface (``detect(image_bgr) -> list of (K, 3)`` persons
  in the detector's keypoint format) that any backend implements.
- :mod:`.mediapipe_backend`: MediaPipe BlazePose (``MEDIAPIPE_POSE_33``), in this process when
  ``mediapipe`` imports, else through a worker in a separate Python environment
  (:mod:`.mediapipe_worker`; docs/DETECT.md says why).
- :mod:`.sources`: frames of a video file or an image folder.
- :mod:`.run`: :class:`DetectConfig` and :func:`detect_sequence`, which writes the sequence.
"""

from smartmocap.detect.base import Detector

__all__ = ["Detector"]
