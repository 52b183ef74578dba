"""The keypoint-to-body regressor: per-view body and camera-relative pose from 2D keypoints
(the fitter's initializer, replacing the paper's image-based PARE), and the PARE output reader."""
