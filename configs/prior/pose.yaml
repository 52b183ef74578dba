# VPoser-v2-layout pose prior over the 21 body joints, trained on individual frames' body_pose
# of the same clips (80/20 split by file, the same split as the motion prior), plus their
# left-right mirror images (mirror: true).
# Loss (smartmocap/priors/losses.py): 0.5 * sum_j ||R_rec - R||_F^2 + 10 * sum_j ||J_rec - J||^2 [m^2]
#   + 0.005 * sum_z KL (VPoser v2's KL weight); validation: mean geodesic error in degrees.
prior: pose
pose_hidden: 512
pose_latent: 32
val_fraction: 0.2
split_seed: 0
pose_frame_stride: 1
epochs: 60
batch_size: 256
lr: 1.0e-3
min_lr: 1.0e-5
lr_schedule: cosine
warmup_steps: 100
weight_decay: 0.01
grad_clip: 1.0
val_every: 5
device: cpu
num_threads: 2
num_workers: 0
export_dtype: float32
out: runs/pose
mirror: true
