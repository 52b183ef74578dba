# The shipped keypoint regressor (smartmocap/assets/keypoint_regressor.pt): a temporal
# convolution network from one view's 2D keypoints to the body, its root in the camera frame
# and the up direction, trained on views of both Bandai-Namco datasets generated on the fly
# (smartmocap/regressor/synthesis.py). Same clip split as the motion prior (configs/prior/cpu.yaml):
# dataset-2 takes 001-003 are a test split never trained on, the validation split is dataset-1's
# held-out clips. ~1.3 M parameters, weights stored as float16.
data: [data/bandai_processed, data/bandai2_processed]
val_pool: ["dataset-1_*"]
test_clips: ["dataset-2_*_00[123]"]
oversample: {"dataset-1_*": 3}
val_fraction: 0.2
split_seed: 0
body_model: standin
net:
  width: 256
  blocks: 5
  kernel: 3
  dropout: 0.1
window: 64
windows_per_clip: 4
val_windows_per_clip: 4
epochs: 16
batch_size: 64
lr: 1.0e-3
min_lr: 2.0e-5
lr_schedule: cosine
warmup_steps: 200
weight_decay: 0.01
grad_clip: 1.0
val_every: 2
log_every: 50
device: cpu
num_threads: 2
export_dtype: float16
out: runs/regressor_cpu
# Keypoint placement (issue 20): the points of other skeletons and detectors are not where the
# body model's joints are; on top of each point's own offset (placement_cm 2.5, the default), each
# limb's points move together (mirrored between the sides), the neck up or down the chest, the
# hips up or down and in or out. A mocap skeleton's shoulders sit ~5 cm lower and narrower than
# the stand-in's, its neck and hips several cm off (benchmarks/regressor_skeleton.py).
views:
  chain_offset_cm: 3.5
  neck_shift_cm: [-8.0, 6.0]
  hip_raise_cm: [-2.0, 8.0]
  hip_widen_cm: [-3.0, 5.0]
# Loss weights: the orientation terms are small numbers (a 15 deg root error is 0.015 as a mean
# squared matrix entry, a 10 deg up error 0.03), so they weigh 5 and 10 against the joints'
# 5 x metres; with 1 and 1 the up error stopped improving at ~10 deg (epoch 4).
loss:
  pose: 1.0
  root: 5.0
  joints: 5.0
  depth: 1.0
  xy: 1.0
  up: 10.0
  reproj: 1.0
  betas: 0.05
