"""Body models: SMPL-family loaders, pure-function LBS, the license-free stand-in, keypoint regressors."""
