"""Visualization of results: overlays over the images, the 3D scene, the demo's pictures and the
viewer page, all drawn with ``smartmocap.render``."""
