# The shipped pose prior (smartmocap/assets/pose_prior.pt): VPoser-v2-layout pose VAE over the
# 21 body joints, trained on single frames' body_pose of both Bandai-Namco datasets with the motion
# prior's splits (dataset-2 takes 001-003 = test, dataset-1's 34 held-out clips = validation),
# every 4th frame (~130k frames per epoch), dataset-1 oversampled x6 as for the motion prior
# (without it, dataset-1 held-out geodesic error was 5.26 deg against 4.70 deg with it), and
# their left-right mirror images (mirror: true). ~18 min on one CPU thread.
# Loss (smartmocap/priors/losses.py): 0.5 * sum_j ||R_rec - R||_F^2 + 10 * sum_j ||J_rec - J||^2 [m^2]
#   + 0.005 * sum_z KL (VPoser v2's KL weight); validation: mean geodesic error in degrees.
prior: pose
data: [data/bandai_processed, data/bandai2_processed]
val_pool: ["dataset-1_*"]
test_clips: ["dataset-2_*_00[123]"]
oversample: {"dataset-1_*": 6}
pose_hidden: 512
pose_latent: 32
val_fraction: 0.2
split_seed: 0
pose_frame_stride: 4
epochs: 30
batch_size: 256
lr: 1.0e-3
min_lr: 1.0e-5
lr_schedule: cosine
warmup_steps: 100
weight_decay: 0.01
grad_clip: 1.0
val_every: 5
device: cpu
num_threads: 1
num_workers: 0
export_dtype: float32
out: runs/pose
mirror: true
