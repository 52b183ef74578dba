"""Geometry: rotations, cameras, ground-frame canonicalization, Procrustes / similarity alignment."""
