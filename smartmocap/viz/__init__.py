"""Visualization: OpenCV mesh rendering and keypoint overlays (``render.py``)."""
