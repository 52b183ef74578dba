"""Body models: SMPL-family loaders, pure-function LBS, the license-free stand-in, keypoint
regressors, and the motion prior's features of a body's motion (``motion``)."""
