"""Pixels from geometry, below every package that draws: ``raster.py`` (a numpy z-buffer
rasterizer: the overlays and the 3D scene) and ``painter.py`` (the painter's-algorithm mesh of
synth's images and the body-model render, and keypoint drawing)."""
