"""The fitter: joint estimation of SMPL motion and static/moving camera poses from 2D keypoints
(initialize, 25-frame chunks in three phases, hierarchical stitching, final optimization)."""
