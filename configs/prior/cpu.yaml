# Small motion prior that trains on the bundled Bandai-Namco clips (~140 training clips after the
# 80/20 split) on 2 CPU cores in well under an hour. Same architecture, loss and 20-epoch cyclic
# KL annealing as the paper (configs/prior/paper.yaml), but:
# - D = L = 256 instead of 1024 (7.3 M parameters; the shipped weights are stored as float16, 14.6 MB);
# - windows_per_clip: 64 random windows per clip per epoch instead of 1 (one window per clip
#   gives only ~5 steps per epoch on 140 clips), so an "epoch" here is ~140 steps of 64 windows;
# - AdamW lr 1e-3 with warmup and cosine decay (lr 3e-5 is far too slow for a short CPU run);
# - kl_max 0.001: the paper's eq. 2 writes the reconstruction as a squared norm (a sum over the
#   25 x 198 features), i.e. this project's 5 * MSE with the KL weight divided by ~1000; on 138
#   clips the KL weight is what limits held-out reconstruction (measured, validation MPJPE after
#   10 epochs with mirroring: 6.3 cm with kl_max 0.25, 5.7 cm with 0.05, 5.3 cm with 0.001; at
#   epoch 10 of a 40-epoch schedule kl_max 1 gave 10.0 cm);
# - mirror: left-right mirrored windows, doubling the data (10-epoch runs: 7.1 cm without, 6.3 cm with);
# - speed_range [0.7, 1.4]: each window plays its clip 0.7-1.4x as fast (6.3 -> 5.95 cm at kl_max 0.25);
#   dropout 0.3 did not help (6.2 cm at kl_max 0.001 with speed), so it stays off;
# - 20 epochs (~140 steps each, ~17 min on 2 cores): one full 20-epoch annealing cycle (ramp to
#   kl_max over 10 epochs, hold 10). With kl_max 0.001 and both augmentations, 20 epochs reach
#   4.38 cm against 5.04 cm after 10 (with kl_max 0.25 and mirroring only, longer training
#   overfit: 40 epochs gave 6.97 cm against 6.27 cm after 10).
prior: motion
width: 256
latent: 256
window: 25
val_fraction: 0.2
split_seed: 0
windows_per_clip: 64
val_windows_per_clip: 16
mirror: true
speed_range: [0.7, 1.4]
epochs: 20
batch_size: 64
lr: 1.0e-3
min_lr: 2.0e-5
lr_schedule: cosine
warmup_steps: 200
weight_decay: 0.01
grad_clip: 1.0
rec_weight: 5.0
kl_max: 0.001
kl_cycle_epochs: 20
kl_ramp_epochs: 10
val_every: 10
device: cpu
num_threads: 2
num_workers: 0
export_dtype: float16
out: runs/motion_cpu
