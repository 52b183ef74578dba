"""Geometry: rotations, cameras, ground-frame canonicalization, motion features."""
